/* Unit tests for lib/mass.c: exact (divergence theorem + Gauss-Legendre)
 * and simplex (paper) mass properties. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "check.h"
#include "shdda/basis.h"
#include "shdda/io.h"
#include "shdda/mass.h"
#include "shdda/shape.h"
#include "shdda/status.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

static const double Y00 = 0.28209479177387814347; /* 1/(2 sqrt(pi)) */

static double rel(double a, double b) { return fabs(a - b) / fabs(b); }

/* Ellipsoid x = (a sin t cos p, b sin t sin p, c cos t) + x0 as degree-1
 * coefficients: Y_1^1 = -sqrt(3/(8pi)) sin t cos p, Y_1^-1 = -sqrt(3/(8pi))
 * sin t sin p, Y_1^0 = sqrt(3/(4pi)) cos t, Y_0^0 = 1/(2 sqrt(pi)).
 * Degree N >= 1 (higher coefficients zero). */
static sh_shape *ellipsoid(int N, double a, double b, double c,
                           const double x0[3])
{
    sh_shape *s = sh_shape_alloc(N);
    if (!s)
        return NULL;
    int nc = s->nc;
    double k11 = sqrt(8.0 * M_PI / 3.0), k10 = sqrt(4.0 * M_PI / 3.0);
    s->coef[0 * nc + SH_IDX(1, 1)] = -a * k11;
    s->coef[1 * nc + SH_IDX(1, -1)] = -b * k11;
    s->coef[2 * nc + SH_IDX(1, 0)] = c * k10;
    for (int q = 0; q < 3; q++)
        s->coef[q * nc + 0] = (x0 ? x0[q] : 0.0) / Y00;
    return s;
}

/* Random rotation matrix from a random unit quaternion. */
static void random_rot(unsigned *seed, double q[4], double R[9])
{
    double n = 0;
    for (int i = 0; i < 4; i++) {
        q[i] = (double)rand_r(seed) / RAND_MAX - 0.5;
        n += q[i] * q[i];
    }
    n = sqrt(n);
    for (int i = 0; i < 4; i++)
        q[i] /= n;
    sh_quat_to_mat(q, R);
}

static void rotate_coef(sh_shape *s, const double R[9])
{
    int nc = s->nc;
    double *c = malloc(3 * (size_t)nc * sizeof(double));
    memcpy(c, s->coef, 3 * (size_t)nc * sizeof(double));
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < nc; k++)
            s->coef[i * nc + k] = R[3 * i] * c[k] + R[3 * i + 1] * c[nc + k] +
                                  R[3 * i + 2] * c[2 * nc + k];
    free(c);
}

static sh_shape *load_anm(const char *path, int N)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    if (sh_anm_read(path, N, &a, &st) != SH_OK) {
        fprintf(stderr, "  %s: %s\n", path, st.msg);
        return NULL;
    }
    if (sh_anm_to_shape(a, &s, &st) != SH_OK) {
        fprintf(stderr, "  %s: %s\n", path, st.msg);
        s = NULL;
    }
    sh_anm_free(a);
    return s;
}

/* ------------------------------------------------------------------------*/

static void test_sphere_coefficients(void)
{
    /* the degree-1 coefficients really describe x = r u (check with the
     * reference evaluator) */
    sh_shape *s = ellipsoid(3, 2.0, 2.0, 2.0, NULL);
    sh_basis_ws *bw = sh_basis_ws_alloc(3);
    CHECK(s && bw, "alloc");
    if (!s || !bw)
        goto out;
    for (int i = 0; i < 7; i++) {
        double t = 0.1 + 0.45 * i, p = 0.3 + 0.9 * i;
        sh_surf_point sp;
        sh_coef_eval(3, s->coef, t, p, 0, &sp, bw);
        double ex[3] = {2 * sin(t) * cos(p), 2 * sin(t) * sin(p), 2 * cos(t)};
        for (int q = 0; q < 3; q++)
            /* rounding only */
            CHECK_CLOSE(sp.x[q], ex[q], 1e-14, "sphere point");
    }
out:
    sh_basis_ws_free(bw);
    sh_shape_free(s);
}

