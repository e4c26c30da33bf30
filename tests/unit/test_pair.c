/* Contacts between posed SH-bodies (shdda/pair.h): external boxes against
 * dense surface samples, closest points and every contact region against an
 * independent brute-force reference on random pose pairs of real grains.
 *
 * The reference, the random pose pairs and the check loop are in
 * bench/pair_ref.h (shared with bench/bench_pair_check.c, which runs the
 * same check on 1000 pairs).  Reference (independent of lib/pair.c):
 * phi(u) = signed distance from the point X_A(u) of body A to body B's
 * surface, computed with the point projection of shdda/contact.h; its local
 * minima over A's surface are exactly the contacts (common-normal pairs;
 * separated: minimum distance, penetrating: deepest point of A in B).  Found
 * by a dense 120 x 240 grid on A plus a finite-difference Newton polish of
 * phi (gradient analytic by the envelope theorem: grad phi = n_B(foot) .
 * dX_A/du). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <gsl/gsl_rng.h>
#include "shdda.h"
#include "shdda/io.h"
#include "shdda/contact.h"
#include "shdda/pair.h"
#include "check.h"
#include "../../bench/pair_ref.h"
#include "../../lib/pair_internal.h"  /* white box: the per-block covering radii */

static gsl_rng *rng;

/* ---- tests ---------------------------------------------------------------*/
static pref_grain G[4];
static int ngrain = 0;

/* EB contains a dense sampling of the posed surface and is tight. */
static void test_external_box(void)
{
    sh_eval_ws *ew = sh_eval_ws_alloc(G[0].s->N);
    double worst_out = 0, worst_loose = 0;
    for (int trial = 0; trial < 12; trial++) {
        pref_grain *g = &G[trial % ngrain];
        sh_pose p;
        sh_pose_identity(&p);
        pref_rand_quat(rng, p.q);
        p.scale = g->scale * (0.5 + gsl_rng_uniform(rng));
        for (int k = 0; k < 3; k++) p.pos[k] = 4 * gsl_rng_uniform(rng) - 2;
        sh_pair_body b;
        sh_status st;
        CHECK(sh_pair_body_set(&b, g->s, g->ps, &p, &st) == SH_OK, "body_set: %s", st.msg);
        double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (int i = 0; i < 200; i++)
            for (int j = 0; j < 400; j++) {
                sh_surf_point sp;
                double xw[3];
                sh_shape_eval(g->s, 0, (i + 0.5) * M_PI / 200, 2 * M_PI * j / 400, 0, &sp, ew);
                sh_pose_apply(&p, g->s, sp.x, xw);
                for (int k = 0; k < 3; k++) {
                    lo[k] = fmin(lo[k], xw[k]);
                    hi[k] = fmax(hi[k], xw[k]);
                }
            }
        double size = p.scale * g->s->mass.r_max;
        for (int k = 0; k < 3; k++) {
            worst_out = fmax(worst_out, fmax(b.box[2 * k] - lo[k], hi[k] - b.box[2 * k + 1]) / size);
            worst_loose = fmax(worst_loose, fmax(lo[k] - b.box[2 * k], b.box[2 * k + 1] - hi[k]) / size);
        }
    }
    /* conservative: no sample outside; tight: the cube-map interpolation
     * (16 cells per face, second-order error ~ r h^2 / 8 ~ 0.2 %) plus the
     * covering-radius margin (~ 5 % of r for the 65 x 65 grid) */
    CHECK(worst_out <= 0, "dense surface point outside the EB by %g x size", worst_out);
    CHECK(worst_loose < 0.1, "EB looser than 0.1 x size (%g)", worst_loose);
    printf("#   EB: worst slack %.4f x size, none outside\n", worst_loose);
    sh_eval_ws_free(ew);
}

static void test_eob(void)
{
    sh_pair_body a, b;
    memset(&a, 0, sizeof a);
    memset(&b, 0, sizeof b);
    double ba[6] = {0, 1, 0, 1, 0, 1}, bb[6] = {0.5, 2, 0.2, 0.8, 1.05, 2};
    memcpy(a.box, ba, sizeof ba);
    memcpy(b.box, bb, sizeof bb);
    double e[6];
    CHECK(sh_pair_eob(&a, &b, 0.0, e) == 0, "boxes 0.05 apart along z overlap without growth");
    CHECK(sh_pair_eob(&a, &b, 0.03, e) == 1, "boxes 0.05 apart along z grown by 0.03 each must overlap");
    CHECK_CLOSE(e[0], 0.47, 1e-15, "EOB xmin");
    CHECK_CLOSE(e[1], 1.03, 1e-15, "EOB xmax");
    CHECK_CLOSE(e[4], 1.02, 1e-15, "EOB zmin");
    CHECK_CLOSE(e[5], 1.03, 1e-15, "EOB zmax");
}

/* Library against the brute-force reference (bench/pair_ref.h) on 100
 * random pose pairs: gaps 1e-6 .. 0.3 x size, every fifth pair
 * overlapping by up to 5 %. */
static void test_pairs_vs_bruteforce(void)
{
    const int npairs = 100;
    /* both are exact critical points polished to rounding: the distance
     * error is ~1e-12; 1e-9 x size is the requirement */
    const double gap_tol = 1e-9;
    pref_opts po;
    pref_opts_default(&po);
    po.verbose = 1; /* each miss and failure described on stderr */
    po.gap_tol = gap_tol;
    pref_stats st;
    CHECK(pref_check(G, ngrain, npairs, rng, &po, &st) == 0, "pref_check: cannot allocate workspaces");
    CHECK(st.pairs == npairs, "%d of %d pairs run", st.pairs, npairs);
    CHECK(st.nclosest_lost == 0, "%d pairs: closest not found (by the api or the reference)", st.nclosest_lost);
    CHECK(st.emax_closest <= gap_tol && st.nclosest_tol == 0,
          "closest gap error %.3g (%d pairs above %g x size)", st.emax_closest, st.nclosest_tol, gap_tol);
    CHECK(st.nsign == 0, "%d pairs: closest overlap sign differs from the reference", st.nsign);
    CHECK(st.nstatus == 0, "%d sh_pair_contacts calls not SH_OK", st.nstatus);
    CHECK(st.emax_contact <= gap_tol && st.ncontact_tol == 0,
          "contact gap error %.3g (%d contacts above %g x size)", st.emax_contact, st.ncontact_tol, gap_tol);
    /* no contact deeper than its point lies in B (exact signed distance),
     * none penetrating when the reference is separated; every overlap the
     * reference sees (its deepest point, kink or not) reported, and the
     * api's deepest no shallower than the reference's (an upper bound:
     * exact signed distances of A's points) */
    CHECK(st.nfalse == 0, "%d false api contacts", st.nfalse);
    CHECK(st.nover_miss == 0, "%d overlaps not reported", st.nover_miss);
    CHECK(st.emax_depth <= gap_tol, "api deepest above the reference's by %.3g", st.emax_depth);
    CHECK(st.nunconv == 0, "%d unconverged contacts reported", st.nunconv);
    /* Known limitation (docs/CONTACT-PAIRS.md): a shallow secondary minimum
     * whose basin is narrower than a vertex cell may have neither a
     * discrete seed nor a winding cell.  These 100 pairs miss none since
     * the winding seeds (3 of 100 before); bench_pair_check measures 0.7 %
     * of 998 one-sided, 0.2 % from both sides.  Bound at 1 %: one miss
     * here is already a regression to look at. */
    CHECK(st.nmiss <= st.nref / 100, "%d of %d reference contacts missed (> 1 %%)", st.nmiss, st.nref);
    printf("#   %d pairs (%d overlapping, %d with several contacts): %d reference contacts, %d api, "
           "%d missed, %d false; max |gap error| closest %.2e, contacts %.2e; closest Newton "
           "iterations mean %.1f max %d\n",
           st.pairs, st.nover, st.multi, st.nref, st.napi, st.nmiss, st.nfalse, st.emax_closest, st.emax_contact,
           st.it_mean, st.it_max);
}

