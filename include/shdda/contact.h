/* shdda/contact.h -- closest point on an SH-body surface (paper Sec. 4.1).
 *
 * All points, feet and normals are in the shape's *body frame* (the frame of
 * its coefficients, before any sh_pose), lengths in the shape's length unit,
 * angles in radians.  (theta, phi) are the parameters of chart `chart`
 * (0: the coefficients' own chart, 1: the rotated chart of shdda/shape.h;
 * convert with sh_chart_map).
 *
 * Methods:
 *   SH_PROJ_NEWTON     (default) Newton on f(theta,phi) = |x(theta,phi)-p|^2/2
 *                      with a trust region and a positive-definiteness check
 *                      (gradient/Cauchy step otherwise), chart switching near
 *                      the chart poles, started from the nearest grid vertex
 *                      found through a spatial index (no brute-force scan),
 *                      then the basin check (opts.basin_check): restarts from
 *                      every cell whose sampled lower bound could hold a
 *                      closer point (docs/CONTACT.md).
 *   SH_PROJ_FIRST      paper Eq. 43-45, first-order geometric iteration.
 *   SH_PROJ_HUWALLNER  paper Eq. 46-50, second-order (Hu & Wallner 2005).
 * The two paper methods start at the nearest vertex of the 65 x 65 grid
 * (theta_i = (i + 1/2) pi / 65, phi_j = 2 pi j / 65, as sh_shape_grid), are
 * kept in the vertex's neighbourhood by the reflection rule (Eq. 51-52) and
 * stop by the increment rule (|dtheta|, |dphi| <= tol) or the angle rule.
 *
 * Signed distance: dist < 0 when p is inside the body (radial test against
 * the star-shaped surface, cross-checked with the normal at the foot).
 */
#ifndef SHDDA_CONTACT_H
#define SHDDA_CONTACT_H

#include <stddef.h>
#include "shdda/status.h"
#include "shdda/shape.h"