static void test_sphere(void)
{
    sh_status st;
    double r = 2.0;
    sh_shape *s = ellipsoid(1, r, r, r, NULL);
    sh_mass m;
    CHECK(s && sh_mass_exact(s, &m, &st) == SH_OK, "exact: %s", st.msg);
    double V = 4.0 / 3.0 * M_PI * r * r * r, I = 0.4 * V * r * r;
    /* polynomial integrand, exact quadrature: only rounding remains */
    CHECK_CLOSE(m.volume, V, 1e-12 * V, "sphere volume");
    for (int i = 0; i < 3; i++) {
        CHECK_CLOSE(m.centroid[i], 0.0, 1e-12 * r, "sphere centroid");
        for (int j = 0; j < 3; j++)
            CHECK_CLOSE(m.inertia[3 * i + j], i == j ? I : 0.0, 1e-12 * I,
                        "sphere inertia");
        CHECK_CLOSE(m.principal[i], I, 1e-12 * I, "sphere principal");
    }
    /* area integrand is constant for the sphere: exact */
    CHECK_CLOSE(m.area, 4 * M_PI * r * r, 1e-12 * 4 * M_PI * r * r, "area");
    CHECK_CLOSE(m.esd, 2 * r, 1e-12 * r, "esd");
    CHECK_CLOSE(m.sphericity, 1.0, 1e-12, "sphericity");
    /* bbox from the 65x65 grid + poles: poles give z exactly; x,y extreme
     * sampled within cos(pi/130)-ish of the true value */
    CHECK_CLOSE(m.bbox[4], -r, 1e-12, "bbox zmin (pole)");
    CHECK_CLOSE(m.bbox[5], r, 1e-12, "bbox zmax (pole)");
    CHECK_CLOSE(m.bbox[1], r, 1e-3 * r, "bbox xmax (grid)");
    CHECK_CLOSE(m.r_min, r, 1e-12, "r_min");
    CHECK_CLOSE(m.r_max, r, 1e-12, "r_max");
    double ax[9];
    memcpy(ax, m.axes, sizeof ax);
    double det = ax[0] * (ax[4] * ax[8] - ax[5] * ax[7]) -
                 ax[1] * (ax[3] * ax[8] - ax[5] * ax[6]) +
                 ax[2] * (ax[3] * ax[7] - ax[4] * ax[6]);
    CHECK_CLOSE(det, 1.0, 1e-12, "axes right-handed orthonormal");
    sh_shape_free(s);

    /* off-centre sphere, also at a higher degree (zero coefficients) */
    double x0[3] = {0.7, -1.3, 2.9};
    s = ellipsoid(6, r, r, r, x0);
    CHECK(s && sh_mass_exact(s, &m, &st) == SH_OK, "exact: %s", st.msg);
    CHECK_CLOSE(m.volume, V, 1e-12 * V, "off-centre volume");
    for (int i = 0; i < 3; i++) {
        /* rounding, scaled by the largest length involved */
        CHECK_CLOSE(m.centroid[i], x0[i], 1e-12 * (r + 3), "off-centre centroid");
        CHECK_CLOSE(m.principal[i], I, 1e-12 * I * 4, "off-centre principal");
        for (int j = 0; j < 3; j++)
            CHECK_CLOSE(m.inertia[3 * i + j], i == j ? I : 0.0, 1e-12 * I * 4,
                        "off-centre inertia");
    }
    /* moments about the body origin: Sx = V x0, Sxx = V (x0^2 + r^2/5) */
    CHECK_CLOSE(m.moments[1], V * x0[0], 1e-12 * V * 3, "Sx");
    CHECK_CLOSE(m.moments[4], V * (x0[0] * x0[0] + r * r / 5),
                1e-12 * V * 10, "Sxx");
    CHECK_CLOSE(m.moments[9], V * x0[0] * x0[1], 1e-12 * V * 10, "Sxy");
    CHECK_CLOSE(m.r_max, r, 1e-12 * 3, "off-centre r_max about centroid");
    sh_shape_free(s);
}

