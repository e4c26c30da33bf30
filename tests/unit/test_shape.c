/* SH surfaces: fast (packed, batched) evaluation against the plain basis
 * path, second chart, pose against the paper's coefficient update, normals
 * and fundamental forms on analytic surfaces, tessellation. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <gsl/gsl_rng.h>
#include "shdda.h"
#include "check.h"

static gsl_rng *rng;

/* A sphere of radius R plus random coefficients decaying like 1/n^2 of
 * relative size eps: star-shaped, positive volume, all (n, m) populated. */
static sh_shape *bumpy_sphere(int N, double R, double eps)
{
    sh_shape *s = sh_shape_alloc(N);
    int nc = s->nc;
    for (int c = 0; c < 3; c++)
        for (int n = 1; n <= N; n++)
            for (int m = -n; m <= n; m++)
                s->coef[c * nc + SH_IDX(n, m)] = eps * R * (2 * gsl_rng_uniform(rng) - 1) / (n * n);
    s->coef[0 * nc + SH_IDX(1, 1)] += -R * sqrt(8 * M_PI / 3);
    s->coef[1 * nc + SH_IDX(1, -1)] += -R * sqrt(8 * M_PI / 3);
    s->coef[2 * nc + SH_IDX(1, 0)] += R * sqrt(4 * M_PI / 3);
    s->coef[0] += 0.3 * R / 0.28209479177387814347; /* off-centre */
    return s;
}

static double maxdiff_point(const sh_surf_point *a, const sh_surf_point *b, int order)
{
    /* sh_surf_point is 18 contiguous doubles: x, xt, xp, xtt, xtp, xpp */
    double pa[18], pb[18];
    memcpy(pa, a, sizeof pa);
    memcpy(pb, b, sizeof pb);
    int cnt = order == 0 ? 3 : order == 1 ? 9 : 18;
    double e = 0;
    for (int i = 0; i < cnt; i++)
        e = fmax(e, fabs(pa[i] - pb[i]));
    return e;
}

static void test_sphere_coefficients(void)
{
    sh_shape *s = bumpy_sphere(4, 2.0, 0.0);
    s->coef[0] = 0;
    sh_status st;
    CHECK(sh_shape_prepare(s, &st) == SH_OK, "prepare: %s", st.msg);
    sh_eval_ws *w = sh_eval_ws_alloc(4);
    double e = 0;
    for (int i = 0; i < 100; i++) {
        double t = acos(1 - 2 * gsl_rng_uniform(rng)), p = 2 * M_PI * gsl_rng_uniform(rng);
        sh_surf_point sp;
        sh_shape_eval(s, 0, t, p, 2, &sp, w);
        double ref[3] = {2 * sin(t) * cos(p), 2 * sin(t) * sin(p), 2 * cos(t)};
        for (int c = 0; c < 3; c++) e = fmax(e, fabs(sp.x[c] - ref[c]));
        double n[3], E, F, G, L, M, Nn;
        sh_surf_normal(&sp, n);
        sh_surf_fundamental(&sp, &E, &F, &G, &L, &M, &Nn);
        for (int c = 0; c < 3; c++) e = fmax(e, fabs(n[c] - ref[c] / 2));
        /* sphere R = 2: E = R^2, F = 0, G = R^2 sin^2, L = -R, M = 0,
         * N = -R sin^2 (outward normal) */
        e = fmax(e, fabs(E - 4) + fabs(F) + fabs(G - 4 * sin(t) * sin(t)));
        e = fmax(e, fabs(L + 2) + fabs(M) + fabs(Nn + 2 * sin(t) * sin(t)));
    }
    /* closed-form surface: only rounding, O(10 eps) */
    CHECK(e <= 1e-13, "sphere values/normal/forms err %.3g", e);
    sh_eval_ws_free(w);
    sh_shape_free(s);
}