#ifdef __cplusplus
extern "C" {
#endif

enum {
    SH_PROJ_NEWTON = 0,     /* default */
    SH_PROJ_FIRST = 1,      /* paper Eq. 43-45 */
    SH_PROJ_HUWALLNER = 2   /* paper Eq. 46-50 */
};

enum {
    SH_PROJ_STOP_INCREMENT = 0, /* |dtheta|, |dphi| <= tol (paper) */
    SH_PROJ_STOP_ANGLE = 1      /* angle between x-p and the normal: 1-|cos| <= tol */
};

enum {
    SH_PROJ_START_INDEX = 0,    /* nearest vertex through the spatial index */
    SH_PROJ_START_SCAN = 1      /* brute-force scan of the 65 x 65 vertices */
};

#define SH_PROJ_GRID 65         /* the paper's grid: 65 x 65 vertices */

typedef struct sh_proj_opts {
    int method;     /* SH_PROJ_* (default SH_PROJ_NEWTON) */
    double tol;     /* paper methods: increment tol in rad (paper 1e-5) or
                       angle tol; Newton: stop when |grad f| <= tol * scale^2,
                       scale = shape size (r_max), i.e. a relative tol on the
                       tangential component of x - p (default 1e-12) */
    int max_iter;   /* iteration cap (default 50 paper, 30 newton) */
    int global;     /* 1: guarantee the global closest point (cell lower
                       bounds + Newton on every cell that could beat the best;
                       see docs/CONTACT.md) */
    int stop_rule;  /* SH_PROJ_STOP_* (paper methods only) */
    int start;      /* SH_PROJ_START_* */
    int sign_check; /* 1: cross-check the normal's inside/outside sign with
                       the radial test (one evaluation for radial shapes);
                       a disagreement proves the local foot is not the
                       global one and (Newton) triggers the global search */
    int multi_start;/* Newton: 1 = also start from every vertex that could lie
                       in a better basin (sampled cell radii; heuristic, slow:
                       measured 5x; --global is the rigorous mode) */
    int basin_check;/* Newton: 1 (default) = after the local run, find the
                       root cells whose sampled lower bounds are below the
                       distance found; start Newton from each that is a local
                       minimum of the bound and holds neither the start nor a
                       foot already found (sampled, not rigorous: see
                       docs/CONTACT.md "Basin check") */
    int start_patch;/* Newton with an index: 1 (default) = the first steps
                       of a run from a vertex on that vertex's degree-6
                       Taylor patch of the surface (exact Fourier-derived
                       coefficients, sampled error bound), the last ones on
                       the exact surface: the same answers for fewer full
                       evaluations (docs/CONTACT.md "Start patches");
                       0 = every step on the exact surface */
} sh_proj_opts;

/* Defaults: method NEWTON, tol 1e-12, max_iter 30, global 0, stop INCREMENT,
 * start INDEX, sign_check 1, multi_start 0, basin_check 1, start_patch 1.
 * sh_proj_opts_paper: the paper's setting for `method`: tol 1e-5 rad,
 * max_iter 50, start SCAN, sign_check 0, multi_start 0, basin_check 0,
 * start_patch 0. */
void sh_proj_opts_default(sh_proj_opts *o);
void sh_proj_opts_paper(sh_proj_opts *o, int method);

typedef struct sh_proj_result {
    double foot[3];     /* closest surface point (body frame) */
    double normal[3];   /* unit outward normal at foot */
    double dist;        /* signed distance |p - foot|, < 0 inside */
    double theta, phi;  /* foot parameters in chart `chart` */
    int chart;          /* 0 or 1 */
    int iter;           /* iterations (Newton steps, those on a start patch
                           included) of the local run that produced the
                           foot (global: total over all runs) */
    int converged;      /* 1 if the stop rule was met within max_iter */
    double grad_norm;   /* certificate: sqrt(((p-x).xt)^2/E + ((p-x).xp)^2/G)
                           i.e. the tangential part of p - foot (length unit);
                           0 at an exact critical point */
    int starts;         /* local runs made (1 + basin-check restarts) */
    int evals;          /* exact surface evaluations of all local runs
                           (start patches: fewer than iter; global mode:
                           as iter) */
} sh_proj_result;

/* Per-shape index over the body-frame 65 x 65 vertices (+ cell bounds for
 * global mode).  Built once per shape, read-only afterwards (thread-safe). */
typedef struct sh_proj_index sh_proj_index;
sh_proj_index *sh_proj_index_alloc(const sh_shape *s, sh_status *st);
void sh_proj_index_free(sh_proj_index *ix);     /* NULL is safe */

/* Nearest grid vertex to p (index i*65 + j, the order of sh_shape_grid);
 * identical to a brute-force scan (ties: lowest index).  d2 may be NULL. */
int sh_proj_nearest_vertex(const sh_proj_index *ix, const double p[3],
                           double *d2);
/* Body-frame position of vertex v (3 doubles, owned by the index). */
const double *sh_proj_vertex(const sh_proj_index *ix, int v);

/* Per-thread workspace for a shape of degree <= N. */
typedef struct sh_proj_ws sh_proj_ws;
sh_proj_ws *sh_proj_ws_alloc(int N);
void sh_proj_ws_free(sh_proj_ws *w);            /* NULL is safe */

/* Closest point of the surface to p (body frame).  ix may be NULL only for
 * start == SCAN (then the grid is evaluated on the fly: slow) -- prefer an
 * index.  Returns SH_OK (also when not converged: see r->converged),
 * SH_EINVAL for a non-finite p, SH_EUSAGE for bad options. */
int sh_project_point(const sh_shape *s, const sh_proj_index *ix,
                     const double p[3], const sh_proj_opts *o,
                     sh_proj_result *r, sh_proj_ws *w);

/* Same, warm-started at (theta, phi) of chart `chart` instead of the vertex
 * search (o->global and o->start are ignored).  The paper methods' reflection
 * rule then uses the grid cell neighbourhood around the start. */
int sh_project_point_from(const sh_shape *s, const double p[3], int chart,
                          double theta, double phi, const sh_proj_opts *o,
                          sh_proj_result *r, sh_proj_ws *w);

/* n points p[3*i..3*i+2] -> r[i], OpenMP over nthreads (<= 0: default),
 * static partition, results identical at any thread count.  Returns the
 * first error status (by point index), SH_OK otherwise. */
int sh_project_points(const sh_shape *s, const sh_proj_index *ix, size_t n,
                      const double *p, const sh_proj_opts *o,
                      sh_proj_result *r, int nthreads, sh_status *st);

/* Radial inside test for a star-shaped body: the surface radius along the
 * direction of p - c is compared with |p - c|, c = the body-frame origin when
 * the shape is radially parameterised about it (anm shapes: x = r(u) u,
 * detected by the index; exact, one evaluation), else c = the centroid (a
 * Gauss-Newton solve for the surface point on the ray).  ix may be NULL.
 * Returns -1 inside, +1 outside, 0 on the surface (within rel 1e-13). */
int sh_proj_inside_radial(const sh_shape *s, const sh_proj_index *ix,
                          const double p[3], sh_proj_ws *w);

#ifdef __cplusplus
}
#endif
#endif
