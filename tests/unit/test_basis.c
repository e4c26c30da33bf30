/* Real SH basis (paper Eq. 2-4) against GSL, finite differences,
 * orthogonality by quadrature, and high-degree stability. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <gsl/gsl_sf_legendre.h>
#include <gsl/gsl_integration.h>
#include <gsl/gsl_rng.h>
#include "shdda.h"
#include "check.h"

static gsl_rng *rng;

/* Random theta with 20 % of the points within 1e-12 rad of a pole. */
static double rand_theta(int i)
{
    double u = gsl_rng_uniform(rng);
    switch (i % 10) {
    case 0: return 1e-12 * u;                 /* at the north pole */
    case 1: return M_PI - 1e-12 * u;          /* at the south pole */
    default: return acos(1.0 - 2.0 * u);      /* uniform on the sphere */
    }
}

/* GSL's SPHARM normalisation with csphase = -1 is exactly the paper's
 * K_n^m P_n^m (Condon-Shortley included), so the paper's Y is that times
 * cos(m phi) or sin(|m| phi).
 * GSL takes x = cos(theta) only: within 1e-8 rad of a pole cos(theta)
 * rounds to 1 -/+ O(eps) and GSL's sqrt(1 - x^2) no longer matches
 * sin(theta) (at theta = 1e-12 it is exactly 0).  So the comparison is made
 * at theta_g = acos(cos(theta)), the angle GSL actually receives, and
 * separately the values at theta and theta_g are checked to differ by no
 * more than |theta - theta_g| max|dY/dtheta| (continuity at the pole). */
static void test_values_against_gsl(void)
{
    const int N = 15;
    sh_basis_ws *w = sh_basis_ws_alloc(N);
    size_t nl = gsl_sf_legendre_array_n(N);
    double *g = malloc(nl * sizeof(double));
    double Y[SH_NCOEF(15)], maxerr = 0;
    int maxjump = 0;
    for (int i = 0; i < 10000; i++) {
        double t0 = rand_theta(i), p = 2 * M_PI * gsl_rng_uniform(rng);
        double t = acos(cos(t0)), Y0[SH_NCOEF(15)];
        sh_basis_eval(N, t0, p, Y0, NULL, NULL, NULL, NULL, NULL, w);
        sh_basis_eval(N, t, p, Y, NULL, NULL, NULL, NULL, NULL, w);
        /* |dY/dtheta| <= n(n+1)/2 * sqrt((2n+1)/(4pi)) < 500 for n <= 15 */
        for (int k = 0; k < SH_NCOEF(15); k++)
            if (fabs(Y0[k] - Y[k]) > 500 * fabs(t0 - t) + 1e-15) maxjump++;
        gsl_sf_legendre_array_e(GSL_SF_LEGENDRE_SPHARM, N, cos(t), -1.0, g);
        for (int n = 0; n <= N; n++)
            for (int m = -n; m <= n; m++) {
                int am = abs(m);
                double ref = g[gsl_sf_legendre_array_index(n, am)] *
                             (m >= 0 ? cos(m * p) : sin(am * p));
                double e = fabs(Y[SH_IDX(n, m)] - ref);
                if (e > maxerr) maxerr = e;
            }
    }
    /* Both are O(1) values computed by stable recurrences in double: the
     * issue's bar is 1e-13 absolute. */
    CHECK(maxerr <= 1e-13, "max |Y - GSL| = %.3g > 1e-13", maxerr);
    CHECK(maxjump == 0, "%d values discontinuous at a pole", maxjump);
    fprintf(stderr, "# basis vs GSL, N=15, 1e4 points: max abs err %.3g\n", maxerr);
    free(g);
    sh_basis_ws_free(w);
}

/* d/dtheta against GSL's deriv_alt (derivative with respect to theta),
 * away from the poles where GSL's formula is defined. */
