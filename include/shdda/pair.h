/* shdda/pair.h -- contacts between posed SH-bodies and between an SH-body and
 * a wall (paper Sec. 4.2 and Eq. 53 ff.).  Formulation: docs/CONTACT-PAIRS.md.
 *
 * Frames and units.  Everything in this header is in WORLD coordinates and
 * world length units (a body's world surface is x_w = pos + scale R (x_b - c),
 * shdda/shape.h), except the surface parameters (theta, phi) of a chart
 * (0 or 1, shdda/shape.h), which are in radians.
 *
 * Contact convention (paper Sec. 3.2, SPEC 2.3).  A contact between body A
 * (the body with the smaller index, "body i") and body B ("body j") -- or
 * between body A and a wall (the wall plays B) -- is reported as
 *     a[3]   point on the surface of A,  b[3]  point on the surface of B,
 *     n[3]   unit normal POINTING INTO BODY A, i.e. from B towards A:
 *            n = normalize(n_B(b) - n_A(a)) with n_A, n_B the outward
 *            normals; at a converged contact n_B(b) = -n_A(a) = n, and for a
 *            separated pair n = (a - b) / |a - b|,
 *     gap    signed normal gap (a - b) . n: > 0 separated (= |ab|), < 0 the
 *            bodies overlap (penetration depth -gap along n),
 *     mid    contact point (a + b) / 2.
 * Both the separated and the penetrating contact are solutions of the same
 * "common normal" equations: the stationary points of
 *     f(uA, uB) = 1/2 |S_A(uA) - S_B(uB)|^2,   uA = (thetaA, phiA), ...
 * with n_A(a) antiparallel to n_B(b).  Separated: a local minimum of f
 * (Newton with a positive-definiteness check, Levenberg shift otherwise).
 * Penetrating: a saddle of f (Newton on grad f = 0 with a |grad f| merit),
 * started at the deepest candidate vertex.
 *
 * Usage per simulation step: sh_pair_shape_alloc once per shape (read-only
 * afterwards, shareable between threads); sh_pair_body_set once per body and
 * step (pose, rotation matrix, external box EB); sh_pair_eob for the broad
 * phase; sh_pair_contacts (or sh_pair_refine from the last step's contact)
 * for the narrow phase, with one sh_pair_ws per thread.  No call allocates
 * except the _alloc functions.
 */
#ifndef SHDDA_PAIR_H
#define SHDDA_PAIR_H

#include <stddef.h>
#include "shdda/status.h"
#include "shdda/shape.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SH_PAIR_GRID 65     /* the paper's 65 x 65 vertex grid (sh_shape_grid) */

/* ---- per-shape data (body frame, read-only after alloc) -----------------
 * Holds the 65 x 65 grid vertices and outward normals, blocks of vertices
 * with bounding spheres (the candidate search), the covering radius (every surface point lies within
 * `cover` of a grid vertex: the bound on the between-vertex bulge), a coarse
 * 16 x 17 vertex subset with its own covering radius, and a cube map of the
 * support function h(d) = max_x d.(x - c) used for the external boxes. */
typedef struct sh_pair_shape sh_pair_shape;
sh_pair_shape *sh_pair_shape_alloc(const sh_shape *s, sh_status *st);
void sh_pair_shape_free(sh_pair_shape *ps);    /* NULL is safe */
/* Covering radius of the 65 x 65 grid, body length units. */
double sh_pair_shape_cover(const sh_pair_shape *ps);
/* Upper bound of the support function h(d) = max over the surface of
 * d.(x - centroid), d a body-frame unit vector (conservative: see
 * docs/CONTACT-PAIRS.md; over-estimates by <= about 0.3 % of r_max). */
double sh_pair_support(const sh_pair_shape *ps, const double d[3]);

