/* Contacts between posed SH-bodies (shdda/pair.h): external boxes against
 * dense surface samples, closest points and every contact region against an
 * independent brute-force reference on random pose pairs of real grains.
 *
 * Reference (independent of lib/pair.c): phi(u) = signed distance from the
 * point X_A(u) of body A to body B's surface, computed with the point
 * projection of shdda/contact.h; its local minima over A's surface are
 * exactly the contacts (common-normal pairs; separated: minimum distance,
 * penetrating: deepest point of A in B).  Found by a dense 120 x 240 grid
 * on A plus a finite-difference Newton polish of phi (gradient analytic by
 * the envelope theorem: grad phi = n_B(foot) . dX_A/du). */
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

static gsl_rng *rng;

typedef struct grain {
    sh_shape *s;
    sh_pair_shape *ps;
    sh_proj_index *ix;
    double scale; /* unit-sphere scaling 1 / r_max */
} grain;

static int load_grain(const char *path, int Nr, grain *g)
{
    sh_status st;
    sh_anm *a = NULL;
    memset(g, 0, sizeof *g);
    if (sh_anm_read(path, Nr, &a, &st) || sh_anm_to_shape(a, &g->s, &st) ||
        sh_shape_prepare(g->s, &st)) {
        fprintf(stderr, "  cannot load %s: %s\n", path, st.msg);
        sh_anm_free(a);
        return 0;
    }
    sh_anm_free(a);
    g->ps = sh_pair_shape_alloc(g->s, &st);
    g->ix = sh_proj_index_alloc(g->s, &st);
    g->scale = 1.0 / g->s->mass.r_max;
    return g->ps && g->ix;
}

static void free_grain(grain *g)
{
    sh_pair_shape_free(g->ps);
    sh_proj_index_free(g->ix);
    sh_shape_free(g->s);
}

static void rand_quat(double q[4])
{
    double n = 0;
    do {
        n = 0;
        for (int k = 0; k < 4; k++) {
            q[k] = 2 * gsl_rng_uniform(rng) - 1;
            n += q[k] * q[k];
        }
    } while (n > 1 || n < 1e-3);
    n = sqrt(n);
    for (int k = 0; k < 4; k++)
        q[k] /= n;
}

static void rand_unit(double u[3])
{
    double z = 2 * gsl_rng_uniform(rng) - 1, p = 2 * M_PI * gsl_rng_uniform(rng), r = sqrt(1 - z * z);
    u[0] = r * cos(p);
    u[1] = r * sin(p);
    u[2] = z;
}

/* ---- reference --------------------------------------------------------*/
typedef struct refctx {
    const grain *A, *B;
    sh_pose pa, pb;
    double Ra[9], Rb[9];
    sh_eval_ws *ew;
    sh_proj_ws *pw;
    sh_proj_opts po;
} refctx;

static void world_of(const sh_pose *p, const double R[9], const sh_shape *s, const double xb[3], double xw[3])
{
    (void)R;
    sh_pose_apply(p, s, xb, xw);
}

static void body_of(const sh_pose *p, const double R[9], const sh_shape *s, const double xw[3], double xb[3])
{
    double d[3] = {xw[0] - p->pos[0], xw[1] - p->pos[1], xw[2] - p->pos[2]};
    for (int i = 0; i < 3; i++)
        xb[i] = s->mass.centroid[i] + (R[i] * d[0] + R[3 + i] * d[1] + R[6 + i] * d[2]) / p->scale;
}

