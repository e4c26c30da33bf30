/* bench/pair_ref.h -- independent brute-force reference for contacts between
 * posed SH-bodies (shdda/pair.h), the random pose pairs of issue 4 and the
 * check of the library against the reference, shared by
 * tests/unit/test_pair.c (100 pairs, with CHECKs) and bench/bench_pair_check.c
 * (1000 pairs, a report).
 *
 * Reference (independent of lib/pair.c): phi(u) = signed distance from the
 * point X_A(u) of body A to body B's surface, computed with the point
 * projection of shdda/contact.h; its local minima over A's surface are
 * exactly the contacts (common-normal pairs; separated: minimum distance,
 * penetrating: deepest point of A in B).  Found by a dense 120 x 240 grid
 * on A plus a finite-difference Newton polish of phi (gradient analytic by
 * the envelope theorem: grad phi = n_B(foot) . dX_A/du).
 *
 * Pairs (pref_check): pair k takes grains k % ngrain and
 * (k / ngrain + k + 1) % ngrain; every fifth pair (k % 5 == 4) overlaps by a
 * depth log-uniform in 1e-4 .. 0.05 x size, the others have a gap
 * log-uniform in 1e-6 .. 0.3 x size (size = r_max, grains scaled to the unit
 * sphere); d_contact = min(0.05, max(0.02, 1.5 |gap|)).
 *
 * Everything here is static; nothing prints through the library.  With
 * pref_opts.verbose, each missed or false contact (and each other failure)
 * is described on stderr.  Not thread-safe (reference() keeps its grid in
 * static arrays).
 */
#ifndef SHDDA_PAIR_REF_H
#define SHDDA_PAIR_REF_H
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <gsl/gsl_rng.h>
#include "shdda.h"
#include "shdda/io.h"
#include "shdda/contact.h"
#include "shdda/pair.h"

#define PREF_FN static __attribute__((unused))

/* ---- grains and random poses ------------------------------------------*/
typedef struct pref_grain {
    sh_shape *s;
    sh_pair_shape *ps;
    sh_proj_index *ix;
    double scale; /* unit-sphere scaling 1 / r_max */
} pref_grain;

/* VCCTL anm file at degree Nr; 1 on success, 0 (message on stderr) on
 * failure (free with pref_free_grain either way). */
PREF_FN int pref_load_grain(const char *path, int Nr, pref_grain *g)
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
    if (!g->ps) {
        fprintf(stderr, "  %s: sh_pair_shape_alloc: %s\n", path, st.msg);
        return 0;
    }
    g->ix = sh_proj_index_alloc(g->s, &st);
    if (!g->ix) {
        fprintf(stderr, "  %s: sh_proj_index_alloc: %s\n", path, st.msg);
        return 0;
    }
    g->scale = 1.0 / g->s->mass.r_max;
    return 1;
}

PREF_FN void pref_free_grain(pref_grain *g)
{
    sh_pair_shape_free(g->ps);
    sh_proj_index_free(g->ix);
    sh_shape_free(g->s);
    memset(g, 0, sizeof *g);
}

PREF_FN void pref_rand_quat(gsl_rng *rng, double q[4])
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

PREF_FN void pref_rand_unit(gsl_rng *rng, double u[3])
{
    double z = 2 * gsl_rng_uniform(rng) - 1, p = 2 * M_PI * gsl_rng_uniform(rng), r = sqrt(1 - z * z);
    u[0] = r * cos(p);
    u[1] = r * sin(p);
    u[2] = z;
}

/* Place B along a random direction u from A so that the gap is about g
 * (using the API only to aim; the reference decides what is checked). */
