/* Point -> SH-surface closest point (lib/project.c): k-d index identical to
 * brute force, the default Newton against the independent reference of
 * bench/proj_ref.h on a reduced issue-4 query mix (2 grains), --global,
 * the paper's methods on a sphere, signs, thread-count invariance. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "shdda.h"
#include "shdda/contact.h"
#include "check.h"
#include "../../bench/proj_ref.h"

static sh_shape *g1, *g2;

/* 10^4 queries: nearest vertex by the index == brute force (same index,
 * exact ties included: points placed exactly on vertices and midpoints). */
static void test_index_identical(void)
{
    sh_proj_index *ix = sh_proj_index_alloc(g1, NULL);
    unsigned long long st = 5;
    int bad = 0;
    for (int q = 0; q < 10000; q++) {
        double p[3], u[3];
        if (q % 10 == 0) {      /* exactly a vertex */
            memcpy(p, sh_proj_vertex(ix, (int)(ref_u01(&st) * 4225) % 4225), sizeof p);
        } else {
            double rho = g1->mass.r_max * (q % 3 == 0 ? 0.2 + 3 * ref_u01(&st) : 0.9 + 0.2 * ref_u01(&st));
            ref_dir(&st, u);
            for (int k = 0; k < 3; k++)
                p[k] = g1->mass.centroid[k] + rho * u[k];
        }
        double d2i;
        int vi = sh_proj_nearest_vertex(ix, p, &d2i), vb = -1;
        double bd = INFINITY;
        for (int k = 0; k < 4225; k++) {
            const double *x = sh_proj_vertex(ix, k);
            double dx = x[0] - p[0], dy = x[1] - p[1], dz = x[2] - p[2];
            double d2 = dx * dx + dy * dy + dz * dz;
            if (d2 < bd) {
                bd = d2;
                vb = k;
            }
        }
        bad += vi != vb || d2i != bd;
    }
    CHECK(bad == 0, "%d of 10000 nearest vertices differ from brute force", bad);
    sh_proj_index_free(ix);
}

/* Reduced accuracy bars: 600 queries of the mix per grain (2 grains; the
 * bench holds 10^5 per grain). */