static void test_dtheta_against_gsl(void)
{
    const int N = 15;
    sh_basis_ws *w = sh_basis_ws_alloc(N);
    size_t nl = gsl_sf_legendre_array_n(N);
    double *g = malloc(nl * sizeof(double)), *dg = malloc(nl * sizeof(double));
    double Y[SH_NCOEF(15)], Yt[SH_NCOEF(15)], maxerr = 0;
    for (int i = 0; i < 2000; i++) {
        double t = 0.01 + (M_PI - 0.02) * gsl_rng_uniform(rng);
        double p = 2 * M_PI * gsl_rng_uniform(rng);
        sh_basis_eval(N, t, p, Y, Yt, NULL, NULL, NULL, NULL, w);
        gsl_sf_legendre_deriv_alt_array_e(GSL_SF_LEGENDRE_SPHARM, N, cos(t), -1.0, g, dg);
        for (int n = 0; n <= N; n++)
            for (int m = -n; m <= n; m++) {
                int am = abs(m);
                double ref = dg[gsl_sf_legendre_array_index(n, am)] *
                             (m >= 0 ? cos(m * p) : sin(am * p));
                double e = fabs(Yt[SH_IDX(n, m)] - ref);
                if (e > maxerr) maxerr = e;
            }
    }
    /* derivatives are O(n) = O(15) in size; GSL's own formula divides by
     * sin(theta) >= 0.01, losing up to ~2 digits: 1e-11 absolute */
    CHECK(maxerr <= 1e-11, "max |Yt - GSL| = %.3g", maxerr);
    free(g);
    free(dg);
    sh_basis_ws_free(w);
}

/* Richardson-extrapolated central difference of f at x with step h. */
typedef double (*fun1)(double, void *);
static double richardson(fun1 f, double x, double h, void *ctx)
{
    double d1 = (f(x + h, ctx) - f(x - h, ctx)) / (2 * h);
    double d2 = (f(x + h / 2, ctx) - f(x - h / 2, ctx)) / h;
    double d4 = (f(x + h / 4, ctx) - f(x - h / 4, ctx)) / (h / 2);
    double r1 = (4 * d2 - d1) / 3, r2 = (4 * d4 - d2) / 3;
    return (16 * r2 - r1) / 15;
}

struct fctx { int N, k, which; double t, p; sh_basis_ws *w; double *buf; };
/* which: 0 Y(t), 1 Y(p), 2 Yt(t), 3 Yt(p), 4 Yp(p) */
static double fY(double v, void *c_)
{
    struct fctx *c = c_;
    double t = c->t, p = c->p;
    if (c->which == 0 || c->which == 2) t = v; else p = v;
    double *B = c->buf, *Bt = B + SH_NCOEF(c->N), *Bp = Bt + SH_NCOEF(c->N);
    sh_basis_eval(c->N, t, p, B, Bt, Bp, NULL, NULL, NULL, c->w);
    if (c->which <= 1) return B[c->k];
    if (c->which <= 3) return Bt[c->k];
    return Bp[c->k];
}

