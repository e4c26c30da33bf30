/* Internal to lib/pair.c and lib/wall.c: per-shape contact data, workspace,
 * world-frame surface evaluation, parameter normalisation, tiny solvers. */
#ifndef SHDDA_PAIR_INTERNAL_H
#define SHDDA_PAIR_INTERNAL_H
#include <math.h>
#include <string.h>
#include "shdda/pair.h"
#include "shdda/contact.h"

#define PG SH_PAIR_GRID             /* 65 */
#define PNV (PG * PG)               /* 4225 vertices */
#define PDT (M_PI / PG)             /* delta theta */
#define PDP (2.0 * M_PI / PG)       /* delta phi */
#define CGT 16                      /* coarse rows i = 2 + 4k */
#define CGP 17                      /* coarse columns j = 4k */
#define CNV (CGT * CGP)
#define SUPK 16                     /* support cube map: SUPK x SUPK cells per face */
#define MAXSEED 48                  /* Newton starts per call (cap) */
#define MAXRES 64                   /* results kept per call (before output) */
/* vertex blocks: the 65 x 65 grid cut into 16 x 16 patches of 4 x 4
 * vertices (the last row/column of patches 5 wide), each with a bounding
 * sphere and slab; the candidate phase culls block pairs by them and scans
 * the surviving blocks' vertices (structure-of-arrays, vectorisable) */
#define NBLK 256
#define BMAXV 25

struct sh_pair_shape {
    int N;
    double c[3];            /* volume centroid (body frame) */
    double rmax;            /* bound of |x - c| over the surface */
    double cover;           /* covering radius of the 65 x 65 grid */
    double cover_c;         /* covering radius of the coarse subset */
    double *xv;             /* 3 * PNV body-frame vertices, index i*PG + j */
    double *nv;             /* 3 * PNV outward unit normals */
    double *qf;             /* 9 * PNV: dual tangent basis (2 x 3: the rows
                               of (J^T J)^-1 J^T) and L, 2M, N */
    double *tv;             /* 6 * PNV: tangents x_theta, x_phi (chart 0) */
    /* vertex blocks (body frame): centre xyz + radius, vertex ranges into
     * the block-ordered arrays bx, by, bz (positions) and bid (vertex ids) */
    double bsph[4 * NBLK];
    /* per-block slab: unit normal n (the vertex normals' mean direction)
     * and half-thickness h, |n . (x_i - centre)| <= h for the block's
     * vertices x_i: a point farther than d + h from the block's mid-plane
     * has no vertex of it within d (blocks are near-flat patches, h << r) */
    double bslab[4 * NBLK];
    double ssph[4 * 16];    /* super-blocks of 4 x 4 blocks: centre + radius */
    /* per-block covering radius: every surface point of a cell (or pole
     * cap) with a corner in the block is within bcov of a corner; scov the
     * largest of a super-block's, bcov_max the largest of all */
    double bcov[NBLK], scov[16], bcov_max;
    /* the blocks of super-block sq in its order (qbk = 0..15, block
     * (4 (sq / 4) + qbk / 4) 16 + 4 (sq % 4) + qbk % 4): centre x, y, z,
     * radius + covering radius, covering radius (one vector pass per
     * super-block in the candidate phase) */
    double sbs[16][9][16];  /* ... then the slab: nx, ny, nz, h */
    int bstart[NBLK + 1];
    double *bx, *by, *bz;
    int *bid;
    /* support cube map: 6 faces x (SUPK+1)^2 values */
    double sup[6 * (SUPK + 1) * (SUPK + 1)];
};

struct sh_pair_ws {
    int N;
    sh_eval_ws *ew;
    sh_proj_ws *pw;
    unsigned gen;
    unsigned stamp[PNV];
    double val[PNV];        /* signed vertex distance estimate */
    double gr[2 * PNV];     /* its gradient in (theta, phi) (direction only) */
    unsigned sstamp[PNV];   /* == gen: vertex is a discrete-minimum seed */
    unsigned qcand[PNV];    /* == gen: a near-local minimum (interpolant test) */
    int nb[PNV];            /* nearest vertex of the other body */
    int list[PNV], stack[PNV];
    double xw[3 * PNV];     /* world positions of listed vertices */
    /* coarse */
    double cxa[3 * CNV], cxb[3 * CNV], cval[CNV];
    /* candidate phase: Q's blocks near P, and per P block its Q blocks */
    int qblk[NBLK], qsel[NBLK];
    double qlb[NBLK];       /* side_seeds: a selected Q block's distance to
                               its slab's mid-plane less h */
    int cia[CNV], cib[CNV], cnb[CNV], cslot[CNV];
    double qsx[8 * NBLK];   /* selected Q blocks' spheres and slabs: x, y,
                               z, r, nx, ny, nz, h rows */
    long long qmk[NBLK];    /* per-vertex mask of the selected Q blocks (a
                               64-bit lane per double: the pass vectorises) */
    sh_pair_contact kink2;  /* solve_seed: the second foot of a kink contact */
    int has_kink2;
    /* solve_seed: contacts already found (sh_pair_contacts' results so far)
     * that capture a run (pair.c, captured()), the squared capture radius
     * (world), and whether the last seed's run was captured */
    const sh_pair_contact *cap;
    int ncap, was_captured;
    double cap_r2;
    int warm_runs, warm_found;  /* last sh_pair_contacts call: Newton runs
                                   from warm seeds, new contacts they found */
};