/* Warm start from a perturbed contact returns the same contact; the
 * alternating projections (paper) agree with Newton on a separated pair. */
static void test_refine_and_altproj(void)
{
    sh_pair_ws *w = sh_pair_ws_alloc(G[0].s->N);
    double emax = 0, eap = 0;
    int apit = 0, nap = 0;
    for (int k = 0; k < 10; k++) {
        sh_pair_body A, B;
        pref_place_pair(rng, &A, &B, &G[k % ngrain], &G[(k + 1) % ngrain], 0.05 + 0.02 * k, w);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        sh_pair_contact c, c2, c3;
        int found;
        sh_pair_closest(&A, &B, 1.0, &o, &c, &found, w, NULL);
        CHECK(found && c.converged, "pair %d closest", k);
        c2 = c;
        c2.ta += 0.02;
        c2.pb -= 0.02;
        sh_pair_refine(&A, &B, &o, &c2, w);
        CHECK(c2.converged, "refine %d", k);
        /* same minimum: the gap to rounding (~1e-15), the points to the
         * conditioning of the minimum (~1e-8) */
        emax = fmax(emax, fabs(c2.gap - c.gap));
        CHECK(fabs(c2.gap - c.gap) < 1e-12, "refine %d gap %.16g vs %.16g", k, c2.gap, c.gap);
        o.method = SH_PAIR_ALTPROJ;
        sh_pair_closest(&A, &B, 1.0, &o, &c3, &found, w, NULL);
        CHECK(found, "altproj %d", k);
        if (found) {
            /* the paper's increment rule (1e-5 rad) stops the linearly
             * converging outer iteration early: distance error ~1e-5 x
             * size at these gaps */
            eap = fmax(eap, fabs(c3.gap - c.gap));
            CHECK(fabs(c3.gap - c.gap) < 1e-3, "altproj %d gap %.10g vs newton %.10g", k, c3.gap, c.gap);
            apit += c3.iter;
            nap++;
        }
    }
    printf("#   refine: max gap change %.2e; alternating projections: mean %.1f outer iterations, max "
           "gap difference to Newton %.2e\n",
           emax, nap ? (double)apit / nap : 0.0, eap);
    sh_pair_ws_free(w);
}


/* Warm-started contacts (sh_pair_contacts_cached) against the full search
 * at every step of a slow relative motion: same contacts, same gaps. */
static void test_cached(void)
{
    sh_pair_ws *w = sh_pair_ws_alloc(G[0].s->N);
    int nsteps = 0, nfulls = 0, nmis = 0;
    double emax = 0;
    for (int k = 0; k < 8; k++) {
        sh_pair_body A, B;
        pref_place_pair(rng, &A, &B, &G[k % ngrain], &G[(k + 2) % ngrain], k % 2 ? 0.003 : -0.002, w);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        sh_pair_cache cache;
        sh_pair_cache_reset(&cache);
        double u[3], axis[3];
        pref_rand_unit(rng, u);
        pref_rand_unit(rng, axis);
        for (int step = 0; step < 20; step++) {
            sh_pose pb = B.pose;
            for (int i = 0; i < 3; i++)
                pb.pos[i] += 2e-4 * u[i];
            /* small rotation about axis: q <- q + 0.5 (0, 1e-3 axis) q */
            double dq[4] = {1, 5e-4 * axis[0], 5e-4 * axis[1], 5e-4 * axis[2]}, q2[4];
            const double *q = pb.q;
            q2[0] = dq[0] * q[0] - dq[1] * q[1] - dq[2] * q[2] - dq[3] * q[3];
            q2[1] = dq[0] * q[1] + dq[1] * q[0] + dq[2] * q[3] - dq[3] * q[2];
            q2[2] = dq[0] * q[2] - dq[1] * q[3] + dq[2] * q[0] + dq[3] * q[1];
            q2[3] = dq[0] * q[3] + dq[1] * q[2] - dq[2] * q[1] + dq[3] * q[0];
            memcpy(pb.q, q2, sizeof q2);
            sh_pair_body_set(&B, G[(k + 2) % ngrain].s, G[(k + 2) % ngrain].ps, &pb, NULL);
            sh_pair_contact c1[16], c2[16];
            int n1 = 0, n2 = 0, full = 0;
            sh_pair_contacts(&A, &B, &o, 16, c1, &n1, w, NULL);
            CHECK(sh_pair_contacts_cached(&A, &B, &o, 0.25 * o.d_contact, &cache, 16, c2, &n2, &full, w, NULL) ==
                      SH_OK, "cached status");
            nsteps++;
            nfulls += full;
            if (n1 > 16) n1 = 16;
            if (n2 > 16) n2 = 16;
            /* every full-search contact tracked (both are Newton-polished
             * critical points: gaps agree to rounding, ~1e-15) */
            for (int a = 0; a < n1; a++) {
                int hit = 0;
                for (int b = 0; b < n2; b++)
                    if (fabs(c1[a].gap - c2[b].gap) < 1e-9) {
                        hit = 1;
                        emax = fmax(emax, fabs(c1[a].gap - c2[b].gap));
                    }
                nmis += !hit;
            }
            CHECK(n1 == n2, "pair %d step %d: %d cached contacts vs %d full", k, step, n2, n1);
        }
    }
    CHECK(nmis == 0, "%d contacts lost by the warm start", nmis);
    CHECK(nfulls < nsteps, "the warm start never refined (%d full searches of %d)", nfulls, nsteps);
    printf("#   cached: %d steps, %d full searches, %d lost, max gap difference %.2e\n", nsteps, nfulls, nmis, emax);
    sh_pair_ws_free(w);
}

static void test_bad_input(void)
{
    sh_pair_body b;
    sh_pose p;
    sh_pose_identity(&p);
    p.scale = -1;
    sh_status st;
    CHECK(sh_pair_body_set(&b, G[0].s, G[0].ps, &p, &st) == SH_EINVAL, "negative scale accepted");
    p.scale = 1;
    p.pos[1] = NAN;
    CHECK(sh_pair_body_set(&b, G[0].s, G[0].ps, &p, &st) == SH_EINVAL, "NaN position accepted");
    CHECK(strstr(st.msg, "y") != NULL, "message names the component: %s", st.msg);
    sh_shape *u = sh_shape_alloc(3);
    CHECK(sh_pair_shape_alloc(u, &st) == NULL && st.code == SH_EUSAGE, "unprepared shape accepted");
    sh_shape_free(u);
    sh_pair_shape_free(NULL);
    sh_pair_ws_free(NULL);
}