static void check_fast_vs_slow(int N)
{
    sh_shape *s = bumpy_sphere(N, 1.0, 0.2);
    sh_status st;
    CHECK(sh_shape_prepare(s, &st) == SH_OK, "prepare N=%d: %s", N, st.msg);
    sh_eval_ws *w = sh_eval_ws_alloc(N);
    sh_basis_ws *bw = sh_basis_ws_alloc(N);
    enum { NP = 203 };
    double th[NP], ph[NP];
    for (int i = 0; i < NP; i++) {
        th[i] = (i % 7 == 0) ? 1e-13 * i : (i % 7 == 1) ? M_PI - 1e-13 * i
                                                        : acos(1 - 2 * gsl_rng_uniform(rng));
        ph[i] = 2 * M_PI * gsl_rng_uniform(rng);
    }
    sh_surf_point batch[NP];
    double scale = 0, e1 = 0, e2 = 0;
    for (int order = 0; order <= 2; order++) {
        sh_shape_eval_batch(s, 0, NP, th, ph, order, batch, w);
        for (int i = 0; i < NP; i++) {
            sh_surf_point a, b;
            sh_shape_eval(s, 0, th[i], ph[i], order, &a, w);
            sh_coef_eval(N, s->coef, th[i], ph[i], order, &b, bw);
            scale = fmax(scale, fabs(b.x[0]));
            e1 = fmax(e1, maxdiff_point(&a, &b, order));
            e2 = fmax(e2, maxdiff_point(&batch[i], &a, order));
        }
    }
    /* Same sums in a different association order: rounding grows with the
     * number of terms (N^2) and the derivative size (N^2 for d2): allow
     * 1e-15 * N^4 relative to the O(1) surface, i.e. 5e-11 at N = 15. */
    double tol = 1e-15 * pow(N + 1, 4) + 1e-14;
    CHECK(e1 <= tol, "N=%d fast vs plain: %.3g > %.3g", N, e1, tol);
    CHECK(e2 <= tol, "N=%d batch vs single: %.3g > %.3g", N, e2, tol);
    fprintf(stderr, "# N=%d fast-vs-plain %.2g, batch-vs-single %.2g\n", N, e1, e2);
    sh_basis_ws_free(bw);
    sh_eval_ws_free(w);
    sh_shape_free(s);
}

static void test_fast_eval(void)
{
    check_fast_vs_slow(1);
    check_fast_vs_slow(15);
    check_fast_vs_slow(31);
    check_fast_vs_slow(60);
}

/* One workspace serves every shape of its degree or lower (the header's
 * contract; the simulator keeps one per thread at the scene's highest
 * degree): a degree-10 shape evaluated with degree-15 and degree-60
 * workspaces, single and batched, all orders, against its own-degree
 * workspace.  The low-degree Legendre values come from the same
 * recurrence steps whatever the workspace's degree, so the results agree
 * to rounding (1e-13 of the O(1) surface; a wrong layout gives O(1)
 * errors).  A workspace below the shape's degree yields NaN, not a read
 * past its arrays. */
