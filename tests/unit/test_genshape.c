/* Random real-like grains (shdda/genshape.h): descriptor statistics of the
 * generated grains against the shipped Ottawa grains, star-shapedness,
 * determinism, the conversion to a shape. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "check.h"
#include "shdda.h"
#include "shdda/fit.h"
#include "shdda/genshape.h"

#define NR 12           /* radial degree used here */
#define J 8
static const char *ids[J] = {"20001", "20002", "20013", "20039",
                             "20066", "20072", "20076", "20088"};

static sh_genshape_model *model(void)
{
    sh_anm *a[J];
    sh_status st;
    for (int j = 0; j < J; j++) {
        char path[256];
        snprintf(path, sizeof path, SAMPLE_OTTAWA("%s"), ids[j]);
        CHECK(sh_anm_read(path, NR, &a[j], &st) == SH_OK, "%s: %s", path,
              st.msg);
    }
    sh_genshape_model *m = NULL;
    CHECK(sh_genshape_model_from_anm(J, (const sh_anm *const *)a, NR, &m,
                                     &st) == SH_OK, "model: %s", st.msg);
    for (int j = 0; j < J; j++)
        sh_anm_free(a[j]);
    return m;
}

/* Per degree, the mean and standard deviation of ln A_n over K generated
 * grains against the sources' mu_n and sample sd s_n: with the
 * star-shapedness test off (star = 0: the model itself), and on (star = 1:
 * what sh-pack uses; every grain certified star-shaped). */
static void run_statistics(int star)
{
    sh_genshape_model *m = model();
    if (!m)
        return;
    if (!star)
        m->r_min_rel = -INFINITY;
    enum { K = 200 };
    double *rc = malloc(sizeof(double) * SH_NCOEF(NR));
    double A[NR + 1], sum[NR + 1] = {0}, sum2[NR + 1] = {0};
    int rejected = 0;
    sh_status st;
    for (long k = 0; k < K; k++) {
        int tries = 0;
        CHECK(sh_genshape_radial(m, 7, k, rc, &tries, &st) == SH_OK,
              "grain %ld: %s", k, st.msg);
        rejected += tries - 1;
        double rlo, rmax;
        sh_genshape_radius_bounds(NR, rc, &rlo, &rmax, &st);
        /* star-shaped: the certified lower bound of r is positive */
        if (star)
            CHECK(rlo > 0 && rmax > rlo, "grain %ld: r_lo %g r_max %g", k,
                  rlo, rmax);
        sh_genshape_spectrum(NR, rc, A);
        for (int n = 0; n <= NR; n++) {
            double la = log(fmax(A[n], 1e-300));
            sum[n] += la;
            sum2[n] += la * la;
        }
    }
    /* rejected fraction of the draws.  The Ottawa grains are elongated
     * (r_max / r_mean up to 2.1, r_min / r_mean down to 0.34 at degree 12),
     * so random phases make a few non-star draws (about 8 %). */
    double f = (double)rejected / (K + rejected);
    if (!star)
        CHECK(rejected == 0, "%d draws rejected with the test off", rejected);
    else
        CHECK(f < 0.2, "%.1f %% of the draws rejected", 100 * f);
    for (int n = 0; n <= NR; n++) {
        if (n == 1) {
            /* degree 1 (a translation) is not generated */
            CHECK(sum[1] / K < -600, "degree 1 present: %g", sum[1] / K);
            continue;
        }
        double s2 = 0;
        for (int j = 0; j < J; j++)
            s2 += m->dev[j * (NR + 1) + n] * m->dev[j * (NR + 1) + n];
        double s = sqrt(s2 / (J - 1));
        double mean = sum[n] / K, var = sum2[n] / K - mean * mean;
        double sd = sqrt(fmax(var, 0));
        /* ln A_n is Gaussian(mu_n, s_n^2) by construction (the phases do
         * not enter A_n).  The mean of K draws has standard error
         * s_n / sqrt(K): allow 4.5 of them (two-sided p = 7e-6 per degree).
         * Rejecting a fraction f of the draws can move the mean of a
         * variable of sd s by at most s sqrt(f / (1 - f)) (Cauchy-Schwarz
         * on the indicator of the rejected event). */
        double tol = 4.5 * s / sqrt(K) + s * sqrt(f / (1 - f)) + 1e-12;
        CHECK(fabs(mean - m->mu[n]) <= tol,
              "degree %d: mean ln A %.5f vs sources %.5f (s %.4f, tol %.4f)",
              n, mean, m->mu[n], s, tol);
        /* the sample sd of K Gaussian draws has relative standard error
         * 1/sqrt(2K) = 5 %; allow 5 of them (25 %) without rejections */
        if (!star)
            CHECK(fabs(sd - s) <= 5 * s / sqrt(2.0 * K) + 1e-12,
                  "degree %d: sd ln A %.4f vs sources %.4f", n, sd, s);
    }
    /* the source spectra themselves: roundness A_2/A_0 of a sand grain is a
     * few per cent to tens of per cent, roughness decays with degree */
    CHECK(exp(m->mu[2] - m->mu[0]) > 0.01 && exp(m->mu[2] - m->mu[0]) < 0.5,
          "A_2/A_0 = %g", exp(m->mu[2] - m->mu[0]));
    CHECK(m->mu[NR] < m->mu[2], "spectrum does not decay");
    free(rc);
    sh_genshape_model_free(m);
}