static void accuracy_on(const sh_shape *s, unsigned long long seed)
{
    const size_t n = 600;
    sh_proj_index *ix = sh_proj_index_alloc(s, NULL);
    ref_grid *g = ref_grid_alloc(s, 128, 256);
    sh_eval_ws *ev = sh_eval_ws_alloc(s->N);
    sh_proj_ws *w = sh_proj_ws_alloc(s->N);
    double *buf = malloc(128 * 256 * sizeof(double)), sites[3 * 100], foot[3];
    int ns = ref_concave_sites(s, sites, 100);
    unsigned long long st = seed;
    sh_proj_opts o, og, o0, onp;
    sh_proj_opts_default(&o);
    og = o;
    og.global = 1;
    o0 = o;
    o0.basin_check = 0;
    onp = o;
    onp.start_patch = 0;
    int nconv = 0, maxit = 0, wrong = 0, wrong0 = 0, gbad = 0, gunc = 0, ng = 0, sbad = 0,
        nrep = 0, npdiff = 0;
    long sumit = 0, sumev = 0, sumev_np = 0;
    double maxe_g = 0;
    for (size_t i = 0; i < n; i++) {
        double p[3];
        int kind = ref_kind_of(i, n);
        ref_query(s, kind, &st, sites, ns, p, ev);
        double dref = ref_closest(s, g, p, foot, ev, buf);
        sh_proj_result r;
        CHECK(sh_project_point(s, ix, p, &o, &r, w) == SH_OK, "project");
        nconv += r.converged;
        sumit += r.iter;
        maxit = r.iter > maxit ? r.iter : maxit;
        sumev += r.evals;
        /* iter counts Newton steps on the start patch and the surface, evals
         * exact evaluations: a run that stepped ends on the surface */
        CHECK((r.iter == 0 || r.evals >= 1) && r.starts >= 1, "evals %d iter %d starts %d",
              r.evals, r.iter, r.starts);
        {   /* without the start patches: the same foot (both to tol 1e-12
             * r_max; distances then agree to ~1e-12 r_max), every step an
             * evaluation */
            sh_proj_result rn;
            CHECK(sh_project_point(s, ix, p, &onp, &rn, w) == SH_OK, "project");
            CHECK(rn.evals >= rn.iter, "no patch: evals %d iter %d", rn.evals, rn.iter);
            npdiff += !(fabs(rn.dist - r.dist) <= 1e-11 * s->mass.r_max);
            sumev_np += rn.evals;
        }
        /* a verified surface point closer than the grid reference: the
         * reference missed a narrow basin (proj_ref.h) */
        nrep += ref_repair(s, p, r.chart, r.theta, r.phi, r.dist, &dref, ev);
        /* a different (worse) local minimum counts as wrong */
        double e = fabs(fabs(r.dist) - dref) / s->mass.r_max;
        wrong += e > 1e-10;
        {   /* the same query without the basin check (the local method alone) */
            sh_proj_result r0;
            sh_project_point(s, ix, p, &o0, &r0, w);
            wrong0 += fabs(fabs(r0.dist) - dref) / s->mass.r_max > 1e-10;
            /* the check only ever replaces the foot by a closer one */
            CHECK(fabs(r.dist) <= fabs(r0.dist) * (1 + 1e-13) + 1e-13 * s->mass.r_max,
                  "basin check %g worse than local %g", r.dist, r0.dist);
        }
        /* the certificate is the tangential residual: ~rounding when converged */
        if (r.converged)
            CHECK(r.grad_norm <= 1e-11 * s->mass.r_max, "certificate %g", r.grad_norm);
        if (kind == 4 || kind == 5)
            sbad += r.dist >= 0;
        if (i % 10 == 0) {  /* global mode on every 10th: must match the reference */
            sh_proj_result rg;
            sh_project_point(s, ix, p, &og, &rg, w);
            double eg = fabs(fabs(rg.dist) - dref) / s->mass.r_max;
            maxe_g = fmax(maxe_g, eg);
            gbad += eg > 1e-10;
            gunc += !rg.converged;
            /* global never worse than local */
            CHECK(fabs(rg.dist) <= fabs(r.dist) * (1 + 1e-13) + 1e-13 * s->mass.r_max,
                  "global %g > local %g", rg.dist, r.dist);
            ng++;
        }
    }
    /* bars (issue 4): 100 % converged; mean <= 5 and max <= 15 iterations */
    CHECK(nconv == (int)n, "%d of %zu converged", nconv, n);
    CHECK((double)sumit / n <= 5.0, "mean iterations %.2f", (double)sumit / n);
    CHECK(maxit <= 15, "max iterations %d", maxit);
    /* the local method alone lands in a non-global basin for 0.5-1.5 % of
     * the mix; with the basin check none of 900,000 bench queries does
     * (docs/BENCHMARKS.md §3): bar 0, the 1e-10 x size */
    CHECK(wrong == 0, "%d of %zu in a wrong basin (%d without the basin check)", wrong, n, wrong0);
    CHECK(wrong <= wrong0, "basin check: %d wrong, local alone %d", wrong, wrong0);
    /* cost: the basin check adds ~1 run per query, most abandoned after 1-2
     * iterations (docs/CONTACT.md); measured mean exact evaluations 6.4 and
     * 4.7 on these two sets without start patches, 4.5 and 3.5 with them
     * (8.9 and 5.9 before the one-sided bound and the early capture): a bar
     * of 8 catches a check that stops abandoning or skipping (Newton alone:
     * ~3.7 without patches) */
    CHECK((double)sumev / n <= 8.0, "mean evaluations %.2f", (double)sumev / n);
    /* start patches: the same answers (to the tolerance), fewer exact
     * evaluations (measured 4.47 against 6.42 and 3.49 against 4.70 on
     * these sets, 2026-12-20): a patch phase that stopped saving would
     * show as no drop */
    CHECK(npdiff == 0, "%d of %zu distances differ with and without start patches", npdiff, n);
    CHECK(sumev * 10 <= sumev_np * 9, "start patches: %ld evaluations against %ld without",
          sumev, sumev_np);
    CHECK(sbad == 0, "%d inside points with a non-negative distance", sbad);
    /* global: every point within 1e-10 x size of the reference */
    CHECK(gbad == 0, "global: %d of %d off (max err %.3g)", gbad, ng, maxe_g);
    /* certification can hit the cell cap on near-flat distance fields
     * (docs/CONTACT.md, weak points): tolerated for at most 1 in 20 */
    CHECK(gunc * 20 <= ng, "global: %d of %d not certified", gunc, ng);
    printf("# %s: converged %d/%zu, mean it %.2f, max it %d, mean evals %.2f (%.2f without "
           "start patches), wrong basin %d (without the check %d), global max err %.2e, "
           "uncertified %d/%d, reference repaired %d\n",
           s->name, nconv, n, (double)sumit / n, maxit, (double)sumev / n, (double)sumev_np / n,
           wrong, wrong0, maxe_g, gunc, ng, nrep);
    free(buf);
    sh_proj_ws_free(w);
    sh_eval_ws_free(ev);
    ref_grid_free(g);
    sh_proj_index_free(ix);
}
/* A query of the bench mix (grain 20001, degree 14, query 18205 of its
 * 20,000) near a sharp concave cell whose vertex run descends to the
 * neighbouring minimum (4.03327) past the closer one inside the cell
 * (4.02971): the basin check's quarter-cell runs must find it.  Reference:
 * global mode (branch and bound).  Tolerance 1e-10 x size, the bar;
 * the two minima differ by 1.7e-5 x size. */
