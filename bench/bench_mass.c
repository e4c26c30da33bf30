/* bench_mass -- time sh_mass_exact and sh_mass_simplex on real grains.
 * Run from the repository root.  One line per case:
 *   bench_mass <case> N=<degree> <ms> ms/shape  (<extra>)              */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <math.h>
#include <string.h>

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

static double rel(double a, double b) { return fabs(a - b) / fabs(b); }

int main(void)
{
    static const char *grains[] = {
        "20001", "20002", "20013", "20039", "20066", "20072", "20076", "20088"};
    char cpu[256] = "unknown";
    FILE *f = fopen("/proc/cpuinfo", "r");
    if (f) {
        char line[512];
        while (fgets(line, sizeof line, f))
            if (!strncmp(line, "model name", 10)) {
                char *p = strchr(line, ':');
                if (p) { p += 2; p[strcspn(p, "\n")] = 0; snprintf(cpu, sizeof cpu, "%s", p); }
                break;
            }
        fclose(f);
    }
    printf("## Mass properties: exact quadrature vs the paper's simplex integration\n\n");
    printf("machine: %s, one core. Exact = divergence theorem, Gauss-Legendre x trapezoid; "
           "simplex = paper's method on the 65x65 mesh. Errors relative to exact.\n\n", cpu);
    printf("| grain | N | exact ms | simplex ms | simplex/exact time | simplex volume err | "
           "simplex max principal-moment err |\n|---|---|---|---|---|---|---|\n");
    int fails = 0;
    for (int N = 15; N <= 31; N += 16)
        for (unsigned g = 0; g < sizeof grains / sizeof grains[0]; g++) {
            char path[256];
            snprintf(path, sizeof path, "samples/vcctl-ottawa-sand/Ottawa-sand-anm-%s.dat", grains[g]);
            sh_shape *s = load(path, N - 1);
            if (!s) { fails++; continue; }
            sh_mass m, ms;
            sh_status st;
            if (sh_shape_prepare(s, &st) != SH_OK) {
                fprintf(stderr, "bench_mass: %s\n", st.msg);
                return 1;
            }
            double best = 1e30, bests = 1e30;
            int reps = N < 20 ? 20 : 5;
            for (int b = 0; b < 3; b++) {
                double t0 = now();
                for (int r = 0; r < reps; r++)
                    sh_mass_exact(s, &m, &st);
                double t = (now() - t0) / reps;
                if (t < best) best = t;
                t0 = now();
                for (int r = 0; r < reps; r++)
                    sh_mass_simplex(s, 65, 65, &ms, &st);
                t = (now() - t0) / reps;
                if (t < bests) bests = t;
            }
            double ep = 0;
            for (int k = 0; k < 3; k++)
                ep = fmax(ep, rel(ms.principal[k], m.principal[k]));
            printf("| %s | %d | %.3f | %.3f | %.2f | %.2e | %.2e |\n", grains[g], s->N, best * 1e3,
                   bests * 1e3, bests / best, rel(ms.volume, m.volume), ep);
            sh_shape_free(s);
        }
    printf("\n");
    return fails ? 1 : 0;
}