/* world-frame surface point */
typedef struct wpt {
    double x[3], xt[3], xp[3], xtt[3], xtp[3], xpp[3];
    double n[3];        /* unit outward normal */
} wpt;

static inline double v3dot(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static inline void v3cross(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}
static inline double v3norm(const double a[3]) { return sqrt(v3dot(a, a)); }
static inline double v3dist(const double a[3], const double b[3])
{
    double d[3] = {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
    return v3norm(d);
}
static inline double v3dist2(const double a[3], const double b[3])
{
    double d[3] = {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
    return v3dot(d, d);
}
static inline void matvec(const double R[9], const double x[3], double y[3])
{
    y[0] = R[0] * x[0] + R[1] * x[1] + R[2] * x[2];
    y[1] = R[3] * x[0] + R[4] * x[1] + R[5] * x[2];
    y[2] = R[6] * x[0] + R[7] * x[1] + R[8] * x[2];
}
static inline void mattvec(const double R[9], const double x[3], double y[3])
{
    y[0] = R[0] * x[0] + R[3] * x[1] + R[6] * x[2];
    y[1] = R[1] * x[0] + R[4] * x[1] + R[7] * x[2];
    y[2] = R[2] * x[0] + R[5] * x[1] + R[8] * x[2];
}
/* body-frame point -> world */
static inline void body_to_world(const sh_pair_body *b, const double xb[3], double xw[3])
{
    const double *c = b->ps->c;
    double d[3] = {xb[0] - c[0], xb[1] - c[1], xb[2] - c[2]}, r[3];
    matvec(b->R, d, r);
    for (int k = 0; k < 3; k++)
        xw[k] = b->pose.pos[k] + b->pose.scale * r[k];
}
/* world point -> body frame */
static inline void world_to_body(const sh_pair_body *b, const double xw[3], double xb[3])
{
    double d[3] = {xw[0] - b->pose.pos[0], xw[1] - b->pose.pos[1], xw[2] - b->pose.pos[2]}, r[3];
    mattvec(b->R, d, r);
    double is = 1.0 / b->pose.scale;
    for (int k = 0; k < 3; k++)
        xb[k] = b->ps->c[k] + is * r[k];
}
static inline void vertex_world(const sh_pair_body *b, int v, double xw[3])
{
    body_to_world(b, b->ps->xv + 3 * v, xw);
}

/* Evaluate body b at chart/theta/phi, world frame (order 1 or 2). */
void sh_pair_eval_world(const sh_pair_body *b, int chart, double t, double p,
                        int order, wpt *o, sh_eval_ws *ew);

/* Bring (t, p) into [0, pi] x [0, 2 pi) and switch chart when within 30
 * degrees of the chart's pole. */
void sh_pair_param_norm(int *chart, double *t, double *p);

/* (theta, phi) of grid vertex v in chart 0 */
static inline void vertex_param(int v, double *t, double *p)
{
    *t = (v / PG + 0.5) * PDT;
    *p = (v % PG) * PDP;
}

/* block of vertex v (rows and columns 60..64 are in the last patches) */
static inline int vertex_block(int v)
{
    int bi = v / PG / 4, bj = v % PG / 4;
    return (bi > 15 ? 15 : bi) * 16 + (bj > 15 ? 15 : bj);
}

/* Grid neighbour of vertex (i, j) displaced by (di, dj), across the poles
 * when needed; -1 if none. */
static inline int grid_nb(int i, int j, int di, int dj)
{
    int ii = i + di, jj = j + dj;
    if (ii < 0) {
        ii = -1 - ii;
        jj += PG / 2;
    } else if (ii >= PG) {
        ii = 2 * PG - 1 - ii;
        jj += PG / 2;
    }
    if (ii < 0 || ii >= PG)
        return -1;
    if (jj < 0 || jj >= PG) {   /* the modulo only off the grid (it was 1.8 %
                                   of the pair search's instructions) */
        jj %= PG;
        if (jj < 0)
            jj += PG;
    }
    return ii * PG + jj;
}

/* Solve the symmetric n x n (n <= 4) system (H + lam I) x = -g by Cholesky;
 * returns 0 if not positive definite. */
int sh_pair_chol_solve(int n, const double *H, double lam, const double *g,
                       double *x);
/* General n x n solve H x = -g with partial pivoting; 0 if singular. */
int sh_pair_lu_solve(int n, const double *H, const double *g, double *x);

#endif
