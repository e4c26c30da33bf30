/* shdda/shape.h -- SH-body shapes: surface evaluation, second chart, pose.
 *
 * A shape is a closed surface x(theta, phi) = C Y(theta, phi) (paper Eq. 1, 6)
 * held in its own *body frame*: coef is the 3 x (N+1)^2 matrix C_SH, row-major
 * (coef[0*nc + k] = c_x,k, coef[1*nc + k] = c_y,k, coef[2*nc + k] = c_z,k),
 * flat index k = n*n + n + m, SH convention of shdda/basis.h.  Lengths are in
 * the shape's length unit (attribute length_unit, e.g. "m" or "file units").
 *
 * Chart 0 is (theta, phi) as in the coefficients.  Chart 1 is the same surface
 * re-parameterised on the unit sphere rotated by 90 degrees about +y:
 *     x_1(u) = x_0(Q u),  Q = [[0,0,1],[0,1,0],[-1,0,0]]   (u unit vector)
 * so the poles of chart 0 lie on the equator of chart 1 and vice versa.  Its
 * coefficients (coef2) are computed once per shape, exactly (the rotated
 * expansion is again of degree N).  sh_chart_map converts parameters.
 *
 * World placement (sh_pose): x_world = pos + scale * R(q) (x_body - centroid),
 * with centroid the body-frame volume centroid of the shape, so pos is the
 * world centroid.  This gives the same surface as the paper's coefficient
 * update C^{k+1} = S R C^k (Eq. 13-15) with isotropic S; sh_pose_world_coef
 * builds those paper-style coefficients.
 */
#ifndef SHDDA_SHAPE_H
#define SHDDA_SHAPE_H

#include <stddef.h>
#include "shdda/status.h"
#include "shdda/basis.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Mass properties for unit density, in the body frame.
 * moments[10]: the paper's ten volume integrals about the body-frame origin,
 *   order S, Sx, Sy, Sz, Sxx, Syy, Szz, Syz, Szx, Sxy       (L^3, L^4, L^5)
 * inertia[9]: inertia tensor about the centroid, row-major, unit density (L^5)
 * principal[3] ascending principal moments, axes[9] their unit axes as
 * columns (axes[3*i + j] = component i of axis j), right-handed. */
typedef struct sh_mass {
    double volume;          /* L^3 */
    double centroid[3];     /* L */
    double inertia[9];      /* L^5 (times density gives kg m^2) */
    double principal[3];    /* L^5, ascending */
    double axes[9];         /* columns are principal axes */
    double area;            /* L^2, surface area */
    double moments[10];     /* see above */
    double bbox[6];         /* xmin xmax ymin ymax zmin zmax of the surface, L */
    double r_min, r_max;    /* min / max distance centroid -> surface (on the
                               tessellation used for bbox), L */
    double esd;             /* equivalent-sphere diameter (6V/pi)^(1/3), L */
    double sphericity;      /* pi^(1/3) (6V)^(2/3) / area, 1 for a sphere */
} sh_mass;

/* A point of the surface with derivatives (all in the body frame). */
typedef struct sh_surf_point {
    double x[3];            /* position */
    double xt[3], xp[3];    /* d/dtheta, d/dphi */
    double xtt[3], xtp[3], xpp[3]; /* second derivatives (order 2 only) */
} sh_surf_point;

typedef struct sh_shape {
    int N;                  /* degree */
    int nc;                 /* (N+1)^2 */
    double *coef;           /* 3 x nc, chart 0 (paper C_SH) */
    double *coef2;          /* 3 x nc, chart 1 (filled by sh_shape_prepare) */
    sh_mass mass;           /* filled by sh_shape_prepare */
    int prepared;           /* 1 after a successful sh_shape_prepare */
    char name[128];         /* e.g. "Ottawa-sand-anm-20001" */
    char length_unit[32];   /* e.g. "file units", "m" */
    char *source;           /* provenance: input file(s); may be NULL */
    /* internal packed layouts for fast evaluation (one per chart) */
    double *pack[2];
} sh_shape;

/* Allocate a degree-N shape with zero coefficients; NULL on bad N/no memory. */
sh_shape *sh_shape_alloc(int N);
void sh_shape_free(sh_shape *s);            /* NULL is safe */
sh_shape *sh_shape_copy(const sh_shape *s); /* deep copy, NULL on failure */

/* Validate coefficients (finite), build the packed layouts, the second
 * chart and the exact mass properties.  Call after filling coef.  Fails with
 * SH_EINVAL on NaN/Inf, a non-positive volume (inside-out or degenerate). */