static void test_ellipsoid(void)
{
    sh_status st;
    double a = 1.0, b = 0.7, c = 0.4;
    double V = 4.0 / 3.0 * M_PI * a * b * c;
    double Id[3] = {(b * b + c * c) * V / 5, (a * a + c * c) * V / 5,
                    (a * a + b * b) * V / 5};
    sh_shape *s = ellipsoid(2, a, b, c, NULL);
    sh_mass m;
    CHECK(s && sh_mass_exact(s, &m, &st) == SH_OK, "exact: %s", st.msg);
    CHECK_CLOSE(m.volume, V, 1e-12 * V, "ellipsoid volume");   /* rounding */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            CHECK_CLOSE(m.inertia[3 * i + j], i == j ? Id[i] : 0.0,
                        1e-12 * Id[0], "ellipsoid inertia");   /* rounding */
    /* ascending: z axis (a^2+b^2) largest, x axis (b^2+c^2) smallest */
    CHECK_CLOSE(m.principal[0], Id[0], 1e-12 * Id[0], "principal 0");
    CHECK_CLOSE(m.principal[2], Id[2], 1e-12 * Id[2], "principal 2");
    CHECK_CLOSE(fabs(m.axes[0]), 1.0, 1e-12, "axis 0 along x");
    CHECK_CLOSE(fabs(m.axes[8]), 1.0, 1e-12, "axis 2 along z");
    /* Area of the (1, .7, .4) ellipsoid, from Legendre's elliptic-integral
     * form (computed independently, 20 digits, mpmath): 6.6728... use the
     * Knud Thomsen bound only as a sanity band */
    {
        double p = 1.6075, ap = pow(a * b, p), bp = pow(a * c, p),
               cp = pow(b * c, p);
        double Sk = 4 * M_PI * pow((ap + bp + cp) / 3, 1 / p);
        /* Thomsen's formula is within 1.061 % */
        CHECK(fabs(m.area - Sk) < 0.0107 * Sk, "area %g vs Thomsen %g", m.area,
              Sk);
    }
    sh_shape_free(s);

    /* rotated and shifted: inertia R diag R^T, centroid = shift */
    unsigned seed = 12345;
    double q[4], R[9], x0[3] = {0.3, 0.2, -0.1};
    random_rot(&seed, q, R);
    s = ellipsoid(3, a, b, c, NULL);
    rotate_coef(s, R);
    for (int k = 0; k < 3; k++)
        s->coef[k * s->nc] += x0[k] / Y00;
    CHECK(sh_mass_exact(s, &m, &st) == SH_OK, "exact: %s", st.msg);
    CHECK_CLOSE(m.volume, V, 1e-12 * V, "rotated volume");
    for (int i = 0; i < 3; i++) {
        CHECK_CLOSE(m.centroid[i], x0[i], 1e-12, "rotated centroid");
        CHECK_CLOSE(m.principal[i], Id[i], 1e-12 * Id[2], "rotated principal");
        for (int j = 0; j < 3; j++) {
            double e = 0;
            for (int k = 0; k < 3; k++)
                e += R[3 * i + k] * Id[k] * R[3 * j + k];
            CHECK_CLOSE(m.inertia[3 * i + j], e, 1e-12 * Id[2],
                        "rotated inertia");
        }
        /* principal axis j is +-(column j of R) */
        double d = 0;
        for (int k = 0; k < 3; k++)
            d += m.axes[3 * k + i] * R[3 * k + i];
        CHECK_CLOSE(fabs(d), 1.0, 1e-10, "rotated principal axis"); /* eigvec
            rounding ~ eps / relative eigen-gap (gap 0.3) */
    }
    sh_shape_free(s);
}