static void test_concave_cell_split(void)
{
    const double p[3] = {0x1.3cdc76581b4ap+5, -0x1.0c2dc568568a4p+6, -0x1.d807a8a8e0a31p+5};
    sh_proj_index *ix = sh_proj_index_alloc(g1, NULL);
    sh_proj_ws *w = sh_proj_ws_alloc(g1->N);
    sh_proj_opts o, og;
    sh_proj_opts_default(&o);
    og = o;
    og.global = 1;
    sh_proj_result r, rg;
    CHECK(sh_project_point(g1, ix, p, &o, &r, w) == SH_OK, "project");
    CHECK(sh_project_point(g1, ix, p, &og, &rg, w) == SH_OK, "project --global");
    CHECK(fabs(fabs(r.dist) - fabs(rg.dist)) <= 1e-10 * g1->mass.r_max,
          "default %.12g, global %.12g", r.dist, rg.dist);
    CHECK(fabs(rg.dist) < 4.0300, "global %.12g", rg.dist);
    sh_proj_ws_free(w);
    sh_proj_index_free(ix);
}

static void test_accuracy_20001(void) { accuracy_on(g1, 11); }
static void test_accuracy_az(void) { accuracy_on(g2, 12); }

/* sphere of radius R at c: analytic closest points for every method */
static void test_sphere_all_methods(void)
{
    const double R = 2.0, c[3] = {0.3, -0.2, 0.1};
    sh_shape *s = sh_shape_alloc(3);
    int nc = s->nc;
    s->coef[0 * nc + SH_IDX(1, 1)] = -R * sqrt(8 * M_PI / 3);
    s->coef[1 * nc + SH_IDX(1, -1)] = -R * sqrt(8 * M_PI / 3);
    s->coef[2 * nc + SH_IDX(1, 0)] = R * sqrt(4 * M_PI / 3);
    for (int k = 0; k < 3; k++)
        s->coef[k * nc] = c[k] * sqrt(4 * M_PI);
    CHECK(sh_shape_prepare(s, NULL) == SH_OK, "prepare");
    sh_proj_index *ix = sh_proj_index_alloc(s, NULL);
    sh_proj_ws *w = sh_proj_ws_alloc(3);
    unsigned long long st = 3;
    double emax[3] = {0, 0, 0};
    int conv[3] = {0, 0, 0};
    for (int q = 0; q < 300; q++) {
        double u[3], p[3], rho = R * (q % 2 ? 0.5 + 0.4 * ref_u01(&st) : 1.1 + 0.6 * ref_u01(&st));
        ref_dir(&st, u);
        if (q < 20) {   /* within 1 deg of the poles */
            double a = M_PI / 180 * ref_u01(&st);
            u[0] = sin(a);
            u[1] = 0;
            u[2] = q % 4 < 2 ? cos(a) : -cos(a);
        }
        for (int k = 0; k < 3; k++)
            p[k] = c[k] + rho * u[k];
        for (int m = 0; m < 3; m++) {
            sh_proj_opts o;
            if (m == 0)
                sh_proj_opts_default(&o);
            else
                sh_proj_opts_paper(&o, m);
            sh_proj_result r;
            sh_project_point(s, m ? NULL : ix, p, &o, &r, w);
            if (m == 0 || q >= 20) {    /* paper methods: chart 0 only, skip poles */
                emax[m] = fmax(emax[m], fabs(r.dist - (rho - R)));
                conv[m] += r.converged;
            }
        }
    }
    /* Newton: rounding level (1e-12 x R); paper methods stop at 1e-5 rad
     * increments, distance error second order in the angle error: <= 1e-8 */
    CHECK(emax[0] <= 1e-12 * R, "newton error %g", emax[0]);
    CHECK(conv[0] == 300, "newton converged %d/300", conv[0]);
    CHECK(emax[1] <= 1e-8 * R && emax[2] <= 1e-8 * R, "paper errors %g %g", emax[1], emax[2]);
    CHECK(conv[1] >= 250 && conv[2] >= 250, "paper converged %d %d /280", conv[1], conv[2]);
    sh_proj_ws_free(w);
    sh_proj_index_free(ix);
    sh_shape_free(s);
}

