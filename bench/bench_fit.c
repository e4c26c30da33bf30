/* bench_fit -- fit error and time against degree for every shipped grain,
 * the four fit methods at N = 15 / 4225 samples, and the voxel path on a
 * 120^3 image.  Run from the repository root; Markdown on stdout. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "bench.h"
#include "shdda.h"
#include "shdda/fit.h"

static const char *grains[] = {
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20001.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20002.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20013.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20039.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20066.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20072.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20076.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20088.dat",
    "samples/vcctl-az-coarse-aggregate/AZ0.5-anm-00002.dat"};

static sh_shape *load(const char *path, int L)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    if (sh_anm_read(path, L, &a, &st) || sh_anm_to_shape(a, &s, &st) ||
        sh_shape_prepare(s, &st)) {
        sh_anm_free(a);
        sh_shape_free(s);
        return NULL;
    }
    sh_anm_free(a);
    return s;
}

int main(int argc, char **argv)
{
    char cpu[256];
    sh_status st;
    int quick = argc > 1 && !strcmp(argv[1], "--quick");
    bench_machine(cpu, sizeof cpu);
    sh_init();
    printf("## bench_fit (%s, one thread)\n\n", cpu);
    /* 1. methods at N = 15, 4225 samples */
    printf("### Fit methods, N = 15, 4225 samples (best of 5)\n\n");
    printf("| grain | normal eq. ms | QR (dgels) ms | SVD (dgelsd) ms | quadrature ms | QR / normal | SVD / normal |\n|---|---|---|---|---|---|---|\n");
    for (int g = 0; g < 9; g++) {
        sh_shape *s = load(grains[g], 14);
        if (!s) return 1;
        const int n = 4225, N = 15, nc = SH_NCOEF(N);
        double *th = malloc(n * sizeof *th), *ph = malloc(n * sizeof *ph), *p = malloc(3 * n * sizeof *p);
        double *c = malloc(3 * nc * sizeof *c);
        sh_basis_ws *ws = sh_basis_ws_alloc(N);
        for (int i = 0; i < n; i++) {
            th[i] = acos(1 - (2.0 * i + 1) / n);
            ph[i] = fmod(i * M_PI * (3 - sqrt(5.0)), 2 * M_PI);
            sh_surf_point sp;
            sh_coef_eval(N, s->coef, th[i], ph[i], 0, &sp, ws);
            memcpy(p + 3 * i, sp.x, sizeof sp.x);
        }
        double best[4] = {1e30, 1e30, 1e30, 1e30};
        for (int m = 0; m < 3; m++)
            for (int r = 0; r < (m ? 2 : 5); r++) {
                double t0 = bench_now();
                sh_fit_lsq(N, n, th, ph, p, NULL, m, 0, c, NULL, &st);
                double t = bench_now() - t0;
                if (t < best[m]) best[m] = t;
            }
        int K, M;
        sh_fit_quad_size(N - 1, &K, &M);
        double *r = malloc((size_t)K * M * sizeof *r), cc[3] = {0, 0, 0};
        for (int i = 0; i < K * M; i++) r[i] = 100 + (i % 7);
        for (int k = 0; k < 5; k++) {
            double t0 = bench_now();
            sh_fit_quad_project(N - 1, K, M, r, cc, c, NULL, &st);
            double t = bench_now() - t0;
            if (t < best[3]) best[3] = t;
        }
        printf("| %s | %.1f | %.1f | %.1f | %.2f | %.1f | %.1f |\n", strrchr(grains[g], '/') + 1,
               1e3 * best[0], 1e3 * best[1], 1e3 * best[2], 1e3 * best[3], best[1] / best[0], best[2] / best[0]);
        fflush(stdout);
        free(th); free(ph); free(p); free(c); free(r);
        sh_basis_ws_free(ws);
        sh_shape_free(s);
        if (quick) break;
    }
    /* 2. error against degree: fit the grain's full-degree surface (anm 30,
     * tessellated 128 x 128) at N = 2..30 */
    printf("\n### Fit error against degree (input: the full-degree grain surface, 128 x 128 mesh; normal equations)\n\n");
    printf("| grain | N | RMS / r_eq | max / r_eq | volume error | fit ms |\n|---|---|---|---|---|---|\n");
    for (int g = 0; g < 9; g++) {
        sh_shape *s = load(grains[g], -1);
        sh_mesh *m = NULL;
        if (!s || sh_mesh_from_shape(s, 128, 128, &m, &st)) return 1;
        sh_mesh_clean(m, NULL, &st);
        for (int N = 2; N <= 30; N += (N < 6 ? 1 : 2)) {
            sh_fit_opts o;
            sh_fit_opts_default(&o);
            o.N = N;
            sh_shape *f = NULL;
            sh_fit_diag d;
            memset(&d, 0, sizeof d);
            if (sh_fit_mesh(m, &o, &f, &d, &st)) {
                printf("| %s | %d | %s | | | |\n", strrchr(grains[g], '/') + 1, N, st.msg);
                continue;
            }
            printf("| %s | %d | %.2e | %.2e | %+.2e | %.1f |\n", strrchr(grains[g], '/') + 1, N,
                   d.rms_rel, d.max_rel, d.volume_error, 1e3 * d.fit_seconds);
            sh_shape_free(f);
        }
        fflush(stdout);
        sh_mesh_free(m);
        sh_shape_free(s);
        if (quick) break;
    }
    /* 3. voxel path: every grain (anm degree 14) rasterised at 30 and 60
     * voxels across, 20001 also at 120, end to end (segmentation, surface,
     * fit, diagnostics); the unit test checks four grains at 30 and 20001
     * at 60 (time under ASan) */
    printf("\n### Voxel path (radial degree 14): error against resolution, time end to end\n\n");
    printf("| grain | voxels across | surface triangles | volume error vs true | RMS radial error vs true / voxel | max radial error vs true / voxel | RMS distance to MC surface / voxel | seconds |\n|---|---|---|---|---|---|---|---|\n");
    for (int g = 0; g < (quick ? 1 : 9); g++) {
        sh_shape *s = load(grains[g], 14);
        if (!s) return 1;
        sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
        for (int n = 30; n <= 120; n *= 2) {
            double h = 2 * s->mass.r_max * 1.02 / n;
            int dim = n + 6;
            sh_volume *v = sh_volume_alloc(dim, dim, dim);
            for (int e = 0; e < 3; e++) {
                v->spacing[e] = h;
                v->origin[e] = -0.5 * (dim - 1) * h;
            }
            for (int k = 0; k < dim; k++)
                for (int j = 0; j < dim; j++)
                    for (int i = 0; i < dim; i++) {
                        double q[3] = {v->origin[0] + i * h, v->origin[1] + j * h, v->origin[2] + k * h};
                        double rho = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
                        sh_surf_point sp;
                        sh_shape_eval(s, 0, acos(q[2] / fmax(rho, 1e-300)), atan2(q[1], q[0]), 0, &sp, ws);
                        double r = sqrt(sp.x[0] * sp.x[0] + sp.x[1] * sp.x[1] + sp.x[2] * sp.x[2]);
                        v->val[((size_t)k * dim + j) * dim + i] = rho < r;
                    }
            double t0 = bench_now();
            sh_mesh **ms;
            sh_fit_diag *d;
            int ng;
            sh_voxel_report rep;
            sh_shape *f = NULL;
            if (sh_voxel_surfaces(v, NULL, &ms, &d, &ng, &rep, &st) || sh_fit_mesh(ms[0], NULL, &f, &d[0], &st))
                return 1;
            double t = bench_now() - t0;
            /* radial error of the fit against the true grain: 2000 Fibonacci
             * directions of the fit's own parameterisation; the true radius
             * in the direction of each fitted point */
            double e2 = 0, emax = 0;
            sh_eval_ws *wf = sh_eval_ws_alloc(f->N);
            for (int i = 0; i < 2000; i++) {
                sh_surf_point sp, st0;
                sh_shape_eval(f, 0, acos(1 - (2.0 * i + 1) / 2000), fmod(i * M_PI * (3 - sqrt(5.0)), 2 * M_PI), 0, &sp, wf);
                double rf = sqrt(sp.x[0] * sp.x[0] + sp.x[1] * sp.x[1] + sp.x[2] * sp.x[2]);
                sh_shape_eval(s, 0, acos(sp.x[2] / rf), atan2(sp.x[1], sp.x[0]), 0, &st0, ws);
                double rt = sqrt(st0.x[0] * st0.x[0] + st0.x[1] * st0.x[1] + st0.x[2] * st0.x[2]);
                e2 += (rf - rt) * (rf - rt);
                emax = fmax(emax, fabs(rf - rt));
            }
            sh_eval_ws_free(wf);
            printf("| %s | %d | %d | %+.3f %% | %.3f | %.3f | %.3f | %.3f |\n", strrchr(grains[g], '/') + 1, n,
                   ms[0]->nt, 100 * (f->mass.volume / s->mass.volume - 1), sqrt(e2 / 2000) / h, emax / h,
                   d[0].rms / h, t);
            fflush(stdout);
            sh_mesh_free(ms[0]);
            free(ms);
            free(d);
            sh_shape_free(f);
            sh_volume_free(v);
        }
        sh_eval_ws_free(ws);
        sh_shape_free(s);
    }
    return 0;
}