/* Configurations taken from a 100-grain drop (bench_dda, step ~500-920):
 * pairs of real grains (Ottawa 20002 against 20088 and 20013, xyz degree
 * 15, about 0.95 m) that already overlapped by millimetres while the
 * narrow phase reported nothing there, so the solver could not push them
 * apart.  Causes (docs/CONTACT-PAIRS.md): (a) the common-normal Newton
 * stalled at a non-root minimum of its merit from a penetrating seed;
 * (b) it converged to a degenerate root where the surfaces cross (gap ~ 0)
 * next to the penetration; (c) B's vertex quadric estimate called the
 * penetrating region a 2 mm gap from A's side (found from B's side). */
typedef struct pile_case {
    int a, b;              /* shapes: 0 = 20002, 1 = 20088, 2 = 20013 */
    double pa[8], pb[8];   /* pos xyz, quaternion wxyz, scale */
    double d_contact;
    int both_sides;
} pile_case;

static double pile_bruteforce(const pref_grain *ga, const pref_grain *gb, const sh_pose *pa, const sh_pose *pb,
                              sh_eval_ws *ew, sh_proj_ws *pw)
{
    /* A sampled on a 200 x 400 grid, each point's signed distance to B by
     * the point projection (shdda/contact.h, independent of lib/pair.c) */
    sh_proj_opts po;
    sh_proj_opts_default(&po);
    double Rb[9], best = INFINITY;
    sh_quat_to_mat(pb->q, Rb);
    for (int i = 0; i < 200; i++)
        for (int j = 0; j < 400; j++) {
            double t = (i + 0.5) * M_PI / 200, p = 2 * M_PI * j / 400, xw[3], xb[3];
            sh_surf_point sp;
            sh_shape_eval(ga->s, 0, t, p, 0, &sp, ew);
            sh_pose_apply(pa, ga->s, sp.x, xw);
            double d[3] = {xw[0] - pb->pos[0], xw[1] - pb->pos[1], xw[2] - pb->pos[2]};
            if (d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > 1.44)
                continue;
            for (int k = 0; k < 3; k++)
                xb[k] = gb->s->mass.centroid[k] + (Rb[k] * d[0] + Rb[3 + k] * d[1] + Rb[6 + k] * d[2]) / pb->scale;
            sh_proj_result r;
            sh_project_point(gb->s, gb->ix, xb, &po, &r, pw);
            if (r.dist * pb->scale < best)
                best = r.dist * pb->scale;
        }
    return best;
}

static void test_dense_pile_cases(void)
{
    static const pile_case cases[3] = {
        {0, 1,
         {0.073869076238058162, 2.4498421979538998, 0.60830149406331901, 0.26773888171011345, 0.25078336348723523,
          -0.045679874783234764, 0.92915926775684443, 0.0031366803418982118},
         {0.21410419241838927, 3.2798299628757621, 1.4355012630555413, 0.14751464585142904, 0.89170474834483593,
          0.40550273278899146, 0.13663676203445471, 0.0044023887534547553},
         0.021173173496304699, 0},
        {0, 2,
         {0.037284930583815594, 1.9942045112137492, 0.67869017087953221, 0.20436443629255927, 0.28939752159628734,
          -0.37653793584809819, 0.85598097790780636, 0.0031366803418982118},
         {-0.0071714284320776008, 2.0049188516275676, 1.9384943306469777, -0.10184609164787917, -0.6591594471005664,
          0.15504084151514175, -0.72876507488792586, 0.0074449352596373313},
         0.013900104638077043, 0},
        {0, 2,
         {0.03748258637672245, 1.9939760073657693, 0.67872475716870972, 0.20427098030563537, 0.28961215410453772,
          -0.37660716935802602, 0.85590023179576225, 0.0031366803418982118},
         {-0.0070398330212788872, 2.0047550560081633, 1.9387437936478371, -0.10208768488928778, -0.65875206914398521,
          0.1549498894175777, -0.72911888451880347, 0.0074449352596373313},
         0.013888474957832363, 1},
    };
    const char *paths[3] = {SAMPLE_OTTAWA("20002"), SAMPLE_OTTAWA("20088"), SAMPLE_OTTAWA("20013")};
    pref_grain g[3];
    int ok = 1;
    for (int i = 0; i < 3; i++)
        ok &= pref_load_grain(paths[i], 14, &g[i]);
    CHECK(ok, "cannot load the pile grains");
    sh_pair_ws *w = sh_pair_ws_alloc(15);
    sh_eval_ws *ew = sh_eval_ws_alloc(15);
    sh_proj_ws *pw = sh_proj_ws_alloc(15);
    for (int k = 0; ok && k < 3; k++) {
        const pile_case *pc = &cases[k];
        sh_pose pa, pb;
        sh_pose_identity(&pa);
        sh_pose_identity(&pb);
        for (int c = 0; c < 3; c++) { pa.pos[c] = pc->pa[c]; pb.pos[c] = pc->pb[c]; }
        for (int c = 0; c < 4; c++) { pa.q[c] = pc->pa[3 + c]; pb.q[c] = pc->pb[3 + c]; }
        pa.scale = pc->pa[7];
        pb.scale = pc->pb[7];
        sh_pair_body A, B;
        sh_pair_body_set(&A, g[pc->a].s, g[pc->a].ps, &pa, NULL);
        sh_pair_body_set(&B, g[pc->b].s, g[pc->b].ps, &pb, NULL);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 0.95);
        o.d_contact = pc->d_contact;      /* the simulator's settings */
        o.max_pen = 0.0475;
        o.d_overlap = 9.5e-10;
        o.both_sides = pc->both_sides;
        sh_pair_contact cs[16];
        int n = 0;
        CHECK(sh_pair_contacts(&A, &B, &o, 16, cs, &n, w, NULL) == SH_OK, "case %d: status", k);
        double ref = pile_bruteforce(&g[pc->a], &g[pc->b], &pa, &pb, ew, pw);
        double gmin = INFINITY;
        for (int q = 0; q < n && q < 16; q++)
            if (cs[q].converged && cs[q].gap < gmin) gmin = cs[q].gap;
        /* the api's deepest point is an exact local minimum of the signed
         * distance, the reference a 200 x 400 sample of it (spacing ~1.5
         * cm on these grains, so within ~ kappa h^2 / 2 ~ 3e-4 m of the
         * minimum): deeper than the sample, and not by more than 1 mm */
        CHECK(ref < -1e-3, "case %d: the reference sees no penetration (%g)", k, ref);
        CHECK(gmin <= ref + 1e-12 && gmin >= ref - 1e-3, "case %d: deepest contact %.6e vs sampled minimum %.6e", k,
              gmin, ref);
        printf("#   pile case %d (both_sides %d): deepest contact %.5e m, sampled minimum %.5e m, %d contacts\n", k,
               pc->both_sides, gmin, ref, n);
    }
    sh_pair_ws_free(w);
    sh_eval_ws_free(ew);
    sh_proj_ws_free(pw);
    for (int i = 0; i < 3; i++)
        pref_free_grain(&g[i]);
}