static void test_errors(void)
{
    sh_status st;
    sh_mass m;
    /* inside-out sphere (x mirrored) -> negative volume */
    sh_shape *s = ellipsoid(1, -1.0, 1.0, 1.0, NULL);
    int rc = sh_mass_exact(s, &m, &st);
    CHECK(rc == SH_EINVAL && st.code == SH_EINVAL, "inside-out rc %d", rc);
    CHECK(strstr(st.msg, "volume -4.18") && strstr(st.msg, "not positive"),
          "message names the value: '%s'", st.msg);
    CHECK(sh_mass_simplex(s, 20, 20, &m, &st) == SH_EINVAL,
          "simplex inside-out");
    /* non-finite coefficient */
    s->coef[5] = NAN;
    rc = sh_mass_exact(s, &m, &st);
    CHECK(rc == SH_EINVAL && strstr(st.msg, "nan"), "NaN: %d '%s'", rc, st.msg);
    /* degenerate (all zero) */
    memset(s->coef, 0, 3 * (size_t)s->nc * sizeof(double));
    CHECK(sh_mass_exact(s, &m, &st) == SH_EINVAL, "zero shape");
    CHECK(sh_mass_exact(NULL, &m, &st) == SH_EUSAGE, "NULL shape");
    {   /* degree 0: a point, zero volume */
        sh_shape *p = sh_shape_alloc(0);
        p->coef[0] = 1.0;
        rc = sh_mass_exact(p, &m, &st);
        CHECK(rc == SH_EINVAL && strstr(st.msg, "volume 0 "),
              "degree 0: %d '%s'", rc, st.msg);
        sh_shape_free(p);
    }
    CHECK(sh_mass_simplex(s, 1, 20, &m, &st) == SH_EUSAGE, "tiny mesh");
    double mom[10] = {1, 0, 0, 0, 0.1, 0.1, INFINITY, 0, 0, 0};
    CHECK(sh_mass_from_moments(mom, &m, &st) == SH_EINVAL &&
              strstr(st.msg, "Szz"), "inf moment: '%s'", st.msg);
    sh_shape_free(s);
}

/* Independent check on real grains: with the radial form x = r u,
 *   int x^a dV = int r^(3+|a|) / (3+|a|) u^a dOmega,
 * evaluated with the reference basis on a Gauss x trapezoid grid that is
 * exact for these band-limited integrands. */
static int radial_moments(const char *path, int N, double mom[10])
{
    sh_anm *a = NULL;
    sh_status st;
    if (sh_anm_read(path, N, &a, &st) != SH_OK)
        return -1;
    int nc = SH_NCOEF(N), K = (5 * N + 4) / 2 + 2, M = 5 * N + 4;
    double *rc = malloc(nc * sizeof(double)), *Y = malloc(nc * sizeof(double));
    double *x = malloc(K * sizeof(double)), *w = malloc(K * sizeof(double));
    sh_basis_ws *bw = sh_basis_ws_alloc(N);
    sh_anm_radial_real(a, rc);
    sh_gauss_legendre(K, x, w);
    memset(mom, 0, 10 * sizeof(double));
    for (int i = 0; i < K; i++) {
        double t = acos(x[i]), s = sqrt(1 - x[i] * x[i]);
        for (int j = 0; j < M; j++) {
            double p = 2 * M_PI * j / M;
            sh_basis_eval(N, t, p, Y, NULL, NULL, NULL, NULL, NULL, bw);
            double r = 0;
            for (int k = 0; k < nc; k++)
                r += rc[k] * Y[k];
            double u[3] = {s * cos(p), s * sin(p), x[i]}, W = w[i] * 2 * M_PI / M;
            double r3 = r * r * r, r4 = r3 * r, r5 = r4 * r;
            mom[0] += W * r3 / 3;
            for (int q = 0; q < 3; q++) {
                mom[1 + q] += W * r4 / 4 * u[q];
                mom[4 + q] += W * r5 / 5 * u[q] * u[q];
            }
            mom[7] += W * r5 / 5 * u[1] * u[2];
            mom[8] += W * r5 / 5 * u[2] * u[0];
            mom[9] += W * r5 / 5 * u[0] * u[1];
        }
    }
    sh_basis_ws_free(bw);
    free(rc);
    free(Y);
    free(x);
    free(w);
    sh_anm_free(a);
    return 0;
}