/* ---- a posed body ------------------------------------------------------*/
typedef struct sh_pair_body {
    const sh_shape *shape;
    const sh_pair_shape *ps;
    sh_pose pose;
    double R[9];        /* rotation body -> world, row-major */
    double box[6];      /* external box EB: xmin xmax ymin ymax zmin zmax */
    double radius;      /* scale * max |x - centroid| bound (bounding sphere
                           about pose.pos) */
} sh_pair_body;

/* Fill b for shape s (prepared) with per-shape data ps at pose p: rotation
 * matrix, EB (conservative, from the support cube map: O(1), about 0.1 us),
 * bounding sphere.  SH_EINVAL for a non-finite pose or scale <= 0. */
int sh_pair_body_set(sh_pair_body *b, const sh_shape *s,
                     const sh_pair_shape *ps, const sh_pose *p, sh_status *st);

/* External overlap box (paper Sec. 4.2): the intersection of the two EBs,
 * each grown by `grow` (world length, >= 0; pass d_contact).  Returns 1 and
 * fills eob[6] if it exists (all three lengths > 0), 0 otherwise. */
int sh_pair_eob(const sh_pair_body *A, const sh_pair_body *B, double grow,
                double eob[6]);

/* ---- options and results ------------------------------------------------*/
enum {
    SH_PAIR_NEWTON = 0,     /* default: 4-parameter Newton */
    SH_PAIR_ALTPROJ = 1     /* paper: alternating point->surface projections
                               (Hu-Wallner inner iteration, paper tolerances) */
};

typedef struct sh_pair_opts {
    double d_contact;   /* report contacts with gap < d_contact (world L) */
    double d_overlap;   /* paper's d_overlap: |ab| < d_overlap counts as
                           touching/overlap (world L) */
    double max_pen;     /* deepest penetration searched for (world L); seeds
                           are vertices within d_contact + max_pen + bulge */
    double tol;         /* Newton: stop when the parameter step (rad) is
                           below tol (then the error is ~ tol^2) */
    int max_iter;       /* Newton iteration cap (per contact) */
    int method;         /* SH_PAIR_NEWTON or SH_PAIR_ALTPROJ (closest only) */
    int both_sides;     /* 1: also seed from B's vertices (finds minima that
                           share one point of A; costs about 2x) */
    /* Warm seeds (optional): the surface parameters of this pair's contacts
     * at an earlier call (a simulator's previous step).  After the vertex
     * search, each warm seed whose points (at the current poses) do not lie
     * in the cell of a contact just found starts Newton there: a contact the
     * vertex search lost since (a narrow basin) is found again.  They only
     * add contacts (each checked as the vertex seeds' are); NULL / 0: none. */
    const struct sh_pair_warm *warm;
    int nwarm;
} sh_pair_opts;

/* A warm seed: A's (theta, phi) in chart chart_a and B's in chart_b, as in
 * sh_pair_contact (radians; chart 1 is the rotated chart of SPEC Sec. 3). */
typedef struct sh_pair_warm {
    int chart_a, chart_b;
    double ta, pa, tb, pb;
} sh_pair_warm;

/* Defaults for bodies of world size `size` (e.g. the larger scale*r_max):
 * d_contact = 0.01 size, d_overlap = 1e-9 size, max_pen = 0.05 size,
 * tol = 1e-9, max_iter = 40, method NEWTON, both_sides 0, no warm seeds. */
void sh_pair_opts_default(sh_pair_opts *o, double size);