/* batch: identical results at 1 and 2 threads; NaN point reported */
static void test_batch_threads(void)
{
    const size_t n = 500;
    sh_proj_index *ix = sh_proj_index_alloc(g1, NULL);
    double *p = malloc(3 * n * sizeof(double));
    unsigned long long st = 9;
    for (size_t i = 0; i < n; i++) {
        double u[3];
        ref_dir(&st, u);
        for (int k = 0; k < 3; k++)
            p[3 * i + k] = g1->mass.centroid[k] + g1->mass.r_max * (0.3 + ref_u01(&st)) * u[k];
    }
    sh_proj_result *a = malloc(n * sizeof *a), *b = malloc(n * sizeof *b);
    sh_proj_opts o;
    sh_proj_opts_default(&o);
    CHECK(sh_project_points(g1, ix, n, p, &o, a, 1, NULL) == SH_OK, "1 thread");
    CHECK(sh_project_points(g1, ix, n, p, &o, b, 2, NULL) == SH_OK, "2 threads");
    int diff = 0;
    for (size_t i = 0; i < n; i++)
        diff += a[i].dist != b[i].dist || a[i].iter != b[i].iter || a[i].theta != b[i].theta ||
                memcmp(a[i].foot, b[i].foot, sizeof a[i].foot);
    CHECK(diff == 0, "%d results differ between 1 and 2 threads", diff);
    p[3 * 7 + 1] = NAN;
    sh_status s;
    CHECK(sh_project_points(g1, ix, n, p, &o, a, 2, &s) == SH_EINVAL && strstr(s.msg, "point 7"),
          "NaN point: %s", s.msg);
    free(a);
    free(b);
    free(p);
    sh_proj_index_free(ix);
}

/* on-surface points give ~0 and points along the normal give d */
static void test_normal_offsets(void)
{
    sh_proj_index *ix = sh_proj_index_alloc(g1, NULL);
    sh_proj_ws *w = sh_proj_ws_alloc(g1->N);
    sh_eval_ws *ev = sh_eval_ws_alloc(g1->N);
    sh_proj_opts o;
    sh_proj_opts_default(&o);
    unsigned long long st = 21;
    double e0 = 0, e1 = 0, R = g1->mass.r_max;
    for (int q = 0; q < 200; q++) {
        double u[3], n[3], p[3];
        sh_surf_point sp;
        sh_proj_result r;
        ref_dir(&st, u);
        sh_shape_eval(g1, 0, acos(u[2]), atan2(u[1], u[0]), 1, &sp, ev);
        sh_surf_normal(&sp, n);
        sh_project_point(g1, ix, sp.x, &o, &r, w);
        e0 = fmax(e0, fabs(r.dist));
        double d = 1e-3 * R * (q % 2 ? 1 : -1);   /* small: foot stays */
        for (int k = 0; k < 3; k++)
            p[k] = sp.x[k] + d * n[k];
        sh_project_point(g1, ix, p, &o, &r, w);
        e1 = fmax(e1, fabs(r.dist - d));
    }
    /* tangential residual <= 1e-12 R => distance error <= ~1e-12 R */
    CHECK(e0 <= 1e-11 * R, "on-surface distance %g", e0);
    CHECK(e1 <= 1e-11 * R, "offset distance error %g", e1);
    sh_eval_ws_free(ev);
    sh_proj_ws_free(w);
    sh_proj_index_free(ix);
}

/* The radial inside test with an index decides most points from the
 * cell's sampled radius range, without an evaluation: on 2 x 2 x 10^5
 * points at |p| = r(u) (1 + delta), delta = +-10^U(-11, -1), plus points on
 * cell edges, corners and the poles, the sign must be that of delta (the
 * surface radius along u, r(u) = |x(theta_u, phi_u)| for these radially
 * parameterised shapes, is the independent truth; |delta| >= 1e-11 is far
 * above the exact path's 1e-13 on-surface band).  A sampled range that
 * missed an extremum of r by more than its margin gives wrong signs for
 * the points between. */