static void test_radial_crosscheck(void)
{
    const char *path = SAMPLE_OTTAWA("20001");
    int N = 16;
    sh_shape *s = load_anm(path, N);
    CHECK(s != NULL, "load %s", path);
    if (!s)
        return;
    CHECK(s->N == N + 1, "anm shape degree %d (want N+1)", s->N);
    sh_mass m;
    sh_status st;
    double ref[10];
    CHECK(sh_mass_exact(s, &m, &st) == SH_OK, "exact: %s", st.msg);
    CHECK(radial_moments(path, N, ref) == 0, "radial moments");
    /* both exact quadratures; differences are rounding of sums of ~1e4
     * terms and the anm->shape projection (~1e-14) */
    CHECK_CLOSE(m.moments[0], ref[0], 1e-12 * ref[0], "V vs radial");
    double L = cbrt(ref[0]);
    for (int q = 1; q < 4; q++)
        CHECK_CLOSE(m.moments[q], ref[q], 1e-12 * ref[0] * L, "S_i vs radial");
    for (int q = 4; q < 10; q++)
        CHECK_CLOSE(m.moments[q], ref[q], 1e-12 * ref[0] * L * L,
                    "S_ij vs radial");
    sh_shape_free(s);
}

struct ref_row { const char *id; int N; double V, S; };

static void test_real_grains(void)
{
    static const struct ref_row rows[] = {
        {"20001", 16, 1.016771e7, 2.975669e5},
        {"20001", 30, 1.025196e7, 3.508813e5},
        {"20002", 16, 2.617213e7, 5.048239e5},
        {"20013", 24, 1.907776e6, 9.90484e4},
        {"20039", 30, 5.284608e7, 7.524603e5},
        {"20066", 28, 1.260281e7, 3.119501e5},
        {"20066", 30, 1.260340e7, 3.131226e5},
        {"20072", 20, 4.918265e5, 4.278388e4},
        {"20072", 30, 4.939431e5, 4.895899e4},
        {"20076", 28, 2.483863e7, 4.480754e5},
        {"20076", 30, 2.483908e7, 4.489537e5},
        {"20088", 24, 5.449351e6, 1.944558e5},
        {"20088", 30, 5.451338e6, 1.981422e5},
    };
    char path[256];
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        snprintf(path, sizeof path, "samples/vcctl-ottawa-sand/Ottawa-sand-anm-%s.dat",
                 rows[i].id);
        sh_shape *s = load_anm(path, rows[i].N);
        CHECK(s != NULL, "load %s", path);
        if (!s)
            continue;
        sh_mass m;
        sh_status st;
        CHECK(sh_mass_exact(s, &m, &st) == SH_OK, "%s: %s", path, st.msg);
        /* table gives 7 significant digits: half a unit is <= 5e-7 rel */
        CHECK(rel(m.volume, rows[i].V) < 1e-6, "%s N=%d V %.9g vs %.7g",
              rows[i].id, rows[i].N, m.volume, rows[i].V);
        /* table S from a 200x400 grid, 7 digits; SOURCE.md suggests 1e-4 */
        CHECK(rel(m.area, rows[i].S) < 1e-4, "%s N=%d S %.9g vs %.7g",
              rows[i].id, rows[i].N, m.area, rows[i].S);
        fprintf(stderr, "# %s N=%d V rel %.2e  S rel %.2e  sphericity %.4f\n",
                rows[i].id, rows[i].N, rel(m.volume, rows[i].V),
                rel(m.area, rows[i].S), m.sphericity);
        sh_shape_free(s);
    }
    /* AZ coarse: V, S given to 6 digits -> 1e-6 / 1e-5-ish; the centroid
     * lies within 0.01 of the origin, r_min 2.28, r_max 9.29 (SOURCE.md) */
    static const struct ref_row az[] = {{"AZ", 20, 745.495, 507.577},
                                        {"AZ", 30, 745.835, 514.713}};
    for (int i = 0; i < 2; i++) {
        sh_shape *s = load_anm(SAMPLE_AZ, az[i].N);
        CHECK(s != NULL, "load AZ");
        if (!s)
            continue;
        sh_mass m;
        sh_status st;
        CHECK(sh_mass_exact(s, &m, &st) == SH_OK, "AZ: %s", st.msg);
        /* 6 significant digits given: half a unit ~ 7e-7 rel; allow 1e-6 */
        CHECK(rel(m.volume, az[i].V) < 1e-6, "AZ N=%d V %.9g vs %.6f", az[i].N,
              m.volume, az[i].V);
        /* 6 digits: half a unit ~ 1e-6; area grid converged to ~1e-6 */
        CHECK(rel(m.area, az[i].S) < 1e-5, "AZ N=%d S %.9g vs %.6f", az[i].N,
              m.area, az[i].S);
        if (az[i].N == 30) {
            double c = sqrt(m.centroid[0] * m.centroid[0] +
                            m.centroid[1] * m.centroid[1] +
                            m.centroid[2] * m.centroid[2]);
            CHECK(c < 0.01, "AZ centroid offset %g", c);
            CHECK(fabs(m.esd - 11.252) < 1e-3, "AZ esd %g", m.esd);
            /* r range from the 65x65 grid, approximate: 2 digits given */
            CHECK(fabs(m.r_min - 2.28) < 0.02 && fabs(m.r_max - 9.29) < 0.02,
                  "AZ r range %g %g", m.r_min, m.r_max);
        }
        fprintf(stderr, "# AZ N=%d V rel %.2e  S rel %.2e\n", az[i].N,
                rel(m.volume, az[i].V), rel(m.area, az[i].S));
        sh_shape_free(s);
    }
}