typedef struct sh_pair_contact {
    double a[3], b[3];  /* world points on A and on B (wall) */
    double n[3];        /* unit normal into A, from B towards A */
    double gap;         /* signed gap (a - b).n, < 0 overlap */
    double mid[3];      /* (a + b) / 2 */
    double ta, pa;      /* A's (theta, phi) in chart chart_a */
    double tb, pb;      /* B's (theta, phi) in chart chart_b (walls: the
                           wall point's in-plane coordinates) */
    int chart_a, chart_b;
    int feature;        /* walls: 0 face, 1 + k edge k, -1 - k vertex k;
                           pairs: 0 a common-normal pair; 1 a kink: the
                           deepest point a of A inside B lies on B's medial
                           axis, equidistant to two feet of B, and is
                           reported once per foot (b that foot, n B's
                           outward normal there, gap = -depth) */
    int iter;           /* solver iterations (alternating projections:
                           outer iterations) */
    int converged;      /* 1 if the stop rule was met and the pair passed the
                           second-order check (a contact, not a saddle) */
    double grad;        /* certificate, 0 at an exact contact: pairs: the
                           tangential residual max(|(a-b) x n_A(a)|,
                           |(a-b) x n_B(b)|) (world L); walls: |n x n_A(a)|
                           (dimensionless sine of the normal mismatch) */
} sh_pair_contact;

/* Per-thread workspace for shapes of degree <= N. */
typedef struct sh_pair_ws sh_pair_ws;
sh_pair_ws *sh_pair_ws_alloc(int N);
void sh_pair_ws_free(sh_pair_ws *w);   /* NULL is safe */
/* The last sh_pair_contacts call with w: Newton runs started from warm
 * seeds, and the contacts (gap < d_contact) they found that the vertex
 * search had not. */
void sh_pair_ws_warm_stats(const sh_pair_ws *w, int *runs, int *found);

/* All contacts of A and B with gap < o->d_contact: every local minimum of
 * the distance (and every penetrating common-normal pair, and every deep
 * penetration's deepest point where it lies on B's medial axis: feature 1,
 * two contacts) is its own contact, de-duplicated.  Writes at most max_contacts (smallest gaps first)
 * to out, the number found (may exceed max_contacts) to *n.  No contact
 * (n = 0) when the EOB grown by d_contact does not exist.
 * Returns SH_OK, SH_EUSAGE for bad arguments/options. */
int sh_pair_contacts(const sh_pair_body *A, const sh_pair_body *B,
                     const sh_pair_opts *o, int max_contacts,
                     sh_pair_contact *out, int *n, sh_pair_ws *w,
                     sh_status *st);

/* Global closest points of A and B if their distance is below d_max (world
 * L); for overlapping bodies the deepest penetrating contact.  *found = 0
 * (out untouched) when nothing is within d_max.  o->method chooses Newton
 * or the paper's alternating projections; both start at the closest vertex
 * pair found within the EOB (coarse subset + discrete descent on the
 * 65 x 65 grid). */
int sh_pair_closest(const sh_pair_body *A, const sh_pair_body *B,
                    double d_max, const sh_pair_opts *o, sh_pair_contact *out,
                    int *found, sh_pair_ws *w, sh_status *st);

/* Warm start: Newton from c's (ta, pa, chart_a, tb, pb, chart_b) (e.g. last
 * step's contact) at the current poses; c is updated in place.  Returns
 * SH_OK; check c->converged (and c->gap). */
int sh_pair_refine(const sh_pair_body *A, const sh_pair_body *B,
                   const sh_pair_opts *o, sh_pair_contact *c, sh_pair_ws *w);

/* ---- warm-started contacts for a simulator (additive) -------------------
 * One sh_pair_cache per candidate pair, kept by the caller between steps
 * (zero it, or sh_pair_cache_reset, before the first call or when the pair
 * is new).  sh_pair_contacts_cached returns the same contacts as
 * sh_pair_contacts (same out/n semantics, same o) but:
 *   - when the cache is empty or B has moved relative to A (in A's body
 *     frame: translation + B->radius x |Delta R|_F, world length) by more
 *     than `margin` since the cache's full search, it runs the full search
 *     with d_contact + 2 margin and stores every contact found, the
 *     relative pose and the margin;
 *   - otherwise it refines each stored contact by Newton from its stored
 *     parameters at the current poses (a few us each), drops duplicates,
 *     updates the stored contacts, and reports those with gap < d_contact.
 *     If any stored contact fails to converge or stops being a contact
 *     (second-order check), it falls back to the full search.
 * Guarantee: a local minimum of the distance that is below d_contact now
 * was below d_contact + 2 margin at the full search (distances change by
 * at most the relative motion), so it was stored -- unless a minimum was
 * born in between (a near-flat region changing its shape of contact),
 * which only the next full search sees.  Choose margin ~ the motion of a
 * few steps (e.g. 0.1-0.25 d_contact); margin <= 0 always runs the full
 * search.  *nfull (may be NULL) is set to 1 if the full search ran. */