/* A scene may hold shapes of several degrees, with one workspace at the
 * highest (the simulator's and sh-pack's): pairs of a degree-10 and a
 * degree-14 grain through a degree-15 workspace, against the brute-force
 * reference, with the same bars as test_pairs_vs_bruteforce.  Before the
 * evaluation read the Legendre values in the workspace's layout, such
 * pairs saw garbage surfaces (O(size) errors). */
static void test_mixed_degrees(void)
{
    pref_grain g[2];
    g[0] = G[0];
    int ok = pref_load_grain(SAMPLE_OTTAWA("20066"), 14, &g[1]);
    CHECK(ok, "load degree-14 grain");
    if (!ok)
        return;
    CHECK(g[0].s->N != g[1].s->N, "degrees %d and %d should differ", g[0].s->N, g[1].s->N);
    pref_opts po;
    pref_opts_default(&po);
    po.verbose = 1;
    po.gap_tol = 1e-9;
    pref_stats st;
    CHECK(pref_check(g, 2, 24, rng, &po, &st) == 0, "pref_check: cannot allocate workspaces");
    CHECK(st.pairs == 24 && st.nclosest_lost == 0 && st.nsign == 0 && st.nstatus == 0, "pairs %d, closest lost %d, sign %d, status %d",
          st.pairs, st.nclosest_lost, st.nsign, st.nstatus);
    CHECK(st.emax_closest <= 1e-9 && st.emax_contact <= 1e-9, "gap errors closest %.3g, contacts %.3g", st.emax_closest,
          st.emax_contact);
    CHECK(st.nfalse == 0 && st.nunconv == 0, "%d false, %d unconverged", st.nfalse, st.nunconv);
    CHECK(st.nmiss <= st.nref / 100, "%d of %d reference contacts missed", st.nmiss, st.nref);
    printf("#   degree %d with degree %d, one degree-15 workspace: %d pairs, %d reference contacts, %d missed, "
           "max |gap error| %.2e\n", g[0].s->N, g[1].s->N, st.pairs, st.nref, st.nmiss, fmax(st.emax_closest, st.emax_contact));
    pref_free_grain(&g[1]);
}

/* The candidate phase's search radius rests on the per-block covering
 * radii: every surface point of a grid cell is within bcov[b] of the
 * cell's nearest corner, for each block b holding a corner (pole caps: of
 * the first or last row of vertices, for every block of the first or last
 * block row).  bcov is a 5 x 5 sampling of each cell plus a Lipschitz
 * allowance for the points between samples (lib/pair.c), so the bound must
 * hold at every random point (ratio <= 1); it must also be tight enough to
 * pay (ratio above 0.7 somewhere: the allowance adds about a quarter of a
 * cell's radius, so the measured ratio sits near 0.8).  Degree 10 and 14
 * grains, 50,000 points each, a third of them in the pole caps. */
static void test_block_cover(void)
{
    pref_grain g14[2];
    int ok14 = pref_load_grain(SAMPLE_OTTAWA("20001"), 14, &g14[0]) &&
               pref_load_grain(SAMPLE_OTTAWA("20066"), 14, &g14[1]);
    CHECK(ok14, "load degree-14 grains");
    if (!ok14)
        return;
    sh_eval_ws *ew = sh_eval_ws_alloc(15);
    double worst = 0, worst_all = 0;
    for (int gi = 0; gi < ngrain + 2; gi++) {
        const sh_shape *s = gi < ngrain ? G[gi].s : g14[gi - ngrain].s;
        const sh_pair_shape *ps = gi < ngrain ? G[gi].ps : g14[gi - ngrain].ps;
        double gw = 0;
        for (int b = 0; b < NBLK; b++)
            CHECK(ps->bcov[b] > 0, "grain %d block %d: bcov %g", gi, b, ps->bcov[b]);
        printf("#   grain %d: largest block covering radius / cover %.3f\n", gi, ps->bcov_max / ps->cover);
        for (int q = 0; q < 50000; q++) {
            double t, p = 2 * M_PI * gsl_rng_uniform(rng);
            if (q % 3 == 0) {
                t = 0.5 * PDT * gsl_rng_uniform(rng);
                if (q % 2)
                    t = M_PI - t;
            } else
                t = 0.5 * PDT + (M_PI - PDT) * gsl_rng_uniform(rng);
            sh_surf_point sp;
            sh_shape_eval(s, 0, t, p, 0, &sp, ew);
            double dm = INFINITY, bound = INFINITY;
            if (t < 0.5 * PDT || t >= M_PI - 0.5 * PDT) {
                int row = t < 0.5 * PDT ? 0 : PG - 1;
                for (int j = 0; j < PG; j++)
                    dm = fmin(dm, v3dist(sp.x, ps->xv + 3 * (row * PG + j)));
                for (int bj = 0; bj < 16; bj++)
                    bound = fmin(bound, ps->bcov[(row ? 15 : 0) * 16 + bj]);
            } else {
                int i = (int)floor(t / PDT - 0.5), j = (int)floor(p / PDP) % PG;
                if (i > PG - 2)
                    i = PG - 2;
                int cs[4] = {i * PG + j, i * PG + (j + 1) % PG, (i + 1) * PG + j, (i + 1) * PG + (j + 1) % PG};
                for (int k = 0; k < 4; k++) {
                    dm = fmin(dm, v3dist(sp.x, ps->xv + 3 * cs[k]));
                    bound = fmin(bound, ps->bcov[vertex_block(cs[k])]);
                }
            }
            gw = fmax(gw, dm / bound);
        }
        CHECK(gw <= 1.0, "grain %d: a surface point %.3f x its block covering radius from the nearest corner", gi, gw);
        worst = fmax(worst, gw);
        worst_all = fmax(worst_all, gw);
    }
    CHECK(worst > 0.7, "block covering radii not tight: largest ratio %.3f", worst);
    printf("#   largest (distance to nearest corner) / (block covering radius): %.3f\n", worst_all);
    sh_eval_ws_free(ew);
    for (int i = 0; i < 2; i++)
        pref_free_grain(&g14[i]);
}


/* The blocks' slabs (side_seeds culls a block when a point lies farther
 * than d + h from its mid-plane): every vertex of a block lies within h of
 * the plane through its centre with normal n (|n| = 1), so the culling
 * predicate never drops a block holding a vertex within d of the point:
 * checked by brute force over each block's vertices for random points
 * around the grain (a culled block whose nearest vertex is within d would
 * be a miss of the exact candidate search).  The slabs must also be much
 * thinner than the spheres, or they cull nothing (median h / r 0.06-0.09
 * on these grains; 0.5 allows for other shapes). */
