/* bench_mass -- time sh_mass_exact and sh_mass_simplex on real grains.
 * Run from the repository root.  One line per case:
 *   bench_mass <case> N=<degree> <ms> ms/shape  (<extra>)              */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "shdda/io.h"
#include "shdda/mass.h"

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static sh_shape *load(const char *path, int N)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    if (sh_anm_read(path, N, &a, &st) != SH_OK ||
        sh_anm_to_shape(a, &s, &st) != SH_OK) {
        fprintf(stderr, "bench_mass: %s: %s\n", path, st.msg);
        sh_anm_free(a);
        return NULL;
    }
    sh_anm_free(a);
    return s;
}

int main(void)
{
    static const struct { const char *path; int N; } cases[] = {
        {"samples/vcctl-ottawa-sand/Ottawa-sand-anm-20001.dat", 14},
        {"samples/vcctl-ottawa-sand/Ottawa-sand-anm-20001.dat", 30},
    };
    int fails = 0;
    for (int c = 0; c < 2; c++) {
        sh_shape *s = load(cases[c].path, cases[c].N);
        if (!s) {
            fails++;
            continue;
        }
        sh_mass m, ms;
        sh_status st;
        /* best of 5 batches, to damp machine noise */
        double best = 1e30;
        int reps = cases[c].N < 20 ? 50 : 10;
        for (int b = 0; b < 5; b++) {
            double t0 = now();
            for (int r = 0; r < reps; r++)
                if (sh_mass_exact(s, &m, &st) != SH_OK) {
                    fprintf(stderr, "bench_mass: %s\n", st.msg);
                    return 1;
                }
            double t = (now() - t0) / reps;
            if (t < best)
                best = t;
        }
        printf("bench_mass exact N=%d %.3f ms/shape  (V %.9g, S %.9g)\n",
               s->N, best * 1e3, m.volume, m.area);
        if (sh_shape_prepare(s, &st) != SH_OK) {
            fprintf(stderr, "bench_mass: %s\n", st.msg);
            return 1;
        }
        double t0 = now();
        for (int r = 0; r < 10; r++)
            sh_mass_simplex(s, 65, 65, &ms, &st);
        printf("bench_mass simplex65 N=%d %.3f ms/shape  (volume rel err "
               "%.2e)\n", s->N, (now() - t0) / 10 * 1e3,
               (ms.volume - m.volume) / m.volume);
        sh_shape_free(s);
    }
    return fails ? 1 : 0;
}