/* The same surface in the second chart (rotated parameterisation) must
 * give the same integrals: checks the theta/phi derivative path. */
static void test_second_chart(void)
{
    sh_shape *s = load_anm(SAMPLE_OTTAWA("20013"), 24);
    sh_status st;
    CHECK(s && sh_shape_prepare(s, &st) == SH_OK, "prepare: %s", st.msg);
    if (!s || !s->prepared) {
        sh_shape_free(s);
        return;
    }
    sh_shape *t = sh_shape_copy(s);
    memcpy(t->coef, s->coef2, 3 * (size_t)s->nc * sizeof(double));
    sh_mass a = s->mass, b;
    CHECK(sh_mass_exact(t, &b, &st) == SH_OK, "chart 2: %s", st.msg);
    /* exact quadrature of the same polynomial surface: rounding plus the
     * chart-2 coefficient computation (~1e-14) */
    CHECK_CLOSE(b.volume, a.volume, 1e-12 * a.volume, "chart-2 volume");
    for (int i = 0; i < 3; i++)
        CHECK_CLOSE(b.principal[i], a.principal[i], 1e-11 * a.principal[2],
                    "chart-2 principal");
    /* area is spectrally converged on both grids */
    CHECK_CLOSE(b.area, a.area, 1e-8 * a.area, "chart-2 area");
    sh_shape_free(t);
    sh_shape_free(s);
}

static void test_pose_invariance(void)
{
    sh_shape *s = load_anm(SAMPLE_OTTAWA("20088"), 24);
    sh_status st;
    CHECK(s && sh_shape_prepare(s, &st) == SH_OK, "prepare: %s", st.msg);
    if (!s || !s->prepared) {
        sh_shape_free(s);
        return;
    }
    unsigned seed = 777;
    for (int trial = 0; trial < 3; trial++) {
        sh_pose p;
        double R[9];
        sh_pose_identity(&p);
        random_rot(&seed, p.q, R);
        p.pos[0] = 100.0 * trial - 37.0;
        p.pos[1] = 12.5;
        p.pos[2] = -250.0 + trial;
        p.scale = trial == 2 ? 0.5 : 1.0;
        sh_shape *t = sh_shape_alloc(s->N);
        sh_pose_world_coef(&p, s, t->coef);
        sh_mass a = s->mass, b;
        CHECK(sh_mass_exact(t, &b, &st) == SH_OK, "posed: %s", st.msg);
        double s3 = p.scale * p.scale * p.scale, s5 = s3 * p.scale * p.scale;
        /* exact quadrature; moments about a far origin lose ~|pos|/size
         * digits in the parallel-axis subtraction, so 1e-11 */
        CHECK_CLOSE(b.volume, a.volume * s3, 1e-12 * a.volume * s3, "volume");
        for (int i = 0; i < 3; i++) {
            CHECK_CLOSE(b.principal[i], a.principal[i] * s5,
                        1e-11 * a.principal[2] * s5, "principal");
            CHECK_CLOSE(b.centroid[i], p.pos[i], 1e-11 * 300, "centroid");
        }
        CHECK_CLOSE(b.area, a.area * p.scale * p.scale,
                    1e-10 * a.area, "area");
        sh_shape_free(t);
    }
    sh_shape_free(s);
}

