/* Grain-wall contacts (shdda/pair.h): plane, triangle and convex polygon
 * walls against a brute-force reference (dense surface grid, exact signed
 * wall distance, local minima polished by an independent pattern search),
 * and every support point of a grain lowered onto a plane. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <gsl/gsl_rng.h>
#include "shdda.h"
#include "shdda/io.h"
#include "shdda/pair.h"
#include "check.h"
#include "../../bench/pair_ref.h"

static gsl_rng *rng;
static sh_shape *S;
static sh_pair_shape *PS;
static sh_eval_ws *EW;

/* the random rotation of the pair tests (same draws from rng) */
static void rand_quat(double q[4])
{
    pref_rand_quat(rng, q);
}

static double v3d(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void surf_world(const sh_pose *p, int chart, double t, double ph, double x[3])
{
    sh_surf_point sp;
    sh_shape_eval(S, chart, t, ph, 0, &sp, EW);
    sh_pose_apply(p, S, sp.x, x);
}

/* reference: local minima of the signed wall distance over a dense grid,
 * polished by a derivative-free pattern search in (theta, phi) of chart 0
 * or 1 (whichever is farther from its pole) */
#define RT 300
#define RP 600
typedef struct ref { int n; double gap[32], a[32][3]; double gmin; } ref;

static double wd(const sh_wall *w, const sh_pose *p, int chart, double t, double ph, double x[3])
{
    surf_world(p, chart, t, ph, x);
    return sh_wall_distance(w, x, NULL, NULL);
}

static void reference(const sh_wall *w, const sh_pose *p, double dcut, ref *r)
{
    static double val[RT * RP];
    r->n = 0;
    r->gmin = INFINITY;
    for (int i = 0; i < RT; i++)
        for (int j = 0; j < RP; j++) {
            double x[3];
            val[i * RP + j] = wd(w, p, 0, (i + 0.5) * M_PI / RT, 2 * M_PI * j / RP, x);
        }
    for (int i = 0; i < RT; i++)
        for (int j = 0; j < RP; j++) {
            int q = i * RP + j, local = 1;
            if (val[q] > dcut + 0.02) continue;
            for (int di = -1; di <= 1 && local; di++)
                for (int dj = -1; dj <= 1; dj++) {
                    int ii = i + di, jj = (j + dj + RP) % RP;
                    if ((!di && !dj) || ii < 0 || ii >= RT) continue;
                    int u = ii * RP + jj;
                    if (val[u] < val[q] || (val[u] == val[q] && u < q)) { local = 0; break; }
                }
            if (!local) continue;
            int chart = 0;
            double t = (i + 0.5) * M_PI / RT, ph = 2 * M_PI * j / RP, x[3];
            if (sin(t) < 0.5) {
                double t2, p2;
                sh_chart_map(0, t, ph, &t2, &p2);
                chart = 1; t = t2; ph = p2;
            }
            double f = wd(w, p, chart, t, ph, x), step = M_PI / RT;
            /* pattern search to step 1e-9 rad: distance error ~ kappa
             * step^2 ~ 1e-18 at a smooth minimum */
            while (step > 1e-9) {
                int moved = 0;
                for (int d = 0; d < 8; d++) {
                    double dt = step * cos(d * M_PI / 4), dp = step * sin(d * M_PI / 4), y[3];
                    double g = wd(w, p, chart, t + dt, ph + dp, y);
                    if (g < f) { f = g; t += dt; ph += dp; memcpy(x, y, sizeof y); moved = 1; break; }
                }
                if (!moved) step *= 0.5;
            }
            if (f < r->gmin) r->gmin = f;
            int dup = 0;
            for (int k = 0; k < r->n; k++) {
                double d = 0;
                for (int c = 0; c < 3; c++) d += (x[c] - r->a[k][c]) * (x[c] - r->a[k][c]);
                if (sqrt(d) < 1e-4) dup = 1;
            }
            if (!dup && f < dcut && r->n < 32) {
                r->gap[r->n] = f;
                memcpy(r->a[r->n], x, sizeof x);
                r->n++;
            }
        }
}

static int match(const ref *r, const sh_pair_contact *cs, int n, double dcut, int *missed, double *emax)
{
    int ok = 1;
    for (int k = 0; k < r->n; k++) {
        if (r->gap[k] > 0.95 * dcut) continue;
        int hit = -1;
        for (int q = 0; q < n; q++) {
            double d = 0;
            for (int c = 0; c < 3; c++) d += (cs[q].a[c] - r->a[k][c]) * (cs[q].a[c] - r->a[k][c]);
            if (sqrt(d) < 1e-4) hit = q;
        }
        if (hit < 0) { (*missed)++; ok = 0; continue; }
        *emax = fmax(*emax, fabs(cs[hit].gap - r->gap[k]));
    }
    return ok;
}

static void test_wall_distance(void)
{
    sh_wall w;
    double v[9] = {0, 0, 0, 2, 0, 0, 0, 2, 0};
    sh_status st;
    CHECK(sh_wall_polygon(&w, 3, v, &st) == SH_OK, "triangle: %s", st.msg);
    CHECK_CLOSE(w.n[2], 1.0, 1e-15, "triangle normal follows the vertex order");
    double q[3], x1[3] = {0.5, 0.5, 0.3}, x2[3] = {1, -1, 0.5}, x3[3] = {-1, -1, -1}, x4[3] = {0.5, 0.5, -0.2};
    int f;
    CHECK_CLOSE(sh_wall_distance(&w, x1, q, &f), 0.3, 1e-15, "above the face");
    CHECK(f == 0, "face feature %d", f);
    CHECK_CLOSE(sh_wall_distance(&w, x2, q, &f), hypot(1, 0.5), 1e-15, "beside edge 0");
    CHECK(f == 1, "edge feature %d", f);
    CHECK_CLOSE(sh_wall_distance(&w, x3, q, &f), sqrt(3), 1e-15, "beyond vertex 0");
    CHECK(f == -1, "vertex feature %d", f);
    CHECK_CLOSE(sh_wall_distance(&w, x4, q, &f), -0.2, 1e-15, "below the face: penetration");
    double bad[12] = {0, 0, 0, 1, 0, 0, 0.2, 0.2, 0, 0, 1, 0}; /* not convex */
    CHECK(sh_wall_polygon(&w, 4, bad, &st) == SH_EINVAL, "non-convex polygon accepted");
    double np[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0.1, 0, 1, 0};
    CHECK(sh_wall_polygon(&w, 4, np, &st) == SH_EINVAL, "non-planar polygon accepted");
    double z[3] = {0, 0, 0};
    CHECK(sh_wall_plane(&w, z, z, &st) == SH_EINVAL, "zero normal accepted");
}

/* random poses near a plane, a small triangle (edge and vertex contacts) and
 * an hourglass trapezoid */
static void test_walls_vs_bruteforce(void)
{
    sh_pair_ws *ws = sh_pair_ws_alloc(S->N);
    double emax = 0;
    int missed = 0, nref = 0, napi = 0, nfalse = 0, maxc = 0;
    for (int trial = 0; trial < 12; trial++) {
        sh_wall w;
        int kind = trial % 3;
        if (kind == 0) {
            double p[3] = {0, 0, 0}, n[3] = {0.3, -0.2, 1};
            sh_wall_plane(&w, p, n, NULL);
        } else if (kind == 1) {
            double v[9] = {-0.3, -0.2, 0, 0.4, -0.1, 0, 0.0, 0.35, 0};
            sh_wall_polygon(&w, 3, v, NULL);
        } else { /* hourglass face: trapezoid, top edge 22, bottom 6.6, height 9, scaled 1/5 */
            double h = 9 / 5.0, a = 11 / 5.0, b = 3.3 / 5.0;
            double v[12] = {-b, -b, 0, b, -b, 0, a, -a, h, -a, -a, h};
            sh_wall_polygon(&w, 4, v, NULL);
        }
        sh_pose p;
        sh_pose_identity(&p);
        rand_quat(p.q);
        p.scale = 1.0 / S->mass.r_max;
        double gap = pow(10, -6 + 4 * gsl_rng_uniform(rng));
        /* penetration only for the plane: a grain poking through a polygon
         * from below next to its rim has its deepest point on the rim (a
         * constrained minimum, not handled: docs/CONTACT-PAIRS.md) */
        if (kind == 0 && trial % 2 == 1) gap = -0.01 * gsl_rng_uniform(rng);
        /* place the grain along the wall normal above a point of the wall */
        double base[3];
        for (int c = 0; c < 3; c++) base[c] = w.p[c] + (kind == 1 ? 0.2 * (gsl_rng_uniform(rng) - 0.5) : 0);
        sh_pair_body A;
        for (int c = 0; c < 3; c++) p.pos[c] = base[c] + 2 * w.n[c];
        sh_pair_body_set(&A, S, PS, &p, NULL);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        o.d_contact = 5;
        sh_pair_contact cs[16];
        int n;
        sh_wall_contacts(&A, &w, &o, 16, cs, &n, ws, NULL);
        if (n > 0)
            for (int c = 0; c < 3; c++) p.pos[c] -= (cs[0].gap - gap) * w.n[c];
        sh_pair_body_set(&A, S, PS, &p, NULL);
        o.d_contact = 0.03;
        sh_wall_contacts(&A, &w, &o, 16, cs, &n, ws, NULL);
        if (n > 16) n = 16;
        ref r;
        reference(&w, &p, o.d_contact, &r);
        int m0 = missed;
        match(&r, cs, n, o.d_contact, &missed, &emax);
        CHECK(missed == m0, "trial %d (wall kind %d): %d reference contacts missed (api %d, ref %d)", trial,
              kind, missed - m0, n, r.n);
        for (int k = 0; k < r.n; k++) nref += r.gap[k] <= 0.95 * o.d_contact;
        napi += n;
        if (n > maxc) maxc = n;
        for (int q = 0; q < n; q++)
            if (cs[q].gap < r.gmin - 1e-9) {
                nfalse++;
                CHECK(0, "trial %d: contact gap %.3e below the reference minimum %.3e", trial, cs[q].gap, r.gmin);
            }
        if (n > 0 && isfinite(r.gmin))
            CHECK(fabs(cs[0].gap - r.gmin) < 1e-9, "trial %d: closest %.15g vs reference %.15g", trial, cs[0].gap,
                  r.gmin);
    }
    /* the pattern search stops at 1e-9 rad: gap error ~ kappa 1e-18; the
     * Newton results are converged to rounding */
    CHECK(emax < 1e-9, "max gap error %g", emax);
    printf("#   walls: %d reference contacts, %d api, %d missed, %d false, max gap error %.2e, up to %d "
           "contacts per grain\n", nref, napi, missed, nfalse, emax, maxc);
    sh_pair_ws_free(ws);
}

/* A grain on a plane: every local minimum of the height within d_contact
 * (its support points) against the brute-force reference, over random
 * orientations.  (A three-point resting pose is not constructed here: see
 * docs/CONTACT-PAIRS.md.) */
static void test_support_points(void)
{
    sh_pair_ws *ws = sh_pair_ws_alloc(S->N);
    int missed = 0, maxn = 0, nref = 0, n3 = 0;
    double emax = 0;
    for (int trial = 0; trial < 8; trial++) {
        sh_pose p;
        sh_pose_identity(&p);
        rand_quat(p.q);
        p.scale = 1.0 / S->mass.r_max;
        sh_wall w;
        double p0[3] = {0, 0, 0}, n[3] = {0, 0, 1};
        sh_wall_plane(&w, p0, n, NULL);
        sh_pair_body A;
        sh_pair_body_set(&A, S, PS, &p, NULL);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        o.d_contact = 10;
        sh_pair_contact cs[16];
        int nc;
        sh_wall_contacts(&A, &w, &o, 16, cs, &nc, ws, NULL);
        p.pos[2] -= cs[0].gap; /* lowest point on the plane */
        sh_pair_body_set(&A, S, PS, &p, NULL);
        o.d_contact = 0.05;
        sh_wall_contacts(&A, &w, &o, 16, cs, &nc, ws, NULL);
        if (nc > 16) nc = 16;
        ref r;
        reference(&w, &p, o.d_contact, &r);
        int m0 = missed;
        match(&r, cs, nc, o.d_contact, &missed, &emax);
        CHECK(missed == m0, "orientation %d: %d support points missed (api %d, reference %d)", trial, missed - m0,
              nc, r.n);
        for (int k = 0; k < r.n; k++) nref += r.gap[k] <= 0.95 * o.d_contact;
        if (nc > maxn) maxn = nc;
        n3 += nc >= 3;
    }
    CHECK(emax < 1e-9, "support point gap error %g", emax);
    printf("#   support points within 0.05 x size: %d reference, %d missed, up to %d per orientation, %d of 8 "
           "orientations with >= 3\n", nref, missed, maxn, n3);
    sh_pair_ws_free(ws);
}

/* A grain resting on a plane in a stable pose touches it at three points:
 * every one must be a contact.  The pose: the down direction d minimising
 * the support function H(d) = max_i d.(x_i - c) over a dense body-frame grid
 * (200 x 400; a local minimum is a stable rest, and at a local minimum of
 * this max of linear functions three points are active), found by a compass
 * search on the sphere (plus rotation along a two-point edge) from both
 * ends of the three principal axes; the minimum with the most support
 * clusters is used.  Reference support points: clusters (farther
 * apart than 0.05 x size) of grid points within 1e-4 x size of the plane.
 * The continuous surface dips below the grid's plane by at most the
 * between-sample bulge (~1e-5 x size at this density): each cluster must
 * have a contact within 0.05 x size with |gap| <= 2e-4. */
static double support_h(const double *x, int n, const double c[3], const double d[3])
{
    double h = -INFINITY;
    for (int i = 0; i < n; i++) {
        double y[3] = {x[3 * i] - c[0], x[3 * i + 1] - c[1], x[3 * i + 2] - c[2]};
        h = fmax(h, v3d(y, d));
    }
    return h;
}

static void test_resting_pose(void)
{
    enum { NT = 200, NP = 400, NPT = NT * NP };
    double *x = malloc(3 * NPT * sizeof(double));
    CHECK(sh_shape_grid(S, NT, NP, x, EW) == SH_OK, "grid");
    const double *c = S->mass.centroid;
    const double R0 = S->mass.r_max;
    double best = INFINITY, dbest[3] = {0, 0, 0};
    int bestn = -1;
    for (int st0 = 0; st0 < 6; st0++) {   /* both ends of the three axes */
        int ax = 2 - st0 / 2, sg = st0 % 2 ? -1 : 1;
        double d[3] = {sg * S->mass.axes[ax], sg * S->mass.axes[3 + ax], sg * S->mass.axes[6 + ax]};
        double h = support_h(x, NPT, c, d);
        for (double st = 0.2; st > 1e-7;) {
            double t1[3], t2[3], ref[3] = {1, 0, 0};
            if (fabs(d[0]) > 0.9) { ref[0] = 0; ref[1] = 1; }
            t1[0] = d[1] * ref[2] - d[2] * ref[1];
            t1[1] = d[2] * ref[0] - d[0] * ref[2];
            t1[2] = d[0] * ref[1] - d[1] * ref[0];
            double l = sqrt(v3d(t1, t1));
            for (int k = 0; k < 3; k++) t1[k] /= l;
            t2[0] = d[1] * t1[2] - d[2] * t1[1];
            t2[1] = d[2] * t1[0] - d[0] * t1[2];
            t2[2] = d[0] * t1[1] - d[1] * t1[0];
            int moved = 0;
            for (int j = 0; j < 8 && !moved; j++) {
                double a = j * M_PI / 4, dn[3];
                for (int k = 0; k < 3; k++) dn[k] = d[k] + st * (cos(a) * t1[k] + sin(a) * t2[k]);
                l = sqrt(v3d(dn, dn));
                for (int k = 0; k < 3; k++) dn[k] /= l;
                double hn = support_h(x, NPT, c, dn);
                if (hn < h) {
                    h = hn;
                    memcpy(d, dn, sizeof d);
                    moved = 1;
                }
            }
            if (!moved) {
                /* stalled on an edge of the normal fan: two active points a,
                 * b; H decreases only by rotating d about the line ab */
                int ia = -1, ib = -1;
                for (int i = 0; i < NPT; i++) {
                    double y[3] = {x[3 * i] - c[0], x[3 * i + 1] - c[1], x[3 * i + 2] - c[2]};
                    if (v3d(y, d) < h - 1e-9 * R0)
                        continue;
                    if (ia < 0)
                        ia = i;
                    else {
                        double q[3] = {x[3 * i] - x[3 * ia], x[3 * i + 1] - x[3 * ia + 1],
                                       x[3 * i + 2] - x[3 * ia + 2]};
                        if (sqrt(v3d(q, q)) > 0.05 * R0)
                            ib = i;
                    }
                }
                if (ia >= 0 && ib >= 0) {
                    double e[3] = {x[3 * ib] - x[3 * ia], x[3 * ib + 1] - x[3 * ia + 1],
                                   x[3 * ib + 2] - x[3 * ia + 2]}, f[3];
                    l = sqrt(v3d(e, e));
                    for (int k = 0; k < 3; k++) e[k] /= l;
                    f[0] = e[1] * d[2] - e[2] * d[1];
                    f[1] = e[2] * d[0] - e[0] * d[2];
                    f[2] = e[0] * d[1] - e[1] * d[0];
                    for (int sgn = -1; sgn <= 1 && !moved; sgn += 2) {
                        double dn[3];
                        for (int k = 0; k < 3; k++) dn[k] = cos(st) * d[k] + sgn * sin(st) * f[k];
                        double hn = support_h(x, NPT, c, dn);
                        if (hn < h) {
                            h = hn;
                            memcpy(d, dn, sizeof d);
                            moved = 1;
                        }
                    }
                }
            }
            if (!moved) st *= 0.5;
        }
        /* number of support clusters at this minimum */
        double cl0[16][3];
        int n0 = 0;
        for (int i = 0; i < NPT; i++) {
            double y[3] = {x[3 * i] - c[0], x[3 * i + 1] - c[1], x[3 * i + 2] - c[2]};
            if (v3d(y, d) < h - 1e-4 * R0)
                continue;
            int k = 0;
            for (; k < n0; k++) {
                double q[3] = {x[3 * i] - cl0[k][0], x[3 * i + 1] - cl0[k][1], x[3 * i + 2] - cl0[k][2]};
                if (sqrt(v3d(q, q)) < 0.05 * R0)
                    break;
            }
            if (k == n0 && n0 < 16)
                memcpy(cl0[n0++], x + 3 * i, sizeof cl0[0]);
        }
        if (n0 > bestn) {
            bestn = n0;
            best = h;
            memcpy(dbest, d, sizeof d);
        }
    }
    /* pose: up = -dbest maps to +z, lowest point at z = 0 */
    double n[3] = {-dbest[0], -dbest[1], -dbest[2]}, t1[3], t2[3], ref[3] = {1, 0, 0};
    if (fabs(n[0]) > 0.9) { ref[0] = 0; ref[1] = 1; }
    t1[0] = n[1] * ref[2] - n[2] * ref[1];
    t1[1] = n[2] * ref[0] - n[0] * ref[2];
    t1[2] = n[0] * ref[1] - n[1] * ref[0];
    double l = sqrt(v3d(t1, t1));
    for (int k = 0; k < 3; k++) t1[k] /= l;
    t2[0] = n[1] * t1[2] - n[2] * t1[1];
    t2[1] = n[2] * t1[0] - n[0] * t1[2];
    t2[2] = n[0] * t1[1] - n[1] * t1[0];
    double R[9] = {t1[0], t1[1], t1[2], t2[0], t2[1], t2[2], n[0], n[1], n[2]};
    sh_pose p;
    sh_pose_identity(&p);
    sh_mat_to_quat(R, p.q);
    p.scale = 1.0 / R0;
    p.pos[2] = p.scale * best;
    /* reference clusters */
    double cl[16][3];
    int ncl = 0;
    for (int i = 0; i < NPT; i++) {
        double xw[3];
        sh_pose_apply(&p, S, x + 3 * i, xw);
        if (xw[2] > 1e-4)
            continue;
        int k = 0;
        for (; k < ncl; k++) {
            double d[3] = {xw[0] - cl[k][0], xw[1] - cl[k][1], xw[2] - cl[k][2]};
            if (sqrt(v3d(d, d)) < 0.05)
                break;
        }
        if (k == ncl && ncl < 16)
            memcpy(cl[ncl++], xw, sizeof xw);
    }
    sh_wall w;
    double p0[3] = {0, 0, 0}, nz[3] = {0, 0, 1};
    sh_wall_plane(&w, p0, nz, NULL);
    sh_pair_body A;
    sh_pair_body_set(&A, S, PS, &p, NULL);
    sh_pair_opts o;
    sh_pair_opts_default(&o, 1.0);
    o.d_contact = 2e-3;
    sh_pair_contact cs[16];
    int nc = 0;
    sh_pair_ws *ws = sh_pair_ws_alloc(S->N);
    CHECK(sh_wall_contacts(&A, &w, &o, 16, cs, &nc, ws, NULL) == SH_OK, "wall contacts");
    if (nc > 16)
        nc = 16;
    int found = 0;
    double gmax = 0;
    for (int q = 0; q < ncl; q++) {
        int hit = 0;
        for (int k = 0; k < nc; k++) {
            double d[3] = {cs[k].a[0] - cl[q][0], cs[k].a[1] - cl[q][1], cs[k].a[2] - cl[q][2]};
            if (sqrt(v3d(d, d)) <= 0.05 && fabs(cs[k].gap) <= 2e-4) {
                hit = 1;
                gmax = fmax(gmax, fabs(cs[k].gap));
            }
        }
        found += hit;
    }
    /* a stable rest on this grain has three support points (measured) */
    CHECK(ncl >= 3, "resting pose has %d support clusters", ncl);
    CHECK(found == ncl, "resting pose: %d of %d support points found (%d contacts)", found, ncl, nc);
    printf("#   resting pose: %d support points (reference), %d contacts within 2e-3 x size, %d found, "
           "max |gap| %.2e\n", ncl, nc, found, gmax);
    sh_pair_ws_free(ws);
    free(x);
}

int main(void)
{
    sh_init();
    rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 777);
    sh_status st;
    sh_anm *a = NULL;
    if (sh_anm_read(SAMPLE_OTTAWA("20039"), 10, &a, &st) || sh_anm_to_shape(a, &S, &st) ||
        sh_shape_prepare(S, &st) || !(PS = sh_pair_shape_alloc(S, &st))) {
        printf("not ok - load: %s\n", st.msg);
        return 1;
    }
    sh_anm_free(a);
    EW = sh_eval_ws_alloc(S->N);
    RUN(test_wall_distance);
    RUN(test_walls_vs_bruteforce);
    RUN(test_support_points);
    RUN(test_resting_pose);
    sh_eval_ws_free(EW);
    sh_pair_shape_free(PS);
    sh_shape_free(S);
    gsl_rng_free(rng);
    CHECK_EXIT();
}
