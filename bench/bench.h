/* Shared helpers for shdda benchmarks: wall-clock timer, best-of-k runs,
 * and the machine name.  Benchmarks print Markdown table rows to stdout. */
#ifndef SHDDA_BENCH_H
#define SHDDA_BENCH_H
#include <stdio.h>
#include <string.h>
#include <time.h>

static inline double bench_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* CPU model from /proc/cpuinfo, e.g. "AMD EPYC" */
static inline void bench_machine(char *buf, size_t len)
{
    snprintf(buf, len, "unknown");
    FILE *f = fopen("/proc/cpuinfo", "r");
    if (!f)
        return;
    char line[512];
    while (fgets(line, sizeof line, f))
        if (!strncmp(line, "model name", 10)) {
            char *p = strchr(line, ':');
            if (p) {
                p += 2;
                p[strcspn(p, "\n")] = 0;
                snprintf(buf, len, "%s", p);
            }
            break;
        }
    fclose(f);
}

/* Volatile sink so the compiler keeps the benchmarked work. */
static volatile double bench_sink;

#endif