PREF_FN void pref_place_pair(gsl_rng *rng, sh_pair_body *A, sh_pair_body *B, const pref_grain *ga,
                             const pref_grain *gb, double g, sh_pair_ws *w)
{
    sh_pose pa, pb;
    sh_pose_identity(&pa);
    sh_pose_identity(&pb);
    pref_rand_quat(rng, pa.q);
    pref_rand_quat(rng, pb.q);
    pa.scale = ga->scale;
    pb.scale = gb->scale;
    double u[3];
    pref_rand_unit(rng, u);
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

/* ---- reference --------------------------------------------------------*/
typedef struct pref_ctx {
    const pref_grain *A, *B;
    sh_pose pa, pb;
    double Ra[9], Rb[9];
    sh_eval_ws *ew;
    sh_proj_ws *pw;
    sh_proj_opts po;
} pref_ctx;

/* the reference context's two grains and their poses (rotations from the
 * quaternions) */
PREF_FN void pref_ctx_pose(pref_ctx *c, const pref_grain *ga, const pref_grain *gb, const sh_pose *pa,
                           const sh_pose *pb)
{
    c->A = ga;
    c->B = gb;
    c->pa = *pa;
    c->pb = *pb;
    sh_quat_to_mat(c->pa.q, c->Ra);
    sh_quat_to_mat(c->pb.q, c->Rb);
}

PREF_FN void pref_world_of(const sh_pose *p, const double R[9], const sh_shape *s, const double xb[3], double xw[3])
{
    (void)R;
    sh_pose_apply(p, s, xb, xw);
}

PREF_FN void pref_body_of(const sh_pose *p, const double R[9], const sh_shape *s, const double xw[3], double xb[3])
{
    double d[3] = {xw[0] - p->pos[0], xw[1] - p->pos[1], xw[2] - p->pos[2]};
    for (int i = 0; i < 3; i++)
        xb[i] = s->mass.centroid[i] + (R[i] * d[0] + R[3 + i] * d[1] + R[6 + i] * d[2]) / p->scale;
}

/* phi at (chart, t, p) of A; a (world), foot on B (world), grad wrt (t,p). */
PREF_FN double pref_phi_eval(pref_ctx *c, int chart, double t, double p, double a[3], double bw[3], double grad[2])
{
    sh_surf_point sp;
    sh_shape_eval(c->A->s, chart, t, p, 1, &sp, c->ew);
    pref_world_of(&c->pa, c->Ra, c->A->s, sp.x, a);
    double xb[3];
    pref_body_of(&c->pb, c->Rb, c->B->s, a, xb);
    sh_proj_result r;
    sh_project_point(c->B->s, c->B->ix, xb, &c->po, &r, c->pw);
    if (bw)
        pref_world_of(&c->pb, c->Rb, c->B->s, r.foot, bw);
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

PREF_FN void pref_norm_chart(int *chart, double *t, double *p)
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
PREF_FN double pref_phi_polish(pref_ctx *c, double t, double p, double a[3], double b[3], double *gn)
{
    int chart = 0;
    pref_norm_chart(&chart, &t, &p);
    double g[2], f = pref_phi_eval(c, chart, t, p, a, b, g);
    for (int it = 0; it < 60; it++) {
        const double h = 1e-5;
        double gp[2], gm[2], H[4], aa[3];
        pref_phi_eval(c, chart, t + h, p, aa, NULL, gp);
        pref_phi_eval(c, chart, t - h, p, aa, NULL, gm);
        H[0] = (gp[0] - gm[0]) / (2 * h);
        H[2] = (gp[1] - gm[1]) / (2 * h);
        pref_phi_eval(c, chart, t, p + h, aa, NULL, gp);
        pref_phi_eval(c, chart, t, p - h, aa, NULL, gm);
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
            pref_norm_chart(&ch2, &t2, &p2);
            double f2 = pref_phi_eval(c, ch2, t2, p2, a2, b2, g2);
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

/* Brute-force minimum of phi near (t, p): a pattern search on a 15 x 15
 * grid of exact signed distances over a window of half-width hw (0.06 rad
 * at first) centred at the best point so far: re-centred without shrinking
 * while a grid point beats the centre, halved when none does, until 1e-12
 * rad (at most 400 rounds).  Needs no gradient, so it also converges to a
 * kink (a minimum where A's point lies on B's medial axis: phi = max of two
 * smooth branches, V-shaped across the kink curve, whose descent-based
 * polish stalls); re-centring lets it follow the kink's narrow valley,
 * which a window that shrinks every round cannot (measured: 4.3e-10 and
 * 1e-6 short of the api's verified kink points), though a pattern search
 * can also stall on a nonsmooth function.  ~10,000-80,000 projections.
 * Returns phi, fills A's point a. */
/* One round of pref_phi_zoom: the 15 x 15 window of half-width hw about
 * (*t, *p) (centre excluded); the best point below *f becomes the centre
 * (*f, a updated).  Returns 1 if one was. */
PREF_FN int pref_zoom_round(pref_ctx *c, int chart, double hw, double *t, double *p, double *f, double a[3])
{
    double bt = *t, bp = *p;
    int moved = 0;
    for (int i = -7; i <= 7; i++)
        for (int j = -7; j <= 7; j++) {
            double t2 = *t + hw * i / 7, p2 = *p + hw * j / 7, a2[3];
            if ((!i && !j) || !(t2 > 0 && t2 < M_PI)) continue;
            double f2 = pref_phi_eval(c, chart, t2, p2, a2, NULL, NULL);
            if (f2 < *f) {
                *f = f2;
                bt = t2;
                bp = p2;
                moved = 1;
                memcpy(a, a2, 3 * sizeof(double));
            }
        }
    *t = bt;
    *p = bp;
    return moved;
}

PREF_FN double pref_phi_zoom(pref_ctx *c, double t, double p, double a[3])
{
    int chart = 0;
    pref_norm_chart(&chart, &t, &p);
    double f = pref_phi_eval(c, chart, t, p, a, NULL, NULL), hw = 0.06, t0 = t, p0 = p;
    for (int round = 0; round < 400 && hw > 1e-12; round++)
        if (!pref_zoom_round(c, chart, hw, &t, &p, &f, a))
            hw *= 0.5;
    /* and a window shrunk by 0.75 every round from the start: it can stall
     * elsewhere on the valley; both are upper bounds, the lower is kept */
    double a0[3], f0 = pref_phi_eval(c, chart, t0, p0, a0, NULL, NULL);
    for (hw = 0.06; hw > 1e-12; hw *= 0.75)
        pref_zoom_round(c, chart, hw, &t0, &p0, &f0, a0);
    if (f0 < f) {
        f = f0;
        memcpy(a, a0, sizeof a0);
    }
    return f;
}

#define PREF_RNT 120
#define PREF_RNP 240
#define PREF_MAXREF 32
typedef struct pref_res {
    int n;
    double gap[PREF_MAXREF], a[PREF_MAXREF][3], b[PREF_MAXREF][3];
    double gmin;  /* smallest critical value of phi (a smooth contact) */
    double dmin;  /* smallest phi found at all: the grid minimum polished by
                     descent, kinks included (where A's point lies on B's
                     medial axis, equidistant to two feet, the deepest point
                     of a deep overlap is no critical point); phi of an actual
                     surface point, so an upper bound of the true minimum */
    double da[3]; /* A's point of dmin (world) */
} pref_res;

/* all local minima of phi below dcut (plus the global minimum if any is
 * below dcut) */
PREF_FN void pref_reference(pref_ctx *c, const double boxB[6], double dcut, pref_res *rr)
{
    static double val[PREF_RNT * PREF_RNP];
    static unsigned char in[PREF_RNT * PREF_RNP];
    rr->n = 0;
    rr->gmin = INFINITY;
    rr->dmin = INFINITY;
    int qmin = -1;
    double cpos[3];
    memcpy(cpos, c->pb.pos, sizeof cpos);
    double rB = 1.05 * c->pb.scale * c->B->s->mass.r_max + dcut + 0.05;
    for (int i = 0; i < PREF_RNT; i++)
        for (int j = 0; j < PREF_RNP; j++) {
            int q = i * PREF_RNP + j;
            in[q] = 0;
            double t = (i + 0.5) * M_PI / PREF_RNT, p = 2 * M_PI * j / PREF_RNP, a[3];
            sh_surf_point sp;
            sh_shape_eval(c->A->s, 0, t, p, 0, &sp, c->ew);
            pref_world_of(&c->pa, c->Ra, c->A->s, sp.x, a);
            int ok = 1;
            for (int k = 0; k < 3; k++)
                if (a[k] < boxB[2 * k] - dcut - 0.05 || a[k] > boxB[2 * k + 1] + dcut + 0.05)
                    ok = 0;
            double dx = a[0] - cpos[0], dy = a[1] - cpos[1], dz = a[2] - cpos[2];
            if (!ok || dx * dx + dy * dy + dz * dz > rB * rB)
                continue;
            val[q] = pref_phi_eval(c, 0, t, p, a, NULL, NULL);
            in[q] = 1;
            if (qmin < 0 || val[q] < val[qmin]) qmin = q;
        }
    if (qmin >= 0) {
        double a[3], b[3], gn;
        rr->dmin = pref_phi_polish(c, (qmin / PREF_RNP + 0.5) * M_PI / PREF_RNT, 2 * M_PI * (qmin % PREF_RNP) / PREF_RNP,
                                   a, b, &gn);
        if (!(rr->dmin <= val[qmin])) rr->dmin = val[qmin];
        memcpy(rr->da, a, sizeof a);
        /* a penetration whose deepest point is no critical point: a kink */
        if (rr->dmin < 0 && gn > 1e-6) {
            double f = pref_phi_zoom(c, (qmin / PREF_RNP + 0.5) * M_PI / PREF_RNT, 2 * M_PI * (qmin % PREF_RNP) / PREF_RNP, a);
            if (f < rr->dmin) {
                rr->dmin = f;
                memcpy(rr->da, a, sizeof a);
            }
        }
    }
    for (int i = 0; i < PREF_RNT; i++)
        for (int j = 0; j < PREF_RNP; j++) {
            int q = i * PREF_RNP + j;
            if (!in[q] || val[q] > dcut + 0.05)
                continue;
            int local = 1;
            for (int di = -1; di <= 1 && local; di++)
                for (int dj = -1; dj <= 1; dj++) {
                    int ii = i + di, jj = (j + dj + PREF_RNP) % PREF_RNP;
                    if ((!di && !dj) || ii < 0 || ii >= PREF_RNT) continue;
                    int u = ii * PREF_RNP + jj;
                    if (in[u] && (val[u] < val[q] || (val[u] == val[q] && u < q))) { local = 0; break; }
                }
            if (!local)
                continue;
            double a[3], b[3], gn;
            double f = pref_phi_polish(c, (i + 0.5) * M_PI / PREF_RNT, 2 * M_PI * j / PREF_RNP, a, b, &gn);
            /* a minimum of phi where the foot on B jumps (a kink, gradient
             * not zero) is no critical point of the distance: no smooth
             * contact; inside B it may be the deepest point (zoomed, below,
             * unless it is the grid minimum, zoomed already) */
            if (gn > 1e-6) {
                if (f < 0 && q != qmin && f < rr->dmin + 0.01) {
                    double az[3], fz = pref_phi_zoom(c, (i + 0.5) * M_PI / PREF_RNT, 2 * M_PI * j / PREF_RNP, az);
                    if (fz < rr->dmin) {
                        rr->dmin = fz;
                        memcpy(rr->da, az, sizeof az);
                    }
                }
                continue;
            }
            int dup = 0;
            for (int r = 0; r < rr->n; r++) {
                double d = 0;
                for (int k = 0; k < 3; k++) d += (a[k] - rr->a[r][k]) * (a[k] - rr->a[r][k]);
                if (sqrt(d) < 1e-5) dup = 1;
            }
            if (f < rr->gmin) rr->gmin = f;
            if (f < rr->dmin) { rr->dmin = f; memcpy(rr->da, a, sizeof a); }
            if (dup || rr->n >= PREF_MAXREF || !(f < dcut))
                continue;
            rr->gap[rr->n] = f;
            memcpy(rr->a[rr->n], a, sizeof a);
            memcpy(rr->b[rr->n], b, sizeof b);
            rr->n++;
        }
}

/* ---- the check: library against the reference on random pose pairs ----*/

/* Gap classes of a pair, by its target gap g (the pose's drawn gap, not
 * each contact's own gap): separated 1e-6..1e-4, 1e-4..1e-2, 1e-2..0.3 x
 * size, and overlapping (g < 0, depth 1e-4..0.05). */
#define PREF_NCLASS 4
static double pref_d2(const double *x, const double *y)
{
    return (x[0] - y[0]) * (x[0] - y[0]) + (x[1] - y[1]) * (x[1] - y[1]) + (x[2] - y[2]) * (x[2] - y[2]);
}

static const char *const pref_class_name[PREF_NCLASS] __attribute__((unused)) = {
    "1e-6 .. 1e-4", "1e-4 .. 1e-2", "1e-2 .. 0.3", "overlap 1e-4 .. 0.05"};

PREF_FN int pref_class_of(double g)
{
    return g < 0 ? 3 : g < 1e-4 ? 0 : g < 1e-2 ? 1 : 2;
}

typedef struct pref_opts {
    int verbose;    /* 1: describe each missed or false contact, and each other
                       failure, on stderr */
    double gap_tol; /* gap errors above this (x size) are counted in
                       n_closest_tol / n_contact_tol (and described if verbose) */
    int both_sides; /* sh_pair_opts.both_sides for the sh_pair_contacts call
                       (the placement and sh_pair_closest use the defaults) */
    double max_overlap; /* overlapping pairs' target depth: 1e-4 .. this (x size;
                           the 0.05 by default) */
} pref_opts;

PREF_FN void pref_opts_default(pref_opts *o)
{
    o->verbose = 0;
    o->gap_tol = 1e-9;
    o->both_sides = 0;
    o->max_overlap = 0.05;
}

typedef struct pref_class_stats {
    int pairs, nref, napi, nmiss, nfalse;
    double emax_closest, emax_contact; /* NaN if any error was NaN */
} pref_class_stats;

typedef struct pref_stats {
    int pairs;        /* pose pairs run */
    int nover;        /* pairs whose reference minimum (dmin) is an overlap */
    int nover_miss;   /* overlapping pairs (dmin < -1e-9) without a penetrating api
                         contact: an overlap the simulator would not see */
    int nkink;        /* overlapping pairs whose deepest point is a kink (dmin below
                         every smooth critical value by > 1e-9) */
    double emax_depth; /* overlapping pairs: max (deepest api gap - dmin, 0) (x size):
                          how much shallower than the reference the api's deepest is */
    int multi;        /* pairs with several reference contacts (below 1.5 |g| or d_contact) */
    int nref;         /* reference contacts checked (gap <= 0.95 d_contact) */
    int napi;         /* contacts returned by sh_pair_contacts (at most 16 per pair) */
    int nmiss;        /* checked reference contacts without an api contact (a within
                         1e-5, gap within 1e-6) */
    int nfalse;       /* api contacts deeper than their point's exact signed distance
                         to B (by > 1e-9), or penetrating when the reference is
                         separated */
    int nref_short;   /* api contacts (and closest results), not false, below the
                         reference's deepest by > 1e-9: where the reference missed
                         the deepest point */
    int nunconv;      /* api contacts reported with converged == 0 */
    int nsign;        /* closest: overlap sign differs from the reference's */
    int nclosest_lost; /* closest: not found by the api, or no reference minimum */
    int nstatus;      /* sh_pair_contacts calls not returning SH_OK */
    int nclosest_tol, ncontact_tol; /* gap errors above opts.gap_tol */
    double emax_closest, emax_contact; /* max |gap error| (x size); NaN if any was NaN */
    int nit, it_max;  /* closest: Newton iterations */
    long it_sum;
    double it_mean;
    double t_place, t_ref, t_closest, t_contacts; /* wall-clock seconds */
    pref_class_stats cls[PREF_NCLASS];
} pref_stats;

PREF_FN double pref_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* max that keeps a NaN */
PREF_FN double pref_fmax_nan(double m, double e)
{
    return (isnan(m) || isnan(e)) ? NAN : fmax(m, e);
}

/* Run npairs random pose pairs of the ngrain grains G (draws from rng in
 * the order: target gap, then pref_place_pair's poses and direction), each
 * against the reference.  Returns 0, or -1 if a workspace cannot be
 * allocated.  Gaps and errors are in units of the size (unit-sphere
 * scaling). */
PREF_FN int pref_check(const pref_grain *G, int ngrain, int npairs, gsl_rng *rng, const pref_opts *opt,
                       pref_stats *st)
{
    memset(st, 0, sizeof *st);
    int N = 0;
    for (int i = 0; i < ngrain; i++)
        if (G[i].s->N > N) N = G[i].s->N;
    sh_pair_ws *w = sh_pair_ws_alloc(N);
    pref_ctx rc;
    rc.ew = sh_eval_ws_alloc(N);
    rc.pw = sh_proj_ws_alloc(N);
    if (!w || !rc.ew || !rc.pw || ngrain < 1) {
        sh_eval_ws_free(rc.ew);
        sh_proj_ws_free(rc.pw);
        sh_pair_ws_free(w);
        return -1;
    }
    sh_proj_opts_default(&rc.po);
    const int verbose = opt->verbose;
    const double tol = opt->gap_tol;
    for (int k = 0; k < npairs; k++) {
        const pref_grain *ga = &G[k % ngrain], *gb = &G[(k / ngrain + k + 1) % ngrain];
        double g;
        if (k % 5 == 4)
            g = -pow(10, -4 + (log10(opt->max_overlap) + 4) * gsl_rng_uniform(rng)); /* overlap to 5 % */
        else
            g = pow(10, -6 + (log10(0.3) + 6) * gsl_rng_uniform(rng));
        pref_class_stats *cl = &st->cls[pref_class_of(g)];
        cl->pairs++;
        st->pairs++;
        sh_pair_body A, B;
        double t0 = pref_now();
        pref_place_pair(rng, &A, &B, ga, gb, g, w);
        double t1 = pref_now();
        st->t_place += t1 - t0;
        pref_ctx_pose(&rc, ga, gb, &A.pose, &B.pose);
        /* contact distances a simulator uses: up to 5 % of the size */
        double dcut = fmin(0.05, fmax(0.02, 1.5 * fabs(g)));
        pref_res rr;
        pref_reference(&rc, B.box, fmax(dcut, 1.5 * fabs(g)), &rr);
        double t2 = pref_now();
        st->t_ref += t2 - t1;
        /* closest points */
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        sh_pair_contact c;
        int found = 0;
        sh_pair_closest(&A, &B, 0.5, &o, &c, &found, w, NULL);
        double t3 = pref_now();
        st->t_closest += t3 - t2;
        if (!(found && isfinite(rr.dmin))) {
            st->nclosest_lost++;
            if (verbose)
                fprintf(stderr, "#   pair %d (target gap %.3e): closest not found (api found %d, ref %g)\n", k, g,
                        found, rr.dmin);
        } else {
            /* deeper than the reference's deepest and verified (its gap is
             * its point's exact signed distance): the reference grid missed
             * the deepest point, no error of the api */
            double e = fabs(c.gap - rr.dmin);
            if (c.gap < rr.dmin - tol &&
                fabs(pref_phi_eval(&rc, c.chart_a, c.ta, c.pa, (double[3]){0}, NULL, NULL) - c.gap) <= tol) {
                e = 0;
                st->nref_short++;
                if (verbose)
                    fprintf(stderr, "#   pair %d: closest gap %.12e (verified) below the reference minimum %.12e\n", k,
                            c.gap, rr.dmin);
            }
            st->emax_closest = pref_fmax_nan(st->emax_closest, e);
            cl->emax_closest = pref_fmax_nan(cl->emax_closest, e);
            if (!(e <= tol)) {
                st->nclosest_tol++;
                if (verbose)
                    fprintf(stderr, "#   pair %d (target gap %g): closest gap %.15g vs reference %.15g\n", k, g,
                            c.gap, rr.dmin);
            }
            if ((c.gap < 0) != (rr.dmin < 0)) {
                st->nsign++;
                if (verbose)
                    fprintf(stderr, "#   pair %d: overlap %d vs reference %d\n", k, c.gap < 0, rr.dmin < 0);
            }
            st->it_sum += c.iter;
            st->nit++;
            if (c.iter > st->it_max) st->it_max = c.iter;
        }
        /* all contacts within d_contact */
        o.d_contact = dcut;
        o.both_sides = opt->both_sides;
        /* the search depth covers the target overlap (a caller sets max_pen
         * to the depths its scene can reach; the default is 0.05 size) */
        if (g < 0) o.max_pen = fmax(o.max_pen, 1.2 * fabs(g));
        sh_pair_contact cs[16];
        int n = 0;
        double t4 = pref_now();
        if (sh_pair_contacts(&A, &B, &o, 16, cs, &n, w, NULL) != SH_OK) {
            st->nstatus++;
            if (verbose)
                fprintf(stderr, "#   pair %d: sh_pair_contacts status not SH_OK\n", k);
        }
        st->t_contacts += pref_now() - t4;
        if (n > 16) n = 16;
        st->napi += n;
        cl->napi += n;
        if (rr.n > 1) st->multi++;
        if (rr.dmin < 0) st->nover++;
        if (rr.dmin < -1e-9) {
            double dapi = INFINITY;
            for (int q = 0; q < n; q++)
                if (cs[q].gap < dapi) dapi = cs[q].gap;
            if (rr.dmin < rr.gmin - 1e-9) st->nkink++;
            if (!(dapi < 0)) {
                st->nover_miss++;
                if (verbose)
                    fprintf(stderr, "#   pair %d: overlap %.3e (smooth minimum %.3e) not reported (api %d, deepest %.3e)\n",
                            k, rr.dmin, rr.gmin, n, dapi);
            } else {
                /* the api's deepest may lie below the reference's (an upper
                 * bound; checked for falsity below), not above it */
                double e = dapi > rr.dmin ? dapi - rr.dmin : 0.0;
                st->emax_depth = pref_fmax_nan(st->emax_depth, e);
                if (verbose && !(e <= tol))
                    fprintf(stderr, "#   pair %d: deepest api gap %.15g above the reference's %.15g\n", k, dapi, rr.dmin);
            }
        }
        for (int r = 0; r < rr.n; r++) {
            if (rr.gap[r] > 0.95 * dcut)
                continue; /* beyond or at the threshold: either answer is right */
            st->nref++;
            cl->nref++;
            int hit = -1;
            for (int q = 0; q < n; q++) {
                double d = 0;
                for (int i = 0; i < 3; i++) d += (cs[q].a[i] - rr.a[r][i]) * (cs[q].a[i] - rr.a[r][i]);
                if (sqrt(d) < 1e-5 && fabs(cs[q].gap - rr.gap[r]) < 1e-6) hit = q;
            }
            if (hit < 0) {
                st->nmiss++;
                cl->nmiss++;
                if (verbose)
                    fprintf(stderr,
                            "#   pair %d: reference contact %d (gap %.3e, of %d) missed (api %d; target gap %.3e)\n",
                            k, r, rr.gap[r], rr.n, n, g);
                if (verbose) {
                    /* where it lies: distances (A's points) to the other
                     * reference contacts and to the api's contacts */
                    for (int q = 0; q < rr.n; q++)
                        if (q != r)
                            fprintf(stderr, "#     reference contact %d: gap %.3e at %.3e\n", q, rr.gap[q],
                                    sqrt(pref_d2(rr.a[q], rr.a[r])));
                    for (int q = 0; q < n; q++)
                        fprintf(stderr, "#     api contact %d: gap %.3e at %.3e\n", q, cs[q].gap,
                                sqrt(pref_d2(cs[q].a, rr.a[r])));
                }
            } else {
                double e = fabs(cs[hit].gap - rr.gap[r]);
                st->emax_contact = pref_fmax_nan(st->emax_contact, e);
                cl->emax_contact = pref_fmax_nan(cl->emax_contact, e);
                if (!(e <= tol)) {
                    st->ncontact_tol++;
                    if (verbose)
                        fprintf(stderr, "#   pair %d: contact gap %.15g vs reference %.15g\n", k, cs[hit].gap,
                                rr.gap[r]);
                }
            }
        }
        for (int q = 0; q < n; q++) {
            /* false: a contact deeper than its point a lies in B (the exact
             * signed distance of a, one global projection: a penetration's
             * depth is a's distance to B's surface), or penetrating when
             * the reference is separated; a verified contact below the
             * reference's deepest shows the reference's grid missed it */
            double pa = pref_phi_eval(&rc, cs[q].chart_a, cs[q].ta, cs[q].pa, (double[3]){0}, NULL, NULL);
            if (cs[q].gap < pa - 1e-9 || (rr.dmin > 0 && cs[q].gap < 0)) {
                st->nfalse++;
                cl->nfalse++;
                if (verbose)
                    fprintf(stderr, "#   pair %d: api contact gap %.9e, its point's signed distance %.9e (reference "
                            "minimum %.9e)\n", k, cs[q].gap, pa, rr.dmin);
            } else if (cs[q].gap < rr.dmin - 1e-9) {
                st->nref_short++;
                if (verbose)
                    fprintf(stderr, "#   pair %d: api contact gap %.9e (verified) below the reference minimum %.9e\n",
                            k, cs[q].gap, rr.dmin);
            }
            if (!cs[q].converged) {
                st->nunconv++;
                if (verbose)
                    fprintf(stderr, "#   pair %d: unconverged contact reported\n", k);
            }
        }
    }
    st->it_mean = st->nit ? (double)st->it_sum / st->nit : 0.0;
    sh_eval_ws_free(rc.ew);
    sh_proj_ws_free(rc.pw);
    sh_pair_ws_free(w);
    return 0;
}

#endif
