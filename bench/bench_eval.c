/* Benchmark: full SH surface evaluation (x, y, z with all first and second
 * derivatives) at degree N, per point and batched, against
 *   - a naive evaluation that computes each of the (N+1)^2 basis functions
 *     on its own (GSL's gsl_sf_legendre_sphPlm per function, derivatives by
 *     the ladder relation from further per-function calls): what a
 *     straightforward port does;
 *   - the plain all-basis path (sh_coef_eval);
 *   - the flop limit (about 7.1 kflop per evaluation at N = 15, SPEC §3).
 * Prints Markdown rows.  Usage: bench_eval [N] [npoints] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <gsl/gsl_sf_legendre.h>
#include "shdda.h"
#include "bench.h"

static double g_x; /* cos(theta) for the naive path */
static double Q(int n, int m)
{
    if (m > n || -m > n)
        return 0.0;
    if (m >= 0)
        return gsl_sf_legendre_sphPlm(n, m, g_x);
    return ((-m) & 1 ? -1.0 : 1.0) * gsl_sf_legendre_sphPlm(n, -m, g_x);
}
static double dQ(int n, int m)
{
    double A = sqrt((double)(n + m + 1) * (n - m)), B = sqrt((double)(n + m) * (n - m + 1));
    return 0.5 * (A * Q(n, m + 1) - B * Q(n, m - 1));
}
static double d2Q(int n, int m)
{
    double A = sqrt((double)(n + m + 1) * (n - m)), B = sqrt((double)(n + m) * (n - m + 1));
    return 0.5 * (A * dQ(n, m + 1) - B * dQ(n, m - 1));
}

static void naive_eval(int N, const double *coef, double t, double p, sh_surf_point *o)
{
    int nc = SH_NCOEF(N);
    g_x = cos(t);
    double v[18] = {0};
    for (int n = 0; n <= N; n++)
        for (int m = -n; m <= n; m++) {
            int am = abs(m);
            double q = Q(n, am), dq = dQ(n, am), d2q = d2Q(n, am);
            double tr = m >= 0 ? cos(m * p) : sin(am * p);
            double dtr = m >= 0 ? -m * sin(m * p) : am * cos(am * p);
            double d2tr = -(double)m * m * tr;
            double b[6] = {q * tr, dq * tr, q * dtr, d2q * tr, dq * dtr, q * d2tr};
            int k = SH_IDX(n, m);
            for (int c = 0; c < 3; c++)
                for (int d = 0; d < 6; d++)
                    v[3 * d + c] += coef[c * nc + k] * b[d];
        }
    for (int c = 0; c < 3; c++) {
        o->x[c] = v[c];
        o->xt[c] = v[3 + c];
        o->xp[c] = v[6 + c];
        o->xtt[c] = v[9 + c];
        o->xtp[c] = v[12 + c];
        o->xpp[c] = v[15 + c];
    }
}

static double pt_err(const sh_surf_point *a, const sh_surf_point *b)
{
    double va[18], vb[18], e = 0;
    memcpy(va, a, sizeof va);
    memcpy(vb, b, sizeof vb);
    for (int i = 0; i < 18; i++)
        e = fmax(e, fabs(va[i] - vb[i]));
    return e;
}

static int run(int N, int np);

int main(int argc, char **argv)
{
    if (argc > 1)
        return run(atoi(argv[1]), argc > 2 ? atoi(argv[2]) : 20000);
    /* default: the paper's degree and the VCCTL data's full degree */
    return run(15, 20000) || run(31, 10000);
}