static void test_simplex(void)
{
    sh_shape *s = load_anm(SAMPLE_OTTAWA("20001"), 16);
    sh_status st;
    CHECK(s && sh_shape_prepare(s, &st) == SH_OK, "prepare: %s", st.msg);
    if (!s || !s->prepared) {
        sh_shape_free(s);
        return;
    }
    sh_mass ex = s->mass, m65, m130, m260;
    CHECK(sh_mass_simplex(s, 65, 65, &m65, &st) == SH_OK, "65: %s", st.msg);
    CHECK(sh_mass_simplex(s, 130, 130, &m130, &st) == SH_OK, "130: %s", st.msg);
    CHECK(sh_mass_simplex(s, 260, 260, &m260, &st) == SH_OK, "260: %s", st.msg);
    double e65 = rel(m65.volume, ex.volume), e130 = rel(m130.volume, ex.volume),
           e260 = rel(m260.volume, ex.volume);
    double i65 = rel(m65.principal[2], ex.principal[2]);
    fprintf(stderr, "# simplex 65x65 volume rel err = %.3e  (130: %.3e, "
            "260: %.3e; ratios %.2f %.2f)\n", e65, e130, e260, e65 / e130,
            e130 / e260);
    fprintf(stderr, "# simplex 65x65 largest principal moment rel err = %.3e, "
            "area rel err = %.3e\n", i65, rel(m65.area, ex.area));
    /* paper / SPEC: about 3e-3 at 65x65 */
    CHECK(e65 > 1e-4 && e65 < 1e-2, "simplex 65 error %g", e65);
    /* O(h^2): doubling the grid divides the error by ~4 */
    CHECK(e65 / e130 > 3.0 && e65 / e130 < 5.0, "ratio 65/130 %g", e65 / e130);
    CHECK(e130 / e260 > 3.0 && e130 / e260 < 5.0, "ratio 130/260 %g",
          e130 / e260);
    /* inscribed polyhedron: smaller volume and area */
    CHECK(m65.volume < ex.volume && m65.area < ex.area, "inscribed");
    CHECK(i65 < 2e-2, "simplex principal moment error %g", i65);

    /* unprepared copy: built-in mesh with the same layout, same answer */
    sh_shape *u = sh_shape_alloc(s->N);
    memcpy(u->coef, s->coef, 3 * (size_t)s->nc * sizeof(double));
    sh_mass mu;
    CHECK(sh_mass_simplex(u, 65, 65, &mu, &st) == SH_OK, "unprepared: %s",
          st.msg);
    /* identical mesh up to evaluation rounding */
    CHECK_CLOSE(mu.volume, m65.volume, 1e-12 * ex.volume, "unprepared mesh");
    CHECK_CLOSE(mu.area, m65.area, 1e-12 * ex.area, "unprepared mesh area");
    sh_shape_free(u);

    /* sphere: inscribed mesh, volume error ~ (pi/65)^2 order */
    sh_shape *sp = ellipsoid(1, 1, 1, 1, NULL);
    CHECK(sh_mass_simplex(sp, 65, 65, &mu, &st) == SH_OK, "sphere: %s", st.msg);
    double es = rel(mu.volume, 4 * M_PI / 3);
    CHECK(es > 1e-4 && es < 1e-2, "sphere simplex err %g", es);
    CHECK_CLOSE(mu.centroid[2], 0.0, 1e-3, "sphere simplex centroid");
    sh_shape_free(sp);
    sh_shape_free(s);

    /* diagnostics on two more grains (no assertion beyond the band) */
    static const struct { const char *path; int N; } more[] = {
        {SAMPLE_OTTAWA("20076"), 28}, {SAMPLE_AZ, 20}};
    for (int i = 0; i < 2; i++) {
        sh_shape *g = load_anm(more[i].path, more[i].N);
        sh_mass ge, gs;
        CHECK(g && sh_mass_exact(g, &ge, &st) == SH_OK &&
                  sh_mass_simplex(g, 65, 65, &gs, &st) == SH_OK,
              "%s", more[i].path);
        if (g) {
            double e = rel(gs.volume, ge.volume);
            fprintf(stderr, "# simplex 65x65 %s N=%d: volume rel err %.3e, "
                    "largest principal %.3e\n", more[i].path, more[i].N, e,
                    rel(gs.principal[2], ge.principal[2]));
            CHECK(e > 1e-4 && e < 1e-2, "simplex error %g", e);
        }
        sh_shape_free(g);
    }
}

