/* Status reporting and one-time library set-up (see shdda/status.h). */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <gsl/gsl_errno.h>
#include <hdf5.h>
#include "shdda/status.h"

#ifndef SH_VERSION_STRING
#define SH_VERSION_STRING "unknown"
#endif

int sh_status_set(sh_status *st, int code, const char *fmt, ...)
{
    if (st) {
        va_list ap;
        va_start(ap, fmt);
        st->code = code;
        vsnprintf(st->msg, sizeof st->msg, fmt, ap);
        va_end(ap);
    }
    return code;
}

void sh_status_clear(sh_status *st)
{
    if (st) {
        st->code = SH_OK;
        st->msg[0] = '\0';
    }
}

const char *sh_code_name(int code)
{
    switch (code) {
    case SH_OK: return "ok";
    case SH_EINVAL: return "invalid data";
    case SH_EFORMAT: return "bad format";
    case SH_EIO: return "input/output error";
    case SH_ENOMEM: return "out of memory";
    case SH_ENOCONV: return "no convergence";
    case SH_EUSAGE: return "bad usage";
    case SH_ERANGE: return "out of range";
    default: return "unknown error";
    }
}

void sh_init(void)
{
    static int done = 0;
    if (done)
        return;
    #pragma omp critical(sh_init)
    {
        if (!done) {
            gsl_set_error_handler_off();
            H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
            /* A threaded BLAS splits sums differently at different thread
             * counts, so the last bits of a fit would depend on
             * OPENBLAS_NUM_THREADS.  shdda parallelises over grains and
             * bodies itself (OpenMP, --threads), so it makes the BLAS
             * serial when the BLAS is OpenBLAS (looked up at run time:
             * Debian's libblas.so.3 may be OpenBLAS or Netlib's). */
            void (*set_threads)(int);
            *(void **)&set_threads = dlsym(RTLD_DEFAULT,
                                           "openblas_set_num_threads");
            if (set_threads)
                set_threads(1);
            done = 1;
        }
    }
}

const char *sh_version(void) { return SH_VERSION_STRING; }