/* phi at (chart, t, p) of A; a (world), foot on B (world), grad wrt (t,p). */
static double phi_eval(refctx *c, int chart, double t, double p, double a[3], double bw[3], double grad[2])
{
    sh_surf_point sp;
    sh_shape_eval(c->A->s, chart, t, p, 1, &sp, c->ew);
    world_of(&c->pa, c->Ra, c->A->s, sp.x, a);
    double xb[3];
    body_of(&c->pb, c->Rb, c->B->s, a, xb);
    sh_proj_result r;
    sh_project_point(c->B->s, c->B->ix, xb, &c->po, &r, c->pw);
    if (bw)
        world_of(&c->pb, c->Rb, c->B->s, r.foot, bw);
    if (grad) {
        double nw[3], xt[3], xp[3];
        for (int i = 0; i < 3; i++) {
            nw[i] = c->Rb[3 * i] * r.normal[0] + c->Rb[3 * i + 1] * r.normal[1] + c->Rb[3 * i + 2] * r.normal[2];
            xt[i] = c->pa.scale * (c->Ra[3 * i] * sp.xt[0] + c->Ra[3 * i + 1] * sp.xt[1] + c->Ra[3 * i + 2] * sp.xt[2]);
            xp[i] = c->pa.scale * (c->Ra[3 * i] * sp.xp[0] + c->Ra[3 * i + 1] * sp.xp[1] + c->Ra[3 * i + 2] * sp.xp[2]);
        }
        grad[0] = nw[0] * xt[0] + nw[1] * xt[1] + nw[2] * xt[2];
        grad[1] = nw[0] * xp[0] + nw[1] * xp[1] + nw[2] * xp[2];
    }
    return r.dist * c->pb.scale;
}

static void norm_chart(int *chart, double *t, double *p)
{
    if (*t < 0) { *t = -*t; *p += M_PI; }
    if (*t > M_PI) { *t = 2 * M_PI - *t; *p += M_PI; }
    *p = fmod(*p, 2 * M_PI);
    if (*p < 0) *p += 2 * M_PI;
    if (sin(*t) < 0.5) {
        double t2, p2;
        sh_chart_map(*chart, *t, *p, &t2, &p2);
        *chart ^= 1;
        *t = t2;
        *p = p2;
    }
}

/* finite-difference Newton on phi; returns phi, fills a, b */
static double phi_polish(refctx *c, double t, double p, double a[3], double b[3], double *gn)
{
    int chart = 0;
    norm_chart(&chart, &t, &p);
    double g[2], f = phi_eval(c, chart, t, p, a, b, g);
    for (int it = 0; it < 60; it++) {
        const double h = 1e-5;
        double gp[2], gm[2], H[4], aa[3];
        phi_eval(c, chart, t + h, p, aa, NULL, gp);
        phi_eval(c, chart, t - h, p, aa, NULL, gm);
        H[0] = (gp[0] - gm[0]) / (2 * h);
        H[2] = (gp[1] - gm[1]) / (2 * h);
        phi_eval(c, chart, t, p + h, aa, NULL, gp);
        phi_eval(c, chart, t, p - h, aa, NULL, gm);
        H[1] = (gp[0] - gm[0]) / (2 * h);
        H[3] = (gp[1] - gm[1]) / (2 * h);
        double h01 = 0.5 * (H[1] + H[2]), det = H[0] * H[3] - h01 * h01, d[2];
        if (H[0] > 0 && det > 0) {
            d[0] = -(H[3] * g[0] - h01 * g[1]) / det;
            d[1] = -(H[0] * g[1] - h01 * g[0]) / det;
        } else {
            double gn = hypot(g[0], g[1]) + 1e-300;
            d[0] = -0.01 * g[0] / gn;
            d[1] = -0.01 * g[1] / gn;
        }
        double sn = fmax(fabs(d[0]), fabs(d[1]));
        if (sn > 0.05) { d[0] *= 0.05 / sn; d[1] *= 0.05 / sn; sn = 0.05; }
        if (sn < 1e-12)
            break;
        double lam = 1;
        int moved = 0;
        for (int ls = 0; ls < 30; ls++) {
            double t2 = t + lam * d[0], p2 = p + lam * d[1], a2[3], b2[3], g2[2];
            int ch2 = chart;
            norm_chart(&ch2, &t2, &p2);
            double f2 = phi_eval(c, ch2, t2, p2, a2, b2, g2);
            if (f2 <= f) {
                chart = ch2; t = t2; p = p2; f = f2;
                memcpy(a, a2, 3 * sizeof(double));
                memcpy(b, b2, 3 * sizeof(double));
                g[0] = g2[0]; g[1] = g2[1];
                moved = 1;
                break;
            }
            lam *= 0.5;
        }
        if (!moved || lam * sn < 1e-12)
            break;
    }
    *gn = hypot(g[0], g[1]);
    return f;
}