static void test_derivatives_fd(void)
{
    const int N = 15, nc = SH_NCOEF(15);
    sh_basis_ws *w = sh_basis_ws_alloc(N);
    double *buf = malloc(3 * nc * sizeof(double));
    double Y[SH_NCOEF(15)], Yt[SH_NCOEF(15)], Yp[SH_NCOEF(15)], Ytt[SH_NCOEF(15)],
        Ytp[SH_NCOEF(15)], Ypp[SH_NCOEF(15)];
    double maxe[5] = {0};
    for (int i = 0; i < 40; i++) {
        /* include points within 1e-3 of the poles: derivatives must be
         * right there too (the ladder form has no 1/sin) */
        double t = (i % 4 == 0) ? 1e-3 * (1 + gsl_rng_uniform(rng))
                 : (i % 4 == 1) ? M_PI - 1e-3 * (1 + gsl_rng_uniform(rng))
                 : acos(1 - 2 * gsl_rng_uniform(rng));
        double p = 2 * M_PI * gsl_rng_uniform(rng);
        sh_basis_eval(N, t, p, Y, Yt, Yp, Ytt, Ytp, Ypp, w);
        for (int k = 0; k < nc; k++) {
            struct fctx c = {N, k, 0, t, p, w, buf};
            double h = 1e-3;
            double ref[5], got[5] = {Yt[k], Yp[k], Ytt[k], Ytp[k], Ypp[k]};
            c.which = 0; ref[0] = richardson(fY, t, h, &c);
            c.which = 1; ref[1] = richardson(fY, p, h, &c);
            c.which = 2; ref[2] = richardson(fY, t, h, &c);
            c.which = 3; ref[3] = richardson(fY, p, h, &c);
            c.which = 4; ref[4] = richardson(fY, p, h, &c);
            for (int d = 0; d < 5; d++) {
                double e = fabs(got[d] - ref[d]) / (1.0 + fabs(ref[d]));
                if (e > maxe[d]) maxe[d] = e;
            }
        }
    }
    /* 6th-order Richardson with h = 1e-3: truncation ~ (n h)^6 f ~ 1e-7 *
     * n^2 at worst for n = 15, rounding ~ eps/h ~ 1e-13; 1e-7 relative to
     * 1 + |f''| is a sound bar that a wrong sign or factor fails by O(1). */
    const char *nm[5] = {"Yt", "Yp", "Ytt", "Ytp", "Ypp"};
    for (int d = 0; d < 5; d++)
        CHECK(maxe[d] <= 1e-7, "%s vs Richardson: rel err %.3g", nm[d], maxe[d]);
    fprintf(stderr, "# derivative vs Richardson max rel err: %.2g %.2g %.2g %.2g %.2g\n",
            maxe[0], maxe[1], maxe[2], maxe[3], maxe[4]);
    free(buf);
    sh_basis_ws_free(w);
}

/* int Y_i Y_j dOmega = delta_ij norm2 by Gauss-Legendre x trapezoid, exact
 * for products of degree 2N with K = N+1, M = 2N+2 nodes. */
static double ortho_err(int N)
{
    int nc = SH_NCOEF(N), K = N + 1, M = 2 * N + 2;
    double *gx = malloc(2 * K * sizeof(double)), *gw = gx + K;
    double *Y = malloc(nc * sizeof(double));
    double *G = calloc((size_t)nc * nc, sizeof(double));
    sh_basis_ws *w = sh_basis_ws_alloc(N);
    sh_gauss_legendre(K, gx, gw);
    for (int i = 0; i < K; i++)
        for (int j = 0; j < M; j++) {
            sh_basis_eval(N, acos(gx[i]), 2 * M_PI * j / M, Y, NULL, NULL, NULL, NULL, NULL, w);
            double wt = gw[i] * 2 * M_PI / M;
            for (int a = 0; a < nc; a++) {
                double ya = wt * Y[a];
                for (int b = a; b < nc; b++)
                    G[(size_t)a * nc + b] += ya * Y[b];
            }
        }
    double maxe = 0;
    for (int n = 0; n <= N; n++)
        for (int m = -n; m <= n; m++) {
            int a = SH_IDX(n, m);
            for (int b = a; b < nc; b++) {
                double ref = (a == b) ? sh_basis_norm2(n, m) : 0.0;
                double e = fabs(G[(size_t)a * nc + b] - ref);
                if (e > maxe) maxe = e;
            }
        }
    free(gx); free(Y); free(G);
    sh_basis_ws_free(w);
    return maxe;
}

static void test_orthogonality(void)
{
    /* sums of ~(N+1)(2N+2) O(1) terms: rounding ~ 1e-15 * sqrt(terms) */
    double e15 = ortho_err(15), e60 = ortho_err(60);
    CHECK(e15 <= 1e-13, "orthogonality N=15: %.3g", e15);
    CHECK(e60 <= 1e-12, "orthogonality N=60: %.3g", e60);
    fprintf(stderr, "# orthogonality max err: N=15 %.2g, N=60 %.2g\n", e15, e60);
}

/* Degree 60 and SH_NMAX at and near the poles: finite values, bounded by
 * the m = 0 bound sqrt((2n+1)/(4 pi)) (|K P| <= that for all m). */