static void test_block_slab(void)
{
    for (int gi = 0; gi < ngrain; gi++) {
        const sh_pair_shape *ps = G[gi].ps;
        double hr[NBLK];
        int bad = 0, miss = 0, culled = 0;
        for (int b = 0; b < NBLK; b++) {
            const double *c = ps->bsph + 4 * b, *sl = ps->bslab + 4 * b;
            CHECK(fabs(v3norm(sl) - 1) < 1e-12 && sl[3] > 0, "grain %d block %d: slab normal |n| = %g, h = %g",
                  gi, b, v3norm(sl), sl[3]);
            for (int t = ps->bstart[b]; t < ps->bstart[b + 1]; t++) {
                const double *x = ps->xv + 3 * ps->bid[t];
                double d[3] = {x[0] - c[0], x[1] - c[1], x[2] - c[2]};
                bad += !(fabs(v3dot(sl, d)) <= sl[3]);
            }
            hr[b] = sl[3] / c[3];
        }
        CHECK(bad == 0, "grain %d: %d vertices outside their block's slab", gi, bad);
        for (int i = 1; i < NBLK; i++)   /* insertion sort for the median */
            for (int k = i; k > 0 && hr[k] < hr[k - 1]; k--) {
                double tmp = hr[k]; hr[k] = hr[k - 1]; hr[k - 1] = tmp;
            }
        CHECK(hr[NBLK / 2] < 0.5, "grain %d: median slab half-thickness / sphere radius %.3f", gi, hr[NBLK / 2]);
        for (int q = 0; q < 2000; q++) {
            /* a surface vertex pushed off along a random direction by up to
             * 0.3 rmax, and a search distance up to 0.2 rmax */
            const double *v = ps->xv + 3 * (int)(gsl_rng_uniform(rng) * PNV);
            double x[3], u[3], len = 0;
            for (int k = 0; k < 3; k++) {
                u[k] = gsl_rng_uniform(rng) - 0.5;
                len += u[k] * u[k];
            }
            len = sqrt(len);
            double off = 0.3 * ps->rmax * gsl_rng_uniform(rng), dq = 0.2 * ps->rmax * gsl_rng_uniform(rng);
            for (int k = 0; k < 3; k++)
                x[k] = v[k] + off * u[k] / len;
            for (int b = 0; b < NBLK; b++) {
                const double *c = ps->bsph + 4 * b, *sl = ps->bslab + 4 * b;
                double e[3] = {c[0] - x[0], c[1] - x[1], c[2] - x[2]};
                if (fabs(v3dot(e, sl)) < dq + sl[3])
                    continue;
                culled++;
                double dm = INFINITY;
                for (int t = ps->bstart[b]; t < ps->bstart[b + 1]; t++)
                    dm = fmin(dm, v3dist(x, ps->xv + 3 * ps->bid[t]));
                miss += dm < dq;
            }
        }
        CHECK(miss == 0, "grain %d: %d culled blocks hold a vertex within the search distance", gi, miss);
        CHECK(culled > 0, "grain %d: the slab culled nothing", gi);
        printf("#   grain %d: median h / r %.3f, %d block cullings checked\n", gi, hr[NBLK / 2], culled);
    }
}

/* Warm seeds (sh_pair_opts.warm): the parameters of contacts found earlier
 * start Newton where the vertex search found nothing.  On random pose pairs
 * of real grains (gaps 1e-4 .. 2e-2, d_contact 0.05):
 * - warm seeds at the call's own contacts change nothing (no Newton run,
 *   bit-identical output);
 * - the one-sided search warm-seeded with the both-sided search's contacts
 *   finds every one of them, including those the one-sided search alone
 *   misses (about 0.5 % of contacts, bench_pair_check), which must occur
 *   in these pairs for the test to mean anything;
 * - a warm seed of NaN parameters is ignored, one on a body far away adds
 *   nothing. */
static int has_contact(const sh_pair_contact *c, int n, const sh_pair_contact *x)
{
    /* the same critical point from another start: points agree to the
     * Newton tolerance (1e-9 rad steps, ~1e-9 size), gaps to rounding */
    for (int k = 0; k < n; k++)
        if (v3dist(c[k].a, x->a) <= 1e-7 && v3dist(c[k].b, x->b) <= 1e-7 && fabs(c[k].gap - x->gap) <= 1e-12)
            return 1;
    return 0;
}

/* bit-identical contact lists (field by field: the struct has padding) */
static int same_list(const sh_pair_contact *x, const sh_pair_contact *y, int n)
{
    for (int k = 0; k < n; k++) {
        const sh_pair_contact *a = &x[k], *b = &y[k];
        if (memcmp(a->a, b->a, sizeof a->a) || memcmp(a->b, b->b, sizeof a->b) || memcmp(a->n, b->n, sizeof a->n) ||
            a->gap != b->gap || a->ta != b->ta || a->pa != b->pa || a->tb != b->tb || a->pb != b->pb ||
            a->chart_a != b->chart_a || a->chart_b != b->chart_b || a->iter != b->iter ||
            a->converged != b->converged || a->grad != b->grad)
            return 0;
    }
    return 1;
}

static void to_warm(const sh_pair_contact *c, int n, sh_pair_warm *w)
{
    for (int k = 0; k < n; k++)
        w[k] = (sh_pair_warm){.chart_a = c[k].chart_a, .chart_b = c[k].chart_b,
                              .ta = c[k].ta, .pa = c[k].pa, .tb = c[k].tb, .pb = c[k].pb};
}