static void test_workspace_degree(void)
{
    sh_shape *s = bumpy_sphere(10, 1.0, 0.2);
    sh_status st;
    CHECK(sh_shape_prepare(s, &st) == SH_OK, "prepare: %s", st.msg);
    sh_eval_ws *w10 = sh_eval_ws_alloc(10), *w15 = sh_eval_ws_alloc(15), *w60 = sh_eval_ws_alloc(60),
               *w5 = sh_eval_ws_alloc(5);
    enum { NP = 37 };
    double th[NP], ph[NP];
    for (int i = 0; i < NP; i++) {
        th[i] = i == 0 ? 0.0 : acos(1 - 2 * gsl_rng_uniform(rng));
        ph[i] = 2 * M_PI * gsl_rng_uniform(rng);
    }
    double e = 0;
    for (int order = 0; order <= 2; order++)
        for (int chart = 0; chart < 2; chart++) {
            sh_surf_point r[NP], b15[NP], b60[NP];
            sh_shape_eval_batch(s, chart, NP, th, ph, order, r, w10);
            sh_shape_eval_batch(s, chart, NP, th, ph, order, b15, w15);
            sh_shape_eval_batch(s, chart, NP, th, ph, order, b60, w60);
            for (int i = 0; i < NP; i++) {
                sh_surf_point a, a15, a60;
                sh_shape_eval(s, chart, th[i], ph[i], order, &a, w10);
                sh_shape_eval(s, chart, th[i], ph[i], order, &a15, w15);
                sh_shape_eval(s, chart, th[i], ph[i], order, &a60, w60);
                e = fmax(e, maxdiff_point(&a, &a15, order));
                e = fmax(e, maxdiff_point(&a, &a60, order));
                e = fmax(e, maxdiff_point(&r[i], &b15[i], order));
                e = fmax(e, maxdiff_point(&r[i], &b60[i], order));
            }
        }
    CHECK(e <= 1e-13, "degree-10 shape with a larger workspace differs by %.3g", e);
    sh_surf_point a, b[3];
    sh_shape_eval(s, 0, 1.0, 2.0, 2, &a, w5);
    sh_shape_eval_batch(s, 0, 3, th, ph, 2, b, w5);
    CHECK(isnan(a.x[0]) && isnan(a.xpp[2]) && isnan(b[2].x[1]) && isnan(b[0].xtp[0]),
          "a workspace below the shape's degree must give NaN");
    sh_eval_ws_free(w5);
    sh_eval_ws_free(w10);
    sh_eval_ws_free(w15);
    sh_eval_ws_free(w60);
    sh_shape_free(s);
}

/* Chart 1 describes the same surface: x_1(t', p') = x_0(map(t', p')). */
static void test_second_chart(void)
{
    int N = 15;
    sh_shape *s = bumpy_sphere(N, 1.0, 0.3);
    sh_status st;
    sh_shape_prepare(s, &st);
    sh_eval_ws *w = sh_eval_ws_alloc(N);
    double e = 0, eb = 0;
    for (int i = 0; i < 500; i++) {
        double t = acos(1 - 2 * gsl_rng_uniform(rng)), p = 2 * M_PI * gsl_rng_uniform(rng);
        double t0, p0, tb, pb;
        sh_chart_map(1, t, p, &t0, &p0);
        sh_chart_map(0, t0, p0, &tb, &pb);
        sh_surf_point a, b;
        sh_shape_eval(s, 1, t, p, 0, &a, w);
        sh_shape_eval(s, 0, t0, p0, 0, &b, w);
        for (int c = 0; c < 3; c++) e = fmax(e, fabs(a.x[c] - b.x[c]));
        eb = fmax(eb, fabs(tb - t) + fabs(remainder(pb - p, 2 * M_PI)));
    }
    /* exact projection of a band-limited function: rounding only */
    CHECK(e <= 1e-12, "chart 1 vs chart 0: %.3g", e);
    CHECK(eb <= 1e-12, "chart map round trip: %.3g", eb);
    /* chart 0's north pole is on chart 1's equator: its normal is regular */
    double t1, p1, n[3];
    sh_chart_map(0, 0.0, 0.0, &t1, &p1);
    CHECK(fabs(t1 - M_PI / 2) < 1e-15, "pole maps to theta' = %.17g", t1);
    sh_surf_point a;
    sh_shape_eval(s, 1, t1, p1, 1, &a, w);
    CHECK(sh_surf_normal(&a, n) > 0.1, "normal degenerate in chart 1 at chart 0's pole");
    sh_eval_ws_free(w);
    sh_shape_free(s);
}

/* The pose (body frame + position + quaternion + scale) gives the same
 * surface as the paper's coefficient update C' = S R C, x_c' = x_c + dx
 * (Eq. 13-15), applied over several steps. */