static void test_statistics(void) { run_statistics(0); }
static void test_statistics_star(void) { run_statistics(1); }

/* same (seed, k): same grain, in any order; other k or seed: different */
static void test_determinism(void)
{
    sh_genshape_model *m = model();
    if (!m)
        return;
    size_t nc = SH_NCOEF(NR);
    double *a = malloc(sizeof(double) * nc), *b = malloc(sizeof(double) * nc),
           *c = malloc(sizeof(double) * nc);
    sh_status st;
    sh_genshape_radial(m, 3, 5, a, NULL, &st);
    sh_genshape_radial(m, 3, 9, c, NULL, &st);
    sh_genshape_radial(m, 3, 5, b, NULL, &st);
    CHECK(memcmp(a, b, nc * sizeof(double)) == 0, "not reproducible");
    CHECK(memcmp(a, c, nc * sizeof(double)) != 0, "grains 5 and 9 equal");
    sh_genshape_radial(m, 4, 5, c, NULL, &st);
    CHECK(memcmp(a, c, nc * sizeof(double)) != 0, "seeds 3 and 4 equal");
    free(a);
    free(b);
    free(c);
    sh_genshape_model_free(m);
}

/* the shape is r(u) u (exact conversion), has a positive volume, and the fit
 * library's own non-star measure (normals facing the centre) is 0 */
static void test_shape(void)
{
    sh_genshape_model *m = model();
    if (!m)
        return;
    sh_status st;
    sh_shape *s = NULL;
    CHECK(sh_genshape_shape(m, 11, 2, &s, NULL, &st) == SH_OK, "shape: %s",
          st.msg);
    if (!s) {
        sh_genshape_model_free(m);
        return;
    }
    CHECK(s->N == NR + 1, "degree %d", s->N);
    CHECK(strcmp(s->name, "gen-11-2") == 0, "name %s", s->name);
    CHECK(s->mass.volume > 0, "volume %g", s->mass.volume);
    double *rc = malloc(sizeof(double) * SH_NCOEF(NR));
    sh_genshape_radial(m, 11, 2, rc, NULL, &st);
    sh_basis_ws *bw = sh_basis_ws_alloc(NR);
    double *Y = malloc(sizeof(double) * SH_NCOEF(NR));
    sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
    enum { NT = 24, NP = 48 };
    size_t np = 0;
    double *xyz = malloc(sizeof(double) * 3 * NT * NP),
           *nrm = malloc(sizeof(double) * 3 * NT * NP);
    double maxerr = 0;
    for (int i = 0; i < NT; i++)
        for (int j = 0; j < NP; j++) {
            double th = (i + 0.5) * M_PI / NT, ph = 2 * M_PI * j / NP;
            sh_surf_point p;
            sh_shape_eval(s, 0, th, ph, 1, &p, ws);
            sh_basis_eval(NR, th, ph, Y, NULL, NULL, NULL, NULL, NULL, bw);
            double r = 0;
            for (int k = 0; k < SH_NCOEF(NR); k++)
                r += rc[k] * Y[k];
            double u[3] = {sin(th) * cos(ph), sin(th) * sin(ph), cos(th)};
            for (int d = 0; d < 3; d++)
                maxerr = fmax(maxerr, fabs(p.x[d] - r * u[d]));
            memcpy(xyz + 3 * np, p.x, sizeof p.x);
            sh_surf_normal(&p, nrm + 3 * np);
            np++;
        }
    /* the conversion is an exact quadrature projection: rounding only */
    CHECK(maxerr < 1e-9 * rc[0], "r u vs shape: %g", maxerr);
    sh_fit_opts fo;
    sh_fit_opts_default(&fo);
    fo.N = 6;
    sh_fit_diag d;
    sh_shape *f = NULL;
    CHECK(sh_fit_points(np, xyz, nrm, &fo, &f, &d, &st) == SH_OK, "fit: %s",
          st.msg);
    CHECK(d.nonstar == 0, "non-star fraction %g", d.nonstar);
    sh_shape_free(f);
    free(xyz);
    free(nrm);
    free(Y);
    free(rc);
    sh_basis_ws_free(bw);
    sh_eval_ws_free(ws);
    sh_shape_free(s);
    sh_genshape_model_free(m);
}

/* bad sources: clear errors */
static void test_errors(void)
{
    sh_status st;
    double rc0[9] = {0, 1, 1, 1, 1, 1, 1, 1, 1},
           rc1[9] = {2, 0, 0, 0, 0, 0, 0, 0, 0};
    const double *p0 = rc0, *p1 = rc1;
    int deg = 2;
    sh_genshape_model *m = NULL;
    CHECK(sh_genshape_model_build(1, &p0, &deg, 2, &m, &st) == SH_EINVAL &&
              strstr(st.msg, "not positive"), "rc00 = 0: %s", st.msg);
    CHECK(sh_genshape_model_build(1, &p1, &deg, 2, &m, &st) == SH_EINVAL &&
              strstr(st.msg, "degree 2 has amplitude 0"), "A_2 = 0: %s",
          st.msg);
    CHECK(sh_genshape_model_build(1, &p1, &deg, 3, &m, &st) == SH_EINVAL &&
              strstr(st.msg, "below"), "degree: %s", st.msg);
    CHECK(m == NULL, "model on error");
}

int main(void)
{
    RUN(test_statistics);
    RUN(test_statistics_star);
    RUN(test_determinism);
    RUN(test_shape);
    RUN(test_errors);
    CHECK_EXIT();
}