static void test_warm_seeds(void)
{
    int N = 0;
    for (int i = 0; i < ngrain; i++)
        N = G[i].s->N > N ? G[i].s->N : N;
    sh_pair_ws *w = sh_pair_ws_alloc(N);
    CHECK(w != NULL, "workspace");
    if (!w)
        return;
    enum { NP = 1500, MAXC = 16 };
    int lost = 0, recovered = 0, unchanged_bad = 0, missing = 0, nan_bad = 0, runs_total = 0, nstatus = 0;
    for (int k = 0; k < NP; k++) {
        const pref_grain *ga = &G[k % ngrain], *gb = &G[(k / ngrain + 1) % ngrain];
        sh_pair_body A, B;
        double gap = exp(log(1e-4) + (log(2e-2) - log(1e-4)) * gsl_rng_uniform(rng));
        pref_place_pair(rng, &A, &B, ga, gb, gap, w);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        o.d_contact = 0.05;
        sh_pair_contact c1[MAXC], c2[MAXC], c3[MAXC];
        int n1 = 0, n2 = 0, n3 = 0, runs, found;
        if (sh_pair_contacts(&A, &B, &o, MAXC, c1, &n1, w, NULL) != SH_OK)
            nstatus++;
        o.both_sides = 1;
        if (sh_pair_contacts(&A, &B, &o, MAXC, c2, &n2, w, NULL) != SH_OK)
            nstatus++;
        o.both_sides = 0;
        n1 = n1 < MAXC ? n1 : MAXC;
        n2 = n2 < MAXC ? n2 : MAXC;
        /* own contacts as warm seeds: nothing to do */
        sh_pair_warm ws[MAXC + 1];
        to_warm(c1, n1, ws);
        o.warm = ws;
        o.nwarm = n1;
        sh_pair_contacts(&A, &B, &o, MAXC, c3, &n3, w, NULL);
        sh_pair_ws_warm_stats(w, &runs, &found);
        if (n3 != n1 || runs || found || !same_list(c1, c3, n1))
            unchanged_bad++;
        /* both-sided contacts as warm seeds of the one-sided search */
        to_warm(c2, n2, ws);
        o.nwarm = n2;
        sh_pair_contacts(&A, &B, &o, MAXC, c3, &n3, w, NULL);
        sh_pair_ws_warm_stats(w, &runs, &found);
        runs_total += runs;
        int nlost = 0;
        for (int q = 0; q < n2; q++) {
            int in1 = has_contact(c1, n1, &c2[q]);
            nlost += !in1;
            if (!has_contact(c3, n3 < MAXC ? n3 : MAXC, &c2[q]))
                missing++;
            else if (!in1)
                recovered++;
        }
        lost += nlost;
        /* NaN parameters are skipped; the result is the plain one */
        ws[0] = (sh_pair_warm){.ta = NAN, .pa = 1, .tb = 1, .pb = 1};
        o.nwarm = 1;
        sh_pair_contacts(&A, &B, &o, MAXC, c3, &n3, w, NULL);
        sh_pair_ws_warm_stats(w, &runs, &found);
        if (n3 != n1 || runs || !same_list(c1, c3, n1))
            nan_bad++;
        o.warm = NULL;
        o.nwarm = 0;
    }
    CHECK(nstatus == 0, "%d sh_pair_contacts calls not SH_OK", nstatus);
    CHECK(unchanged_bad == 0, "%d pairs: warm seeds at the call's own contacts changed the result", unchanged_bad);
    CHECK(nan_bad == 0, "%d pairs: a NaN warm seed changed the result", nan_bad);
    CHECK(lost >= 1, "no contact of the both-sided search was missed one-sided in %d pairs: the test proves nothing",
          NP);
    CHECK(missing == 0, "%d both-sided contacts not found by the warm-seeded one-sided search", missing);
    CHECK(recovered == lost, "%d of %d contacts the one-sided search missed recovered by warm seeds", recovered,
          lost);
    printf("#   %d pairs: %d contacts missed one-sided and recovered by warm seeds (%d warm Newton runs)\n", NP,
           recovered, runs_total);
    /* a warm seed from a contact of bodies now far apart adds nothing */
    {
        sh_pair_body A, B;
        pref_place_pair(rng, &A, &B, &G[0], &G[1], 1e-3, w);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        sh_pair_contact c[MAXC];
        int n = 0, runs;
        sh_pair_contacts(&A, &B, &o, MAXC, c, &n, w, NULL);
        CHECK(n >= 1, "placed pair at gap 1e-3 has no contact");
        sh_pair_warm ws[MAXC];
        to_warm(c, n < MAXC ? n : MAXC, ws);
        sh_pose pb = B.pose;
        for (int i = 0; i < 3; i++) pb.pos[i] -= 0.3 * c[0].n[i];   /* B moves 0.3 away from A */
        sh_pair_body_set(&B, G[1].s, G[1].ps, &pb, NULL);
        o.warm = ws;
        o.nwarm = n < MAXC ? n : MAXC;
        int m = 0;
        sh_pair_contacts(&A, &B, &o, MAXC, c, &m, w, NULL);
        sh_pair_ws_warm_stats(w, &runs, NULL);
        CHECK(m == 0 && runs == 0, "bodies 0.3 apart: %d contacts, %d warm runs (want 0, 0)", m, runs);
    }
    sh_pair_ws_free(w);
}

/* A stalled run is no contact.  The exact poses of two grains of the
 * 10,000-grain drop of bench_dda (step 917, default solver, both-sided
 * search; Ottawa 20072 and 20002 read at degree 14 as the bench reads them)
 * in which one seed's nested minimisation stopped on a tiny accepted step
 * away from any common-normal pair and was reported as a 0.29 m overlap
 * (certificate 0.27 m), while the grains were 1.3e-6 m apart: the position
 * correction then threw them 0.13 m apart.  Every contact returned must be
 * a common-normal pair (certificate <= 1e-8 size, PAIR_CERT_TOL: true
 * contacts have ~1e-15) and no deeper than the point a really lies: the
 * signed distance of a to B by the point projection (global mode, an
 * independent computation) is <= gap + 1e-9 size (equal when b is a's
 * closest point of B; the projection's error is ~1e-15 size). */
static void test_stalled_run(void)
{
    pref_grain ga, gb;
    if (!pref_load_grain(SAMPLE_OTTAWA("20072"), 14, &ga) || !pref_load_grain(SAMPLE_OTTAWA("20002"), 14, &gb)) {
        CHECK(0, "load 20072, 20002");
        return;
    }
    sh_pose pa = {.scale = 0x1.8e96020ab6dbcp-7,
                  .pos = {0x1.1e728ca790555p+3, 0x1.0d243a5ec8ed4p+4, 0x1.8b40bd375ea28p+0},
                  .q = {-0x1.02079712b8babp-2, -0x1.d12f497c5e428p-2, 0x1.b3e158ef3e82fp-1, -0x1.2c39c4e949b76p-4}};
    sh_pose pb = {.scale = 0x1.9b2186f91124bp-9,
                  .pos = {0x1.1d9ef43b3fb11p+3, 0x1.0ee3288e52bf4p+4, 0x1.5d7edcffcb4fcp+1},
                  .q = {0x1.ee896e7bcbca6p-4, 0x1.14fededda8678p-2, 0x1.ae469a847219cp-1, -0x1.d0c62cfb6bcbcp-2}};
    sh_pair_body A, B;
    sh_status st;
    int ok = sh_pair_body_set(&A, ga.s, ga.ps, &pa, &st) == SH_OK && sh_pair_body_set(&B, gb.s, gb.ps, &pb, &st) == SH_OK;
    CHECK(ok, "poses");
    sh_pair_ws *w = sh_pair_ws_alloc(15);
    sh_proj_ws *pw = sh_proj_ws_alloc(15);
    if (ok && w && pw) {
        double size = fmax(A.radius, B.radius);
        sh_pair_opts o;
        sh_pair_opts_default(&o, size);
        o.d_contact = 0.0234448;    /* the simulator's: 2 x the step's relative motion */
        o.both_sides = 1;
        enum { MAXC = 16 };
        sh_pair_contact c[MAXC];
        int n = 0, bad_cert = 0, too_deep = 0;
        double worst = 0;
        CHECK(sh_pair_contacts(&A, &B, &o, MAXC, c, &n, w, &st) == SH_OK, "sh_pair_contacts");
        for (int k = 0; k < n && k < MAXC; k++) {
            if (!(c[k].grad <= 1e-8 * size))
                bad_cert++;
            /* a in B's body frame: x_b = R^T (x - pos) / scale + centroid */
            double d[3], xb[3];
            for (int i = 0; i < 3; i++) d[i] = c[k].a[i] - B.pose.pos[i];
            for (int i = 0; i < 3; i++)
                xb[i] = (B.R[i] * d[0] + B.R[3 + i] * d[1] + B.R[6 + i] * d[2]) / B.pose.scale + gb.s->mass.centroid[i];
            sh_proj_opts po;
            sh_proj_opts_default(&po);
            po.global = 1;
            sh_proj_result r;
            sh_project_point(gb.s, gb.ix, xb, &po, &r, pw);
            double excess = r.dist * B.pose.scale - c[k].gap;
            worst = fmax(worst, excess);
            if (!(excess <= 1e-9 * size))
                too_deep++;
        }
        /* the pair touches at 1.3e-6 m; the three other minima lie below
         * d_contact (1.0e-3, 9.8e-3, 1.6e-2 m): all four and nothing else */
        CHECK(n == 4, "%d contacts (want the 4 minima)", n);
        CHECK(n > 0 && fabs(c[0].gap - 1.31894e-06) < 1e-10 * size + 1e-11, "closest gap %.6g (want 1.31894e-06)", n ? c[0].gap : NAN);
        CHECK(!bad_cert, "%d contacts with a certificate above 1e-8 size", bad_cert);
        CHECK(!too_deep, "%d contacts deeper than their point lies in B (worst excess %.3g)", too_deep, worst);
    }
    sh_proj_ws_free(pw);
    sh_pair_ws_free(w);
    pref_free_grain(&ga);
    pref_free_grain(&gb);
}