static void radial_signs_on(const sh_shape *s, unsigned long long seed)
{
    sh_proj_index *ix = sh_proj_index_alloc(s, NULL);
    sh_proj_ws *w = sh_proj_ws_alloc(s->N);
    sh_eval_ws *ev = sh_eval_ws_alloc(s->N);
    unsigned long long st = seed;
    int bad = 0, n = 0;
    for (int q = 0; q < 200000; q++) {
        double t, ph, u[3], p[3];
        if (q % 4 == 0) {   /* cell edges and corners (grid of 65 x 65 cells) */
            int i = (int)(ref_u01(&st) * 66), j = (int)(ref_u01(&st) * 65);
            t = i * M_PI / 65 + (q % 8 == 0 ? 0 : (ref_u01(&st) - 0.5) * 1e-9);
            ph = (j + 0.5) * 2 * M_PI / 65 + (q % 16 == 0 ? (ref_u01(&st) - 0.5) * 0.09 : 0);
            t = t < 0 ? 0 : t > M_PI ? M_PI : t;
        } else {
            ref_dir(&st, u);
            t = acos(u[2]);
            ph = atan2(u[1], u[0]);
        }
        u[0] = sin(t) * cos(ph);
        u[1] = sin(t) * sin(ph);
        u[2] = cos(t);
        sh_surf_point sp;
        sh_shape_eval(s, 0, t, ph, 0, &sp, ev);
        double r = sqrt(sp.x[0] * sp.x[0] + sp.x[1] * sp.x[1] + sp.x[2] * sp.x[2]);
        double delta = pow(10, -11 + 10 * ref_u01(&st)) * (q % 2 ? 1 : -1);
        for (int k = 0; k < 3; k++)
            p[k] = r * (1 + delta) * u[k];
        int sg = sh_proj_inside_radial(s, ix, p, w);
        bad += sg != (delta > 0 ? 1 : -1);
        n++;
    }
    CHECK(bad == 0, "%s: %d of %d radial signs wrong", s->name, bad, n);
    sh_eval_ws_free(ev);
    sh_proj_ws_free(w);
    sh_proj_index_free(ix);
}
static void test_radial_signs(void)
{
    radial_signs_on(g1, 31);
    radial_signs_on(g2, 32);
}

/* Query 79953 of the bench's 10^5 for grain 20001 (a far point, 85 sizes
 * away): its run converges on the start patch, and the exact phase that
 * follows starts with the exact residual |x - p| x (patch derivative error)
 * = 1.4e-3 while the patch phase had shrunk the trust radius to 2.7e-6; at
 * f ~ 1.7e8 the rounding of f then rejected every step (18 iterations, not
 * converged, and the basin check replaced it with a worse foot).  Fixed by
 * raising the trust radius to 10x the exact residual at the switch. */
static void test_far_patch_switch(void)
{
    sh_proj_index *ix = sh_proj_index_alloc(g1, NULL);
    sh_proj_ws *w = sh_proj_ws_alloc(g1->N);
    const double p[3] = {-1018.0979479272986, -5063.9310718803536, 17691.988067155115};
    sh_proj_opts o, on;
    sh_proj_opts_default(&o);
    on = o;
    on.start_patch = 0;
    sh_proj_result r, rn;
    CHECK(sh_project_point(g1, ix, p, &o, &r, w) == SH_OK, "project");
    CHECK(sh_project_point(g1, ix, p, &on, &rn, w) == SH_OK, "project");
    CHECK(r.converged && rn.converged, "converged %d (no patch %d)", r.converged, rn.converged);
    /* both to the default tol 1e-12 r_max on the same foot: equal to ~1e-12 */
    CHECK(fabs(r.dist - rn.dist) <= 1e-10 * g1->mass.r_max, "dist %.12g against %.12g", r.dist,
          rn.dist);
    CHECK(r.iter <= 15, "iterations %d", r.iter);
    sh_proj_ws_free(w);
    sh_proj_index_free(ix);
}

/* A step that leaves its start patch goes on on the next vertex's patch.
 * Near a minimum on the seam of two patches, whose values differ by up to
 * both errors, the ratio test rejected step after step across the seam:
 * the bench's concave query 18688 of grain 20001 ran into the iteration
 * cap (30) on the patches, unconverged, 2.6e-6 from its foot, until
 * rejected crossings were capped (NREJ) and sent to the exact surface.
 * Newton alone (no basin check: the first run is the answer) and the
 * default, against the no-patch run: the same foot to ~1e-12 r_max (both
 * stop at tol 1e-12 r_max). */