int sh_shape_prepare(sh_shape *s, sh_status *st);

/* Workspace for fast evaluation, sized for degree <= N (caller-owned;
 * one per thread). */
typedef struct sh_eval_ws sh_eval_ws;
sh_eval_ws *sh_eval_ws_alloc(int N);
void sh_eval_ws_free(sh_eval_ws *ws);       /* NULL is safe */

/* Evaluate chart `chart` (0 or 1) at (theta, phi).  order 0: x only;
 * 1: and xt, xp; 2: and xtt, xtp, xpp.  Requires a prepared shape.
 * Pole-safe, allocation-free.  The workspace's degree must be at least the
 * shape's (one workspace serves shapes of any lower degree); below it
 * every output component is NaN. */
void sh_shape_eval(const sh_shape *s, int chart, double theta, double phi,
                   int order, sh_surf_point *out, sh_eval_ws *ws);

/* Batched evaluation of n points (vectorised across points). */
void sh_shape_eval_batch(const sh_shape *s, int chart, size_t n,
                         const double *theta, const double *phi, int order,
                         sh_surf_point *out, sh_eval_ws *ws);

/* Same, from an arbitrary coefficient matrix (3 x (N+1)^2, paper layout),
 * slow reference path (no packing); used in tests and for unprepared data. */
void sh_coef_eval(int N, const double *coef, double theta, double phi,
                  int order, sh_surf_point *out, sh_basis_ws *ws);

/* Unit outward normal n = (xt x xp)/|xt x xp|; returns |xt x xp| (0 at a
 * chart pole, where n is set to zero: use the other chart there). */
double sh_surf_normal(const sh_surf_point *p, double n[3]);

/* First and second fundamental forms (paper Eq. 48):
 * E = xt.xt, F = xt.xp, G = xp.xp, L = xtt.n, M = xtp.n, N = xpp.n. */
void sh_surf_fundamental(const sh_surf_point *p, double *E, double *F,
                         double *G, double *L, double *M, double *N);

/* Map parameters between charts: (theta, phi) of chart `from` to those of
 * the other chart at the same surface point.  phi in [0, 2 pi). */
void sh_chart_map(int from, double theta, double phi, double *theta_out,
                  double *phi_out);

/* Tessellation.  The paper's quadrangular grid (nt = np = 65):
 * theta_i = (i + 1/2) pi / nt, i = 0..nt-1;  phi_j = 2 pi j / np, j = 0..np-1.
 * sh_shape_grid writes nt*np points (index i*np + j) into xyz (3 per point).
 * sh_shape_mesh writes a closed triangle mesh: the grid plus the two poles
 * (vertices nt*np = north, nt*np+1 = south), 3*(nt*np+2) doubles, and
 * 2*nt*np triangles (3 ints each, outward counter-clockwise).
 * Return SH_OK or SH_EUSAGE (nt < 2, np < 3). */
int sh_shape_grid(const sh_shape *s, int nt, int np, double *xyz,
                  sh_eval_ws *ws);
int sh_shape_mesh(const sh_shape *s, int nt, int np, double *xyz, int *tri,
                  sh_eval_ws *ws);
#define SH_MESH_NVERT(nt, np) ((nt) * (np) + 2)
#define SH_MESH_NTRI(nt, np) (2 * (nt) * (np))

/* ---- pose ---------------------------------------------------------------*/
typedef struct sh_pose {
    double pos[3];      /* world position of the centroid, L */
    double q[4];        /* unit quaternion (w, x, y, z), body -> world */
    double scale;       /* isotropic scale factor (> 0) */
} sh_pose;

void sh_pose_identity(sh_pose *p);
void sh_quat_to_mat(const double q[4], double R[9]);   /* row-major */
/* Paper's Euler matrix (Eq. 8): R = Rz(rz) Ry(ry) Rx(rx), row-major. */
void sh_euler_to_mat(double rx, double ry, double rz, double R[9]);
void sh_mat_to_quat(const double R[9], double q[4]);
/* World point of a body-frame point. */
void sh_pose_apply(const sh_pose *p, const sh_shape *s, const double xb[3],
                   double xw[3]);
/* Paper-style world coefficients (3 x nc): C_w = s R C, with the constant
 * (k = 0) terms shifted so that C_w Y = x_world.  Equals sh_pose_apply of
 * every surface point to rounding. */
void sh_pose_world_coef(const sh_pose *p, const sh_shape *s, double *coef_w);

#ifdef __cplusplus
}
#endif
#endif