/* A and B at the recorded poses pa, pb, a pair workspace and a reference
 * context for them (the recorded-pose tests below).  Returns 1 if all were
 * set up; posed_close frees the workspaces either way. */
static int posed_open(const pref_grain *ga, const pref_grain *gb, const sh_pose *pa, const sh_pose *pb,
                      sh_pair_body *A, sh_pair_body *B, sh_pair_ws **w, pref_ctx *rc)
{
    int N = ga->s->N > gb->s->N ? ga->s->N : gb->s->N;
    *w = sh_pair_ws_alloc(N);
    rc->ew = sh_eval_ws_alloc(N);
    rc->pw = sh_proj_ws_alloc(N);
    if (sh_pair_body_set(A, ga->s, ga->ps, pa, NULL) != SH_OK || sh_pair_body_set(B, gb->s, gb->ps, pb, NULL) != SH_OK ||
        !*w || !rc->ew || !rc->pw)
        return 0;
    sh_proj_opts_default(&rc->po);
    pref_ctx_pose(rc, ga, gb, &A->pose, &B->pose);
    return 1;
}

static void posed_close(sh_pair_ws *w, pref_ctx *rc)
{
    sh_eval_ws_free(rc->ew);
    sh_proj_ws_free(rc->pw);
    sh_pair_ws_free(w);
}

/* A deep overlap whose deepest point is a kink: bench_pair_check (seed 99,
 * pair 805) placed grains 20013 and 20088 8.8 % into each other, and
 * sh_pair_contacts reported only a separated minimum elsewhere (gap
 * 3.5e-3), sh_pair_closest a surface crossing (gap 0).  The deepest point of
 * A in B lies on B's medial axis, equidistant to two feet of B (normals 24
 * degrees apart): phi there is the max of two smooth branches, no critical
 * point.  Pose recorded at that commit (decimal, 17 digits: exact).
 * Reference: pref_reference's dmin (grid minimum of the exact signed
 * distance, then a derivative-free zoom of it; an upper bound of the true
 * minimum since it is phi of an actual point of A).  Tolerances: the api's
 * kink solve converges quadratically (residual 1e-14); the zoom reference
 * sits 4.5e-11 above it (window searches along the kink's V-shaped valley
 * stall short of its minimum; a single shrinking window: 4.3e-10), so the
 * deepest gap must lie in [dmin - 1e-9, dmin + 1e-9]; each contact's
 * gap must equal the exact signed distance of its point to B (global
 * projection) to 1e-12 (both are projections converged to 1e-13). */
static void test_deep_kink(void)
{
    const pref_grain *ga = &G[1], *gb = &G[3];   /* 20013, 20088 */
    sh_pose pa = {.scale = 0.0080162253123583459,
                  .pos = {0, 0, 0},
                  .q = {0.39725080467587198, -0.67957151028662754, 0.46039417448476733, -0.41037978104630585}};
    sh_pose pb = {.scale = 0.004925466266790246,
                  .pos = {0.014537147732477464, -0.19325435779724406, -0.92716004897576954},
                  .q = {-0.81928467959930817, 0.27148064163445335, -0.45440781009879544, 0.22041873131116038}};
    sh_pair_body A, B;
    sh_pair_ws *w;
    pref_ctx rc;
    sh_status st;
    int ok = posed_open(ga, gb, &pa, &pb, &A, &B, &w, &rc);
    CHECK(ok, "poses and workspaces");
    if (ok) {
        pref_res rr;
        pref_reference(&rc, B.box, 0.05, &rr);
        /* the case is what it claims: a deep overlap, no smooth minimum there */
        CHECK(rr.dmin < -0.08 && rr.gmin > 0, "reference deepest %.6g, smooth minimum %.6g", rr.dmin, rr.gmin);
        for (int both = 0; both < 2; both++) {
            sh_pair_opts o;
            sh_pair_opts_default(&o, 1.0);
            o.d_contact = 0.02;
            o.both_sides = both;
            sh_pair_contact cs[16];
            int n = 0, nk = 0, bad = 0;
            CHECK(sh_pair_contacts(&A, &B, &o, 16, cs, &n, w, &st) == SH_OK, "sh_pair_contacts");
            double deepest = INFINITY;
            for (int q = 0; q < n && q < 16; q++) {
                deepest = fmin(deepest, cs[q].gap);
                if (cs[q].feature == 1) nk++;
                double phi = pref_phi_eval(&rc, cs[q].chart_a, cs[q].ta, cs[q].pa, (double[3]){0}, NULL, NULL);
                if (!(fabs(phi - cs[q].gap) <= 1e-12) || !cs[q].converged || !(cs[q].grad <= 1e-8)) bad++;
            }
            CHECK(n >= 2 && nk == 2, "both_sides %d: %d contacts, %d at the kink (want its 2 feet)", both, n, nk);
            CHECK(deepest >= rr.dmin - 1e-9 && deepest <= rr.dmin + 1e-9, "both_sides %d: deepest %.15g vs reference %.15g",
                  both, deepest, rr.dmin);
            CHECK(!bad, "both_sides %d: %d contacts whose gap is not their point's signed distance (or unconverged)", both,
                  bad);
            if (n >= 2 && nk == 2) {
                /* one point of A, two distinct feet of B at the same distance */
                CHECK(pref_d2(cs[0].a, cs[1].a) < 1e-24 && pref_d2(cs[0].b, cs[1].b) > 1e-4 &&
                          fabs(cs[0].gap - cs[1].gap) < 1e-12,
                      "kink contacts: a apart %.3g, b apart %.3g, gaps %.15g %.15g", sqrt(pref_d2(cs[0].a, cs[1].a)),
                      sqrt(pref_d2(cs[0].b, cs[1].b)), cs[0].gap, cs[1].gap);
            }
        }
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        sh_pair_contact c;
        int found = 0;
        sh_pair_closest(&A, &B, 0.5, &o, &c, &found, w, &st);
        CHECK(found && fabs(c.gap - rr.dmin) <= 1e-9, "closest: found %d gap %.15g vs reference %.15g", found, c.gap,
              rr.dmin);
    }
    posed_close(w, &rc);
}