static int run(int N, int np)
{
    sh_init();
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    /* a real grain: Ottawa 20001 truncated so that the xyz degree is N */
    if (sh_anm_read("samples/vcctl-ottawa-sand/Ottawa-sand-anm-20001.dat", N - 1, &a, &st) ||
        sh_anm_to_shape(a, &s, &st) || sh_shape_prepare(s, &st)) {
        fprintf(stderr, "bench_eval: %s\n", st.msg);
        return 1;
    }
    sh_eval_ws *w = sh_eval_ws_alloc(N);
    sh_basis_ws *bw = sh_basis_ws_alloc(N);
    double *th = malloc(np * sizeof(double)), *ph = malloc(np * sizeof(double));
    sh_surf_point *out = malloc(np * sizeof(sh_surf_point));
    unsigned seed = 1;
    for (int i = 0; i < np; i++) {
        seed = seed * 1103515245u + 12345u;
        th[i] = acos(1 - 2 * ((seed >> 8) & 0xffff) / 65535.0);
        seed = seed * 1103515245u + 12345u;
        ph[i] = 2 * M_PI * ((seed >> 8) & 0xffff) / 65536.0;
    }
    double best_single = 1e9, best_batch = 1e9, best_plain = 1e9, best_naive = 1e9;
    for (int rep = 0; rep < 5; rep++) {
        double t0 = bench_now();
        for (int i = 0; i < np; i++)
            sh_shape_eval(s, 0, th[i], ph[i], 2, &out[i], w);
        double t1 = bench_now();
        best_single = fmin(best_single, (t1 - t0) / np);
        t0 = bench_now();
        sh_shape_eval_batch(s, 0, np, th, ph, 2, out, w);
        t1 = bench_now();
        best_batch = fmin(best_batch, (t1 - t0) / np);
    }
    int npl = np / 10 > 0 ? np / 10 : 1, nnv = np / 200 > 0 ? np / 200 : 1;
    double eplain = 0, enaive = 0;
    for (int rep = 0; rep < 3; rep++) {
        sh_surf_point o;
        double t0 = bench_now();
        for (int i = 0; i < npl; i++) {
            sh_coef_eval(N, s->coef, th[i], ph[i], 2, &o, bw);
            if (!rep) eplain = fmax(eplain, pt_err(&o, &out[i]));
        }
        double t1 = bench_now();
        best_plain = fmin(best_plain, (t1 - t0) / npl);
        t0 = bench_now();
        for (int i = 0; i < nnv; i++) {
            naive_eval(N, s->coef, th[i], ph[i], &o);
            if (!rep) enaive = fmax(enaive, pt_err(&o, &out[i]));
        }
        t1 = bench_now();
        best_naive = fmin(best_naive, (t1 - t0) / nnv);
    }
    char cpu[256];
    bench_machine(cpu, sizeof cpu);
    /* SPEC §3: ~7.1 kflop per full evaluation at N = 15; scale by the
     * number of (n, m) pairs for other degrees */
    double kflop = 7.1 * ((N + 1.0) * (N + 2.0) / 2) / 136.0;
    printf("## SH surface evaluation, N = %d (x, y, z + all 1st and 2nd derivatives)\n\n", N);
    printf("machine: %s, one core\n\n", cpu);
    printf("| method | µs / point | ratio to naive | Gflop/s (%.1f kflop/eval) | max abs diff vs batch |\n", kflop);
    printf("|---|---|---|---|---|\n");
    printf("| naive, each basis function on its own (GSL sphPlm) | %.3f | 1 | %.2f | %.1e |\n",
           best_naive * 1e6, kflop * 1e3 / best_naive * 1e-9, enaive);
    printf("| plain all-basis (sh_coef_eval) | %.3f | %.0f× faster | %.2f | %.1e |\n", best_plain * 1e6,
           best_naive / best_plain, kflop * 1e3 / best_plain * 1e-9, eplain);
    printf("| packed, one point (sh_shape_eval) | %.3f | %.0f× faster | %.2f | — |\n", best_single * 1e6,
           best_naive / best_single, kflop * 1e3 / best_single * 1e-9);
    printf("| packed, batch of 8 (sh_shape_eval_batch) | %.3f | %.0f× faster | %.2f | 0 |\n",
           best_batch * 1e6, best_naive / best_batch, kflop * 1e3 / best_batch * 1e-9);
    /* SPEC §3: the flop-bound limit is about 16 M evaluations/s per core
     * with AVX-512 (8 M with AVX2) at N = 15, scaled by (n, m) pairs */
    double limit_us = 1.0 / 16.0 * (kflop / 7.1);
    printf("\nFlop-bound limit (SPEC §3, AVX-512): %.4f µs per evaluation; the batched path "
           "runs at %.0f %% of it, one point at %.0f %%.\n", limit_us,
           100.0 * limit_us / (best_batch * 1e6), 100.0 * limit_us / (best_single * 1e6));
    if (N == 15)
        printf("Targets (issue 2): one point <= 0.5 µs, batched <= 0.25 µs per point.\n");
    printf("\n");
    bench_sink = out[np / 2].x[0];
    free(th); free(ph); free(out);
    sh_eval_ws_free(w);
    sh_basis_ws_free(bw);
    sh_shape_free(s);
    sh_anm_free(a);
    return 0;
}