#define RNT 120
#define RNP 240
#define MAXREF 32
typedef struct refres {
    int n;
    double gap[MAXREF], a[MAXREF][3], b[MAXREF][3];
    double gmin;
} refres;

/* all local minima of phi below dcut (plus the global minimum if any is
 * below dcut) */
static void reference(refctx *c, const double boxB[6], double dcut, refres *rr)
{
    static double val[RNT * RNP];
    static unsigned char in[RNT * RNP];
    rr->n = 0;
    rr->gmin = INFINITY;
    double cpos[3];
    memcpy(cpos, c->pb.pos, sizeof cpos);
    double rB = 1.05 * c->pb.scale * c->B->s->mass.r_max + dcut + 0.05;
    for (int i = 0; i < RNT; i++)
        for (int j = 0; j < RNP; j++) {
            int q = i * RNP + j;
            in[q] = 0;
            double t = (i + 0.5) * M_PI / RNT, p = 2 * M_PI * j / RNP, a[3];
            sh_surf_point sp;
            sh_shape_eval(c->A->s, 0, t, p, 0, &sp, c->ew);
            world_of(&c->pa, c->Ra, c->A->s, sp.x, a);
            int ok = 1;
            for (int k = 0; k < 3; k++)
                if (a[k] < boxB[2 * k] - dcut - 0.05 || a[k] > boxB[2 * k + 1] + dcut + 0.05)
                    ok = 0;
            double dx = a[0] - cpos[0], dy = a[1] - cpos[1], dz = a[2] - cpos[2];
            if (!ok || dx * dx + dy * dy + dz * dz > rB * rB)
                continue;
            val[q] = phi_eval(c, 0, t, p, a, NULL, NULL);
            in[q] = 1;
        }
    for (int i = 0; i < RNT; i++)
        for (int j = 0; j < RNP; j++) {
            int q = i * RNP + j;
            if (!in[q] || val[q] > dcut + 0.05)
                continue;
            int local = 1;
            for (int di = -1; di <= 1 && local; di++)
                for (int dj = -1; dj <= 1; dj++) {
                    int ii = i + di, jj = (j + dj + RNP) % RNP;
                    if ((!di && !dj) || ii < 0 || ii >= RNT) continue;
                    int u = ii * RNP + jj;
                    if (in[u] && (val[u] < val[q] || (val[u] == val[q] && u < q))) { local = 0; break; }
                }
            if (!local)
                continue;
            double a[3], b[3], gn;
            double f = phi_polish(c, (i + 0.5) * M_PI / RNT, 2 * M_PI * j / RNP, a, b, &gn);
            /* a minimum of phi where the foot on B jumps (a kink, gradient
             * not zero) is no critical point of the distance: no contact */
            if (gn > 1e-6)
                continue;
            int dup = 0;
            for (int r = 0; r < rr->n; r++) {
                double d = 0;
                for (int k = 0; k < 3; k++) d += (a[k] - rr->a[r][k]) * (a[k] - rr->a[r][k]);
                if (sqrt(d) < 1e-5) dup = 1;
            }
            if (f < rr->gmin) rr->gmin = f;
            if (dup || rr->n >= MAXREF || !(f < dcut))
                continue;
            rr->gap[rr->n] = f;
            memcpy(rr->a[rr->n], a, sizeof a);
            memcpy(rr->b[rr->n], b, sizeof b);
            rr->n++;
        }
}

/* ---- tests ---------------------------------------------------------------*/
static grain G[4];
static int ngrain = 0;