static void test_patch_seam(void)
{
    sh_proj_index *ix = sh_proj_index_alloc(g1, NULL);
    sh_proj_ws *w = sh_proj_ws_alloc(g1->N);
    const double p[3] = {-9.3503649144794956, -37.0338264143397, -33.322692125014136};
    for (int bc = 0; bc < 2; bc++) {
        sh_proj_opts o, on;
        sh_proj_opts_default(&o);
        o.basin_check = bc;
        on = o;
        on.start_patch = 0;
        sh_proj_result r, rn;
        CHECK(sh_project_point(g1, ix, p, &o, &r, w) == SH_OK, "project");
        CHECK(sh_project_point(g1, ix, p, &on, &rn, w) == SH_OK, "project");
        CHECK(r.converged && rn.converged, "basin check %d: converged %d (no patch %d)", bc,
              r.converged, rn.converged);
        CHECK(fabs(r.dist - rn.dist) <= 1e-10 * g1->mass.r_max, "basin check %d: dist %.12g against %.12g",
              bc, r.dist, rn.dist);
        CHECK(r.iter <= 15, "basin check %d: iterations %d", bc, r.iter);
    }
    sh_proj_ws_free(w);
    sh_proj_index_free(ix);
}

/* Above degree 21 no start patches are built (most would exceed their error
 * limit): the default then runs exactly as with start_patch = 0, the same
 * iterations and bits (with patches the iteration counts differ on most
 * queries: patch steps are counted). */
static void test_high_degree_no_patch(void)
{
    sh_shape *s = ref_load_anm(SAMPLE_OTTAWA("20001"), 30);
    CHECK(s != NULL, "load");
    if (!s)
        return;
    sh_proj_index *ix = sh_proj_index_alloc(s, NULL);
    sh_proj_ws *w = sh_proj_ws_alloc(s->N);
    sh_proj_opts o, on;
    sh_proj_opts_default(&o);
    on = o;
    on.start_patch = 0;
    unsigned long long st = 41;
    int diff = 0;
    for (int q = 0; q < 200; q++) {
        double u[3], p[3], rho = s->mass.r_max * (0.3 + 1.2 * ref_u01(&st));
        ref_dir(&st, u);
        for (int k = 0; k < 3; k++)
            p[k] = s->mass.centroid[k] + rho * u[k];
        sh_proj_result r, rn;
        sh_project_point(s, ix, p, &o, &r, w);
        sh_project_point(s, ix, p, &on, &rn, w);
        diff += r.iter != rn.iter || r.dist != rn.dist || r.evals != rn.evals;
    }
    CHECK(s->N > 21 && diff == 0, "N = %d: %d of 200 differ", s->N, diff);
    sh_proj_ws_free(w);
    sh_proj_index_free(ix);
    sh_shape_free(s);
}

static void test_bad_args(void)
{
    sh_proj_index *ix = sh_proj_index_alloc(g1, NULL);
    sh_proj_ws *w = sh_proj_ws_alloc(g1->N);
    sh_proj_opts o;
    sh_proj_result r;
    sh_proj_opts_default(&o);
    double p[3] = {0, INFINITY, 0};
    CHECK(sh_project_point(g1, ix, p, &o, &r, w) == SH_EINVAL, "Inf point");
    p[1] = 0;
    o.method = 7;
    CHECK(sh_project_point(g1, ix, p, &o, &r, w) == SH_EUSAGE, "bad method");
    sh_proj_opts_default(&o);
    CHECK(sh_project_point(g1, NULL, p, &o, &r, w) == SH_EUSAGE, "no index");
    sh_proj_index_free(NULL);
    sh_proj_ws_free(NULL);
    sh_proj_ws_free(w);
    sh_proj_index_free(ix);
}

int main(void)
{
    sh_init();
    g1 = ref_load_anm(SAMPLE_OTTAWA("20001"), 14);
    g2 = ref_load_anm(SAMPLE_AZ, 14);
    if (!g1 || !g2)
        return 1;
    RUN(test_index_identical);
    RUN(test_sphere_all_methods);
    RUN(test_normal_offsets);
    RUN(test_batch_threads);
    RUN(test_bad_args);
    RUN(test_radial_signs);
    RUN(test_far_patch_switch);
    RUN(test_patch_seam);
    RUN(test_high_degree_no_patch);
    RUN(test_concave_cell_split);
    RUN(test_accuracy_20001);
    RUN(test_accuracy_az);
    sh_shape_free(g1);
    sh_shape_free(g2);
    CHECK_EXIT();
}