#define SH_PAIR_CACHE_MAX 16
typedef struct sh_pair_cache {
    int valid, n;
    double margin;
    double Rrel[9], trel[3];    /* B relative to A at the full search */
    sh_pair_contact c[SH_PAIR_CACHE_MAX];
} sh_pair_cache;
void sh_pair_cache_reset(sh_pair_cache *c);
int sh_pair_contacts_cached(const sh_pair_body *A, const sh_pair_body *B,
                            const sh_pair_opts *o, double margin,
                            sh_pair_cache *cache, int max_contacts,
                            sh_pair_contact *out, int *n, int *nfull,
                            sh_pair_ws *w, sh_status *st);

/* ---- walls --------------------------------------------------------------
 * A wall is a plane (point p, unit normal n pointing to the side where the
 * grains are) or a planar convex polygon (triangle, box face, the
 * hourglass's trapezoids) whose normal follows the vertex order by the
 * right-hand rule.  A polygon wall is one-sided: a grain point below the
 * plane whose projection falls inside the polygon penetrates it (signed
 * gap < 0); near the rim the distance is to the edges/vertices. */
#define SH_WALL_MAXV 16
enum { SH_WALL_PLANE = 0, SH_WALL_POLYGON = 1 };

typedef struct sh_wall {
    int kind;
    double p[3], n[3];          /* plane point, unit normal (free side) */
    int nv;                     /* polygon vertices (3..SH_WALL_MAXV) */
    double v[SH_WALL_MAXV][3];  /* world vertices, convex, planar */
    /* derived (filled by the constructors) */
    double e1[3], e2[3];        /* in-plane orthonormal axes, e1 x e2 = n */
    double v2[SH_WALL_MAXV][2]; /* vertices in (e1, e2) coordinates about p */
    double box[6];              /* polygon AABB (plane: infinite) */
} sh_wall;

/* Plane through p with normal n (normalised here). SH_EINVAL if |n| = 0. */
int sh_wall_plane(sh_wall *w, const double p[3], const double n[3],
                  sh_status *st);
/* Convex planar polygon of nv vertices v[3*k..3*k+2] (nv = 3: triangle).
 * SH_EINVAL if degenerate, non-planar (rel 1e-9) or not convex. */
int sh_wall_polygon(sh_wall *w, int nv, const double *v, sh_status *st);

/* All contacts of body A with the wall with gap < o->d_contact: every local
 * minimum over A's surface of the signed distance to the wall (a grain
 * resting on a plane gets every support point), de-duplicated, smallest gap
 * first.  In each contact, a is on the grain, b on the wall, n points into
 * the grain (face contacts: n = wall normal).  Same out/n semantics as
 * sh_pair_contacts. */
int sh_wall_contacts(const sh_pair_body *A, const sh_wall *wall,
                     const sh_pair_opts *o, int max_contacts,
                     sh_pair_contact *out, int *n, sh_pair_ws *w,
                     sh_status *st);

/* Signed distance of a world point to the wall (plane: n.(x - p);
 * polygon: signed height if the projection is inside, else the distance to
 * the rim) and the closest wall point q; *feature as in sh_pair_contact. */
double sh_wall_distance(const sh_wall *wall, const double x[3], double q[3],
                        int *feature);

#ifdef __cplusplus
}
#endif
#endif