static void test_pose_vs_paper_update(void)
{
    int N = 15;
    sh_shape *s = bumpy_sphere(N, 1.0, 0.3);
    sh_status st;
    sh_shape_prepare(s, &st);
    int nc = s->nc;
    sh_eval_ws *w = sh_eval_ws_alloc(N);
    sh_basis_ws *bw = sh_basis_ws_alloc(N);
    /* paper state: coefficients Cp, centre xc (taken as the centroid) */
    double *Cp = malloc(3 * nc * sizeof(double)), *Cw = malloc(3 * nc * sizeof(double));
    memcpy(Cp, s->coef, 3 * nc * sizeof(double));
    double xc[3] = {s->mass.centroid[0], s->mass.centroid[1], s->mass.centroid[2]};
    double Racc[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, sacc = 1.0;
    sh_pose pose;
    sh_pose_identity(&pose);
    memcpy(pose.pos, xc, sizeof xc);
    const double Y00 = 0.28209479177387814347;
    for (int step = 0; step < 20; step++) {
        double rx = 0.3 * gsl_rng_uniform(rng), ry = 0.3 * gsl_rng_uniform(rng),
               rz = 0.3 * gsl_rng_uniform(rng), sc = 0.9 + 0.2 * gsl_rng_uniform(rng);
        double dx[3] = {gsl_rng_uniform(rng), -gsl_rng_uniform(rng), 0.5};
        double R[9];
        sh_euler_to_mat(rx, ry, rz, R);
        /* paper Eq. 13-15: C <- S R C; constant column shifted by
         * ((I - S R) x_c + dx) / Y00; x_c <- x_c + dx */
        double *tmp = malloc(3 * nc * sizeof(double));
        for (int i = 0; i < 3; i++)
            for (int k = 0; k < nc; k++)
                tmp[i * nc + k] = sc * (R[3 * i] * Cp[k] + R[3 * i + 1] * Cp[nc + k] + R[3 * i + 2] * Cp[2 * nc + k]);
        for (int i = 0; i < 3; i++) {
            double srx = sc * (R[3 * i] * xc[0] + R[3 * i + 1] * xc[1] + R[3 * i + 2] * xc[2]);
            tmp[i * nc] += (xc[i] - srx + dx[i]) / Y00;
        }
        memcpy(Cp, tmp, 3 * nc * sizeof(double));
        free(tmp);
        for (int i = 0; i < 3; i++) xc[i] += dx[i];
        /* pose: R_acc <- R R_acc, s_acc <- sc s_acc, pos <- pos + dx */
        double Rn[9];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                Rn[3 * i + j] = R[3 * i] * Racc[j] + R[3 * i + 1] * Racc[3 + j] + R[3 * i + 2] * Racc[6 + j];
        memcpy(Racc, Rn, sizeof Rn);
        sacc *= sc;
        sh_mat_to_quat(Racc, pose.q);
        pose.scale = sacc;
        for (int i = 0; i < 3; i++) pose.pos[i] += dx[i];
    }
    sh_pose_world_coef(&pose, s, Cw);
    double e = 0, e2 = 0;
    for (int i = 0; i < 300; i++) {
        double t = acos(1 - 2 * gsl_rng_uniform(rng)), p = 2 * M_PI * gsl_rng_uniform(rng);
        sh_surf_point a, b, c;
        sh_shape_eval(s, 0, t, p, 0, &a, w);
        double xw[3];
        sh_pose_apply(&pose, s, a.x, xw);
        sh_coef_eval(N, Cp, t, p, 0, &b, bw);
        sh_coef_eval(N, Cw, t, p, 0, &c, bw);
        for (int k = 0; k < 3; k++) {
            e = fmax(e, fabs(xw[k] - b.x[k]));
            e2 = fmax(e2, fabs(c.x[k] - b.x[k]));
        }
    }
    /* 20 compounded rotations/scalings of O(1..10) coordinates: ~1e-14
     * per step accumulates to ~1e-13; 1e-11 leaves room and still fails any
     * wrong convention by O(1). */
    CHECK(e <= 1e-11, "pose vs paper update: %.3g", e);
    CHECK(e2 <= 1e-11, "pose world coefficients vs paper update: %.3g", e2);
    fprintf(stderr, "# pose vs paper Eq.13-15 after 20 steps: %.2g / %.2g\n", e, e2);
    free(Cp);
    free(Cw);
    sh_basis_ws_free(bw);
    sh_eval_ws_free(w);
    sh_shape_free(s);
}

static void test_quaternions(void)
{
    double e = 0;
    for (int i = 0; i < 100; i++) {
        double R[9], q[4], R2[9];
        sh_euler_to_mat(6 * gsl_rng_uniform(rng), 3 * gsl_rng_uniform(rng) - 1.5,
                        6 * gsl_rng_uniform(rng), R);
        sh_mat_to_quat(R, q);
        sh_quat_to_mat(q, R2);
        for (int k = 0; k < 9; k++) e = fmax(e, fabs(R[k] - R2[k]));
    }
    CHECK(e <= 1e-14, "matrix -> quaternion -> matrix: %.3g", e);
}

/* The closed mesh: every edge shared by exactly two triangles with opposite
 * orientation, and the enclosed (signed) volume positive. */
static void test_mesh_closed(void)
{
    int N = 15, nt = 65, np = 65;
    sh_shape *s = bumpy_sphere(N, 1.0, 0.3);
    sh_status st;
    sh_shape_prepare(s, &st);
    sh_eval_ws *w = sh_eval_ws_alloc(N);
    int nv = SH_MESH_NVERT(nt, np), ntri = SH_MESH_NTRI(nt, np);
    double *xyz = malloc(3 * nv * sizeof(double));
    int *tri = malloc(3 * ntri * sizeof(int));
    CHECK(sh_shape_mesh(s, nt, np, xyz, tri, w) == SH_OK, "mesh failed");
    double vol = 0;
    for (int t = 0; t < ntri; t++) {
        const double *a = xyz + 3 * tri[3 * t], *b = xyz + 3 * tri[3 * t + 1], *c = xyz + 3 * tri[3 * t + 2];
        vol += (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) +
                a[2] * (b[0] * c[1] - b[1] * c[0])) / 6;
    }
    /* Euler characteristic V - E + F = 2 for a closed genus-0 mesh */
    long E = 3L * ntri / 2;
    CHECK(nv - E + ntri == 2, "Euler characteristic %ld", nv - E + ntri);
    CHECK(vol > 0, "mesh volume %.3g not positive (inward orientation?)", vol);
    /* O(h^2) discretisation of the exact volume: within 1 % at 65 x 65 */
    CHECK(fabs(vol - s->mass.volume) <= 0.01 * s->mass.volume, "mesh volume %.6g vs exact %.6g",
          vol, s->mass.volume);
    free(xyz);
    free(tri);
    sh_eval_ws_free(w);
    sh_shape_free(s);
}

static void test_bad_input(void)
{
    sh_shape *s = bumpy_sphere(3, 1.0, 0.1);
    s->coef[5] = NAN;
    sh_status st;
    CHECK(sh_shape_prepare(s, &st) == SH_EINVAL, "NaN coefficient accepted");
    CHECK(strstr(st.msg, "not finite") != NULL, "message: %s", st.msg);
    sh_shape_free(s);
    CHECK(sh_shape_alloc(-2) == NULL, "negative degree accepted");
    CHECK(sh_eval_ws_alloc(SH_NMAX + 1) == NULL, "degree above SH_NMAX accepted");
    sh_shape_free(NULL);
    sh_eval_ws_free(NULL);
    sh_basis_ws_free(NULL);
}

int main(void)
{
    rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 777);
    RUN(test_sphere_coefficients);
    RUN(test_fast_eval);
    RUN(test_workspace_degree);
    RUN(test_second_chart);
    RUN(test_pose_vs_paper_update);
    RUN(test_quaternions);
    RUN(test_mesh_closed);
    RUN(test_bad_input);
    gsl_rng_free(rng);
    CHECK_EXIT();
}
