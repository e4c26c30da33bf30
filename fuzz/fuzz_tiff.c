/* libFuzzer harness for the TIFF reader (sh_volume_read_tiff): any byte
 * string must give SH_OK with a consistent volume or an error status,
 * never a crash, a leak or undefined behaviour.  Build and run:
 *   make fuzz FUZZ=tiff FUZZ_SECONDS=300   (clang, -fsanitize=fuzzer,address,undefined)
 * Seeds: fuzz/seeds/tiff (written by tests/tiff_writer.py). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>
#include "shdda.h"
#include "shdda/fit.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static char path[64];
    if (!path[0])
        snprintf(path, sizeof path, "/tmp/shdda-fuzz-tiff-%d.tif", (int)getpid());
    FILE *f = fopen(path, "wb");
    if (!f)
        return 0;
    fwrite(data, 1, size, f);
    fclose(f);
    sh_volume *v = NULL;
    sh_status st;
    if (sh_volume_read_tiff(path, &v, &st) == SH_OK) {
        size_t n = (size_t)v->nx * v->ny * v->nz;
        volatile float acc = 0;
        for (size_t i = 0; i < n; i++)
            acc += v->val[i];
        (void)acc;
    }
    sh_volume_free(v);
    return 0;
}