/* A false deep overlap: grains 20088 and 20001 0.0047 apart (an
 * intermediate pose of bench_pair_check's placement, seed 31337 pair 163).
 * With a large search distance and seeds from both bodies a Newton run
 * wandered to a pair of opposite faces (a on A's far side, outside B) whose
 * second-order type mimics a deepest point, and sh_pair_contacts reported a
 * converged contact of gap -1.63.  Every contact's gap must equal the signed
 * distance of its point to B (exact global projection) to 1e-9 (both
 * converge to 1e-13; 1e-9 is the distance bar), and the closest
 * gap is the true 0.0047214314. */
static void test_false_deep(void)
{
    const pref_grain *ga = &G[3], *gb = &G[0];   /* 20088, 20001 */
    sh_pose pa = {.scale = 0.004925466266790246,
                  .pos = {0, 0, 0},
                  .q = {0.47423886600865561, 0.49961638374687078, 0.43414711092124153, -0.58051464506699846}};
    sh_pose pb = {.scale = 0.0047419373425354842,
                  .pos = {-0.75324237925282567, -0.60044437204735379, -0.042150376368530411},
                  .q = {0.83100892351003075, -0.21136599224379418, -0.42944667803197722, -0.28341513208859431}};
    sh_pair_body A, B;
    sh_pair_ws *w;
    pref_ctx rc;
    sh_status st;
    int ok = posed_open(ga, gb, &pa, &pb, &A, &B, &w, &rc);
    CHECK(ok, "poses and workspaces");
    if (ok) {
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        o.d_contact = 2.0;
        o.both_sides = 1;
        sh_pair_contact cs[32];
        int n = 0, bad = 0;
        CHECK(sh_pair_contacts(&A, &B, &o, 32, cs, &n, w, &st) == SH_OK, "sh_pair_contacts");
        for (int q = 0; q < n && q < 32; q++) {
            double phi = pref_phi_eval(&rc, cs[q].chart_a, cs[q].ta, cs[q].pa, (double[3]){0}, NULL, NULL);
            if (!(fabs(phi - cs[q].gap) <= 1e-9)) {
                bad++;
                printf("#   contact %d: gap %.9g but its point's signed distance is %.9g\n", q, cs[q].gap, phi);
            }
        }
        CHECK(n > 0 && !bad, "%d contacts, %d whose gap is not their point's signed distance", n, bad);
        sh_pair_opts_default(&o, 1.0);
        sh_pair_contact c;
        int found = 0;
        sh_pair_closest(&A, &B, 2.0, &o, &c, &found, w, &st);
        CHECK(found && fabs(c.gap - 0.00472143144619) < 1e-12, "closest: found %d gap %.15g (want 0.00472143144619)", found,
              c.gap);
    }
    posed_close(w, &rc);
}

/* A 14 % overlap whose deepest point the seeds lost: grains 20013 and 20066
 * (bench_pair_check --max-overlap 0.15, seed 4242 pair 529, pose recorded
 * before the fix).  The seed next to the deepest point ran to a farther
 * foot and was rejected, and only a kink 0.1336 deep was reported; the
 * deepest point is a smooth minimum 0.1361 deep.  The api's deepest must be
 * no shallower than the reference's (an upper bound of the true minimum: the
 * exact signed distance of a point of A; 1e-9 is the distance bar)
 * and each contact's gap its point's exact signed distance to 1e-12 (both
 * are projections converged to 1e-13). */
static void test_deep_seed(void)
{
    const pref_grain *ga = &G[1], *gb = &G[2];   /* 20013, 20066 */
    sh_pose pa = {.scale = 0.0080162253123583459,
                  .pos = {0, 0, 0},
                  .q = {0.39499131928613906, 0.78241145560022385, 0.27615576850631224, 0.39440101845053899}};
    sh_pose pb = {.scale = 0.0039900773079294726,
                  .pos = {0.63349054962238938, 0.74571472093370772, -0.41810943335234813},
                  .q = {-0.093240375226498001, -0.89840944104870879, 0.27664002146858602, 0.32808079368355098}};
    sh_pair_body A, B;
    sh_pair_ws *w;
    pref_ctx rc;
    sh_status st;
    int ok = posed_open(ga, gb, &pa, &pb, &A, &B, &w, &rc);
    CHECK(ok, "poses and workspaces");
    if (ok) {
        pref_res rr;
        pref_reference(&rc, B.box, 0.05, &rr);
        CHECK(rr.dmin < -0.135, "reference deepest %.6g", rr.dmin);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        o.d_contact = 0.05;
        o.max_pen = 0.16889;    /* 1.2 x the placement's target overlap, as the bench */
        o.both_sides = 1;
        sh_pair_contact cs[16];
        int n = 0, bad = 0;
        CHECK(sh_pair_contacts(&A, &B, &o, 16, cs, &n, w, &st) == SH_OK, "sh_pair_contacts");
        double deepest = INFINITY;
        for (int q = 0; q < n && q < 16; q++) {
            deepest = fmin(deepest, cs[q].gap);
            double phi = pref_phi_eval(&rc, cs[q].chart_a, cs[q].ta, cs[q].pa, (double[3]){0}, NULL, NULL);
            if (!(fabs(phi - cs[q].gap) <= 1e-12) || !cs[q].converged) bad++;
        }
        CHECK(deepest <= rr.dmin + 1e-9, "%d contacts, deepest %.12g above the reference's %.12g", n, deepest, rr.dmin);
        CHECK(!bad, "%d contacts whose gap is not their point's signed distance (or unconverged)", bad);
    }
    posed_close(w, &rc);
}

int main(void)
{
    sh_init();
    rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 4242);
    const char *ids[4] = {SAMPLE_OTTAWA("20001"), SAMPLE_OTTAWA("20013"), SAMPLE_OTTAWA("20066"),
                          SAMPLE_OTTAWA("20088")};
    for (int i = 0; i < 4; i++)
        if (pref_load_grain(ids[i], 10, &G[ngrain]))
            ngrain++;
    if (ngrain < 4) {
        printf("not ok - load_grains\n");
        return 1;
    }
    RUN(test_external_box);
    RUN(test_eob);
    RUN(test_pairs_vs_bruteforce);
    RUN(test_refine_and_altproj);
    RUN(test_cached);
    RUN(test_bad_input);
    RUN(test_dense_pile_cases);
    RUN(test_block_cover);
    RUN(test_block_slab);
    RUN(test_mixed_degrees);
    RUN(test_warm_seeds);
    RUN(test_stalled_run);
    RUN(test_deep_kink);
    RUN(test_false_deep);
    RUN(test_deep_seed);
    for (int i = 0; i < ngrain; i++)
        pref_free_grain(&G[i]);
    gsl_rng_free(rng);
    CHECK_EXIT();
}