static void test_high_degree_stability(void)
{
    int Ns[2] = {60, SH_NMAX};
    double ts[] = {0.0, 1e-300, 1e-12, 1e-6, 0.5, M_PI / 2, M_PI - 1e-12, M_PI};
    for (int a = 0; a < 2; a++) {
        int N = Ns[a], nc = SH_NCOEF(N);
        sh_basis_ws *w = sh_basis_ws_alloc(N);
        double *B = malloc(6 * nc * sizeof(double));
        int bad = 0;
        for (unsigned i = 0; i < sizeof ts / sizeof ts[0]; i++) {
            sh_basis_eval(N, ts[i], 1.234, B, B + nc, B + 2 * nc, B + 3 * nc, B + 4 * nc,
                          B + 5 * nc, w);
            for (int k = 0; k < 6 * nc; k++)
                if (!isfinite(B[k])) bad++;
            for (int n = 0; n <= N; n++)
                for (int m = -n; m <= n; m++)
                    if (fabs(B[SH_IDX(n, m)]) > sqrt((2.0 * n + 1) / (4 * M_PI)) * (1 + 1e-12))
                        bad++;
        }
        CHECK(bad == 0, "N=%d: %d non-finite or unbounded values", N, bad);
        /* at the pole only m = 0 survives: Y_n^0(0) = sqrt((2n+1)/(4 pi)) */
        sh_basis_eval(N, 0.0, 0.3, B, NULL, NULL, NULL, NULL, NULL, w);
        double e = 0;
        for (int n = 0; n <= N; n++)
            for (int m = -n; m <= n; m++) {
                double ref = m == 0 ? sqrt((2.0 * n + 1) / (4 * M_PI)) : 0.0;
                e = fmax(e, fabs(B[SH_IDX(n, m)] - ref));
            }
        /* the n-recurrence at x = 1 accumulates ~n eps relative */
        CHECK(e <= 1e-12 * N, "N=%d pole values err %.3g", N, e);
        free(B);
        sh_basis_ws_free(w);
    }
    CHECK(sh_basis_ws_alloc(-1) == NULL, "negative degree accepted");
    CHECK(sh_basis_ws_alloc(SH_NMAX + 1) == NULL, "degree above SH_NMAX accepted");
}

/* Our Gauss-Legendre rule against GSL's tabulated one (exact tables for
 * small n) and the weight sum 2 for large n. */
static void test_gauss_legendre(void)
{
    double x[400], w[400], e = 0;
    for (int n = 1; n <= 20; n++) {
        sh_gauss_legendre(n, x, w);
        gsl_integration_glfixed_table *t = gsl_integration_glfixed_table_alloc(n);
        for (int i = 0; i < n; i++) {
            double xi, wi;
            gsl_integration_glfixed_point(-1, 1, i, &xi, &wi, t);
            /* GSL lists nodes in its own order: find ours */
            int jb = 0;
            for (int j = 1; j < n; j++)
                if (fabs(x[j] - xi) < fabs(x[jb] - xi)) jb = j;
            e = fmax(e, fmax(fabs(x[jb] - xi), fabs(w[jb] - wi)));
        }
        gsl_integration_glfixed_table_free(t);
    }
    /* tabulated nodes are correctly rounded; Newton gets within a few ulp */
    CHECK(e <= 1e-14, "GL nodes/weights vs GSL: %.3g", e);
    for (int n = 50; n <= 400; n += 50) {
        sh_gauss_legendre(n, x, w);
        double s = 0, m2 = 0;
        for (int i = 0; i < n; i++) s += w[i], m2 += w[i] * x[i] * x[i];
        /* sum of n positive weights: rounding ~ n eps */
        CHECK(fabs(s - 2) <= 1e-13 && fabs(m2 - 2.0 / 3) <= 1e-13,
              "GL n=%d: sum w - 2 = %.3g, sum w x^2 - 2/3 = %.3g", n, s - 2, m2 - 2.0 / 3);
    }
}

int main(void)
{
    rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 12345);
    RUN(test_values_against_gsl);
    RUN(test_dtheta_against_gsl);
    RUN(test_derivatives_fd);
    RUN(test_gauss_legendre);
    RUN(test_orthogonality);
    RUN(test_high_degree_stability);
    gsl_rng_free(rng);
    CHECK_EXIT();
}