/* bbox: matches the brute-force grid of the reference evaluator */
static void test_bbox(void)
{
    sh_shape *s = load_anm(SAMPLE_OTTAWA("20066"), 28);
    CHECK(s != NULL, "load");
    if (!s)
        return;
    sh_mass m;
    sh_status st;
    CHECK(sh_mass_exact(s, &m, &st) == SH_OK, "exact: %s", st.msg);
    sh_basis_ws *bw = sh_basis_ws_alloc(s->N);
    double bb[6] = {INFINITY, -INFINITY, INFINITY, -INFINITY, INFINITY,
                    -INFINITY};
    double rmin = INFINITY, rmax = 0;
    for (int i = -1; i <= 65; i++) {
        int np = (i < 0 || i == 65) ? 1 : 65;
        double t = i < 0 ? 0.0 : i == 65 ? M_PI : (i + 0.5) * M_PI / 65;
        for (int j = 0; j < np; j++) {
            sh_surf_point p;
            sh_coef_eval(s->N, s->coef, t, 2 * M_PI * j / 65, 0, &p, bw);
            double r = 0;
            for (int q = 0; q < 3; q++) {
                if (p.x[q] < bb[2 * q]) bb[2 * q] = p.x[q];
                if (p.x[q] > bb[2 * q + 1]) bb[2 * q + 1] = p.x[q];
                r += (p.x[q] - m.centroid[q]) * (p.x[q] - m.centroid[q]);
            }
            r = sqrt(r);
            if (r < rmin) rmin = r;
            if (r > rmax) rmax = r;
        }
    }
    double L = m.esd;
    for (int q = 0; q < 6; q++)
        CHECK_CLOSE(m.bbox[q], bb[q], 1e-12 * L, "bbox vs reference grid");
    CHECK_CLOSE(m.r_min, rmin, 1e-12 * L, "r_min");   /* same points */
    CHECK_CLOSE(m.r_max, rmax, 1e-12 * L, "r_max");
    sh_basis_ws_free(bw);
    sh_shape_free(s);
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static void test_timing(void)
{
    /* diagnostic only (no timing assertion: machines are noisy) */
    sh_shape *s = load_anm(SAMPLE_OTTAWA("20001"), 14);   /* degree 15 */
    CHECK(s != NULL, "load");
    if (!s)
        return;
    sh_mass m;
    sh_status st;
    int reps = 20;
    double t0 = now();
    for (int i = 0; i < reps; i++)
        CHECK(sh_mass_exact(s, &m, &st) == SH_OK, "exact: %s", st.msg);
    double t1 = now();
    fprintf(stderr, "# sh_mass_exact N=%d: %.3f ms per shape\n", s->N,
            (t1 - t0) / reps * 1e3);
    sh_shape_free(s);
}

int main(void)
{
    RUN(test_sphere_coefficients);
    RUN(test_sphere);
    RUN(test_ellipsoid);
    RUN(test_errors);
    RUN(test_radial_crosscheck);
    RUN(test_real_grains);
    RUN(test_second_chart);
    RUN(test_pose_invariance);
    RUN(test_simplex);
    RUN(test_bbox);
    RUN(test_timing);
    CHECK_EXIT();
}
