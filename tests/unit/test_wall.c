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

static gsl_rng *rng;
static sh_shape *S;
static sh_pair_shape *PS;
static sh_eval_ws *EW;

static void rand_quat(double q[4])
{
    double n;
    do {
        n = 0;
        for (int k = 0; k < 4; k++) {
            q[k] = 2 * gsl_rng_uniform(rng) - 1;
            n += q[k] * q[k];
        }
    } while (n > 1 || n < 1e-3);
    n = sqrt(n);
    for (int k = 0; k < 4; k++) q[k] /= n;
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
    sh_eval_ws_free(EW);
    sh_pair_shape_free(PS);
    sh_shape_free(S);
    gsl_rng_free(rng);
    CHECK_EXIT();
}