/* EB contains a dense sampling of the posed surface and is tight. */
static void test_external_box(void)
{
    sh_eval_ws *ew = sh_eval_ws_alloc(G[0].s->N);
    double worst_out = 0, worst_loose = 0;
    for (int trial = 0; trial < 12; trial++) {
        grain *g = &G[trial % ngrain];
        sh_pose p;
        sh_pose_identity(&p);
        rand_quat(p.q);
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

/* Place B along u from A so that the gap is about g (using the API only to
 * aim; the reference decides what is checked). */
static void place_pair(sh_pair_body *A, sh_pair_body *B, const grain *ga, const grain *gb,
                       double g, sh_pair_ws *w)
{
    sh_pose pa, pb;
    sh_pose_identity(&pa);
    sh_pose_identity(&pb);
    rand_quat(pa.q);
    rand_quat(pb.q);
    pa.scale = ga->scale;
    pb.scale = gb->scale;
    double u[3];
    rand_unit(u);
    sh_pair_body_set(A, ga->s, ga->ps, &pa, NULL);
    double mu[3] = {-u[0], -u[1], -u[2]}, ub[3], mub[3];
    for (int i = 0; i < 3; i++) {
        ub[i] = A->R[i] * u[0] + A->R[3 + i] * u[1] + A->R[6 + i] * u[2];
    }
    double t = pa.scale * sh_pair_support(ga->ps, ub);
    sh_pair_body_set(B, gb->s, gb->ps, &pb, NULL);
    for (int i = 0; i < 3; i++)
        mub[i] = B->R[i] * mu[0] + B->R[3 + i] * mu[1] + B->R[6 + i] * mu[2];
    t += pb.scale * sh_pair_support(gb->ps, mub) + g;
    sh_pair_opts o;
    sh_pair_opts_default(&o, 1.0);
    for (int it = 0; it < 6; it++) {
        for (int k = 0; k < 3; k++) pb.pos[k] = t * u[k];
        sh_pair_body_set(B, gb->s, gb->ps, &pb, NULL);
        sh_pair_contact c;
        int found = 0;
        sh_pair_closest(A, B, 2.0, &o, &c, &found, w, NULL);
        if (!found) { t -= 0.1; continue; }
        double un = -(u[0] * c.n[0] + u[1] * c.n[1] + u[2] * c.n[2]);
        if (un < 0.2) un = 0.2;
        double dt = (g - c.gap) / un;
        if (fabs(dt) < 1e-3 * fabs(g) + 1e-12) break;
        t += dt;
    }
}

static void test_pairs_vs_bruteforce(void)
{
    const int npairs = 100;
    sh_pair_ws *w = sh_pair_ws_alloc(G[0].s->N);
    refctx rc;
    rc.ew = sh_eval_ws_alloc(G[0].s->N);
    rc.pw = sh_proj_ws_alloc(G[0].s->N);
    sh_proj_opts_default(&rc.po);
    double emax_closest = 0, emax_contact = 0;
    int nmiss = 0, nfalse = 0, nref = 0, napi = 0, nover = 0, multi = 0, it_sum = 0, it_max = 0, nit = 0;
    for (int k = 0; k < npairs; k++) {
        const grain *ga = &G[k % ngrain], *gb = &G[(k / ngrain + k + 1) % ngrain];
        double g;
        if (k % 5 == 4)
            g = -pow(10, -4 + (log10(0.05) + 4) * gsl_rng_uniform(rng)); /* overlap to 5 % */
        else
            g = pow(10, -6 + (log10(0.3) + 6) * gsl_rng_uniform(rng));
        sh_pair_body A, B;
        place_pair(&A, &B, ga, gb, g, w);
        rc.A = ga;
        rc.B = gb;
        rc.pa = A.pose;
        rc.pb = B.pose;
        sh_quat_to_mat(rc.pa.q, rc.Ra);
        sh_quat_to_mat(rc.pb.q, rc.Rb);
        /* contact distances a simulator uses: up to 5 % of the size */
        double dcut = fmin(0.05, fmax(0.02, 1.5 * fabs(g)));
        refres rr;
        reference(&rc, B.box, fmax(dcut, 1.5 * fabs(g)), &rr);
        /* closest points */
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        sh_pair_contact c;
        int found = 0;
        sh_pair_closest(&A, &B, 0.5, &o, &c, &found, w, NULL);
        CHECK(found && isfinite(rr.gmin), "pair %d: closest not found (ref %g)", k, rr.gmin);
        if (found && isfinite(rr.gmin)) {
            double e = fabs(c.gap - rr.gmin);
            emax_closest = fmax(emax_closest, e);
            /* both are exact critical points polished to rounding: the
             * distance error is ~1e-12; 1e-9 x size is the requirement */
            CHECK(e <= 1e-9, "pair %d (target gap %g): closest gap %.15g vs reference %.15g", k, g, c.gap,
                  rr.gmin);
            CHECK((c.gap < 0) == (rr.gmin < 0), "pair %d: overlap %d vs reference %d", k, c.gap < 0, rr.gmin < 0);
            it_sum += c.iter;
            nit++;
            if (c.iter > it_max) it_max = c.iter;
        }
        /* all contacts within d_contact */
        o.d_contact = dcut;
        sh_pair_contact cs[16];
        int n = 0;
        CHECK(sh_pair_contacts(&A, &B, &o, 16, cs, &n, w, NULL) == SH_OK, "contacts status");
        if (n > 16) n = 16;
        napi += n;
        if (rr.n > 1) multi++;
        if (rr.gmin < 0) nover++;
        for (int r = 0; r < rr.n; r++) {
            if (rr.gap[r] > 0.95 * dcut)
                continue; /* beyond or at the threshold: either answer is right */
            nref++;
            int hit = -1;
            for (int q = 0; q < n; q++) {
                double d = 0;
                for (int i = 0; i < 3; i++) d += (cs[q].a[i] - rr.a[r][i]) * (cs[q].a[i] - rr.a[r][i]);
                if (sqrt(d) < 1e-5 && fabs(cs[q].gap - rr.gap[r]) < 1e-6) hit = q;
            }
            if (hit < 0) {
                nmiss++;
                fprintf(stderr, "#   pair %d: reference contact %d (gap %.3e, of %d) missed (api %d)\n", k, r,
                        rr.gap[r], rr.n, n);
            } else {
                double e = fabs(cs[hit].gap - rr.gap[r]);
                emax_contact = fmax(emax_contact, e);
                CHECK(e <= 1e-9, "pair %d: contact gap %.15g vs reference %.15g", k, cs[hit].gap, rr.gap[r]);
            }
        }
        for (int q = 0; q < n; q++) {
            /* no contact deeper than the reference's deepest, none
             * penetrating when the reference is separated */
            if (cs[q].gap < rr.gmin - 1e-9 || (rr.gmin > 0 && cs[q].gap < 0)) {
                nfalse++;
                CHECK(0, "pair %d: api contact gap %.3e below reference minimum %.3e", k, cs[q].gap, rr.gmin);
            }
            CHECK(cs[q].converged, "pair %d: unconverged contact reported", k);
        }
    }
    /* Known limitation (docs/CONTACT-PAIRS.md): a shallow secondary minimum
     * within about one vertex cell of a deeper one in a near-flat region
     * may show no discrete seed.  Bound the rate so a regression fails. */
    CHECK(nmiss <= nref / 25, "%d of %d reference contacts missed (> 4 %%)", nmiss, nref);
    printf("#   %d pairs (%d overlapping, %d with several contacts): %d reference contacts, %d api, "
           "%d missed, %d false; max |gap error| closest %.2e, contacts %.2e; closest Newton "
           "iterations mean %.1f max %d\n",
           npairs, nover, multi, nref, napi, nmiss, nfalse, emax_closest, emax_contact,
           nit ? (double)it_sum / nit : 0.0, it_max);
    sh_eval_ws_free(rc.ew);
    sh_proj_ws_free(rc.pw);
    sh_pair_ws_free(w);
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
        place_pair(&A, &B, &G[k % ngrain], &G[(k + 1) % ngrain], 0.05 + 0.02 * k, w);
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
        place_pair(&A, &B, &G[k % ngrain], &G[(k + 2) % ngrain], k % 2 ? 0.003 : -0.002, w);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        sh_pair_cache cache;
        sh_pair_cache_reset(&cache);
        double u[3], axis[3];
        rand_unit(u);
        rand_unit(axis);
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

int main(void)
{
    sh_init();
    rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 4242);
    const char *ids[4] = {SAMPLE_OTTAWA("20001"), SAMPLE_OTTAWA("20013"), SAMPLE_OTTAWA("20066"),
                          SAMPLE_OTTAWA("20088")};
    for (int i = 0; i < 4; i++)
        if (load_grain(ids[i], 10, &G[ngrain]))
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
    for (int i = 0; i < ngrain; i++)
        free_grain(&G[i]);
    gsl_rng_free(rng);
    CHECK_EXIT();
}
