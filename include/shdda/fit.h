/* shdda/fit.h -- fitting SH-body surfaces (paper Eq. 1, 6) to real grains:
 * surface meshes, voxel images and point clouds.  Method notes: docs/FIT.md.
 *
 * Units: every length is in the input's length unit (mesh / point
 * coordinates; for voxel images the --spacing unit, index (i,j,k) maps to
 * origin + (i,j,k) * spacing).  Angles in radians.  SH convention of
 * shdda/basis.h (paper real SH, flat index k = n*n + n + m); coefficient
 * matrices are 3 x (N+1)^2 row-major as sh_shape.coef.
 *
 * Parameterisation: radial projection from the volume centroid c of the
 * input.  A surface point p gets the direction u = (p - c)/|p - c| and its
 * angles (theta, phi) of u; the fit solves x(theta_i, phi_i) = p_i in the
 * weighted least-squares sense (x, y and z share the matrix), or, for
 * SH_FIT_QUADRATURE, projects r(u) sampled on a Gauss-Legendre x trapezoid
 * grid onto the real SH of degree N-1 and converts c + r u exactly to a
 * degree-N x, y, z expansion (the method of sh_anm_to_shape).
 *
 * Star-shapedness: the fraction of rays from c that cross the input surface
 * other than exactly once ("non-star fraction").  Above opts.max_nonstar
 * (default 0.01) the fit is refused (SH_EINVAL, message names the value);
 * above 0 the diagnostics carry the value and tools warn.
 *
 * Nothing here prints; errors come back as status codes and messages.
 */
#ifndef SHDDA_FIT_H
#define SHDDA_FIT_H
#include <stddef.h>
#include <stdint.h>
#include "shdda/status.h"
#include "shdda/shape.h"
#include "shdda/io.h"
#ifdef __cplusplus
extern "C" {
#endif

/* ---- least squares core ------------------------------------------------ */
enum {
    SH_FIT_NORMAL = 0,      /* normal equations A^T W A, Cholesky (default) */
    SH_FIT_QR = 1,          /* LAPACK dgels (Householder QR) */
    SH_FIT_SVD = 2,         /* LAPACK dgelsd (SVD, divide and conquer) */
    SH_FIT_QUADRATURE = 3   /* Gauss-Legendre resampling of r(u) + projection */
};
/* "normal", "qr", "svd", "quadrature"; NULL for a bad id. */
const char *sh_fit_method_name(int method);
/* -1 for an unknown name. */
int sh_fit_method_id(const char *name);

/* Weighted least squares: coef (3 x (N+1)^2) minimising
 *   sum_i w_i |C Y(theta_i, phi_i) - p_i|^2
 *     + lambda * W/(4 pi) * sum_k [n(n+1)]^2 |C_k|^2 norm2(n,m)
 * (W = sum w_i: lambda is relative to the data term per unit solid angle,
 * the penalty is the squared surface Laplacian of x, y, z; lambda = 0: plain
 * least squares).  w may be NULL (all 1).  method: SH_FIT_NORMAL, _QR or
 * _SVD (Tikhonov with QR/SVD by stacking the penalty rows).  Needs
 * n >= (N+1)^2 samples unless lambda > 0.  rank (may be NULL) gets the
 * numerical rank for SVD, (N+1)^2 otherwise.  Returns SH_OK, SH_EINVAL
 * (too few samples, singular system, non-finite data), SH_ENOMEM. */
int sh_fit_lsq(int N, size_t n, const double *theta, const double *phi,
               const double *xyz, const double *w, int method, double lambda,
               double *coef, int *rank, sh_status *st);

/* Quadrature grid for a radial degree L: K Gauss-Legendre nodes in
 * cos(theta) (ascending) x M equispaced phi_j = 2 pi j / M.  The fit uses
 * K = 2L + 2, M = 4L + 4 (twice the exact minimum, to damp aliasing of
 * the non band-limited input). */
void sh_fit_quad_size(int L, int *K, int *M);
/* r[i*M + j] at (theta_i = acos x_i, phi_j): project onto real SH of
 * degree L, then convert c + r u exactly to a degree L+1 shape in coef
 * (3 x (L+2)^2), as sh_anm_to_shape does.  rc (may be NULL) receives the
 * (L+1)^2 radial coefficients. */
int sh_fit_quad_project(int L, int K, int M, const double *r,
                        const double c[3], double *coef, double *rc,
                        sh_status *st);

/* ---- triangle meshes ----------------------------------------------------- */
typedef struct sh_mesh {
    int nv, nt;         /* vertices, triangles */
    double *v;          /* 3 * nv coordinates */
    int *t;             /* 3 * nt vertex indices, counter-clockwise seen from
                           outside after sh_mesh_clean */
    int cap_v, cap_t;   /* allocated capacity */
} sh_mesh;
sh_mesh *sh_mesh_alloc(int nv, int nt);     /* capacity; nv = nt = 0 */
void sh_mesh_free(sh_mesh *m);              /* NULL is safe */
int sh_mesh_add_vertex(sh_mesh *m, double x, double y, double z); /* idx or -1 */
int sh_mesh_add_tri(sh_mesh *m, int a, int b, int c);           /* 0 or -1 */

/* What sh_mesh_clean did. */
typedef struct sh_mesh_report {
    int welded;             /* vertices merged (identical coordinates) */
    int degenerate;         /* triangles with a repeated vertex or zero area */
    int duplicates;         /* triangles given twice */
    int nonmanifold_edges;  /* edges shared by more than two triangles */
    int components;         /* connected pieces found */
    int removed_components; /* pieces other than the largest (dropped) */
    double removed_area;    /* their total area, L^2 */
    double removed_volume;  /* their total |enclosed volume|, L^3 */
    int holes_filled;       /* boundary loops closed by a fan */
    int hole_edges;         /* boundary edges of those loops */
    int reoriented;         /* triangles flipped for a consistent orientation */
    int inverted;           /* 1: the whole mesh was inside out (flipped) */
} sh_mesh_report;

/* Weld identical vertices, drop degenerate and duplicate triangles, orient
 * consistently and outward, keep the largest connected piece (by area),
 * fill holes (boundary loops) with a fan around their centroid.  Fails
 * (SH_EINVAL) on an empty mesh or a boundary that is not a set of simple
 * loops.  rep may be NULL. */
int sh_mesh_clean(sh_mesh *m, sh_mesh_report *rep, sh_status *st);
/* Enclosed volume (divergence theorem, signed), area, volume centroid. */
void sh_mesh_props(const sh_mesh *m, double *volume, double *area,
                   double centroid[3]);

/* Mesh files.  sh_mesh_read: native readers for STL (ASCII and binary),
 * PLY (ASCII, binary little/big endian; faces of any size, fanned), OBJ and
 * OFF; any other extension, or native = 0, goes through the meshio helper
 * (python/sh_mesh_helper.py run by `python` (NULL: /usr/bin/python3); helper
 * = its path; NULL: $SH_MESH_HELPER) which writes the "shdda-mesh 1"
 * stream of docs/FORMATS.md on a pipe. */
int sh_mesh_read(const char *path, int native, const char *python,
                 const char *helper, sh_mesh **out, sh_status *st);
/* Read the "shdda-mesh 1" intermediate stream (docs/FORMATS.md §3). */
int sh_mesh_read_stream(FILE *fp, const char *what, sh_mesh **out,
                        sh_status *st);
/* Writers (for tests and users): binary STL (float32), ASCII PLY (%.17g),
 * OBJ (%.17g); written to PATH.tmp.* and renamed. */
int sh_mesh_write_stl(const char *path, const sh_mesh *m, sh_status *st);
int sh_mesh_write_ply(const char *path, const sh_mesh *m, sh_status *st);
int sh_mesh_write_obj(const char *path, const sh_mesh *m, sh_status *st);
/* Closed triangle mesh of a prepared shape (sh_shape_mesh layout). */
int sh_mesh_from_shape(const sh_shape *s, int nt, int np, sh_mesh **out,
                       sh_status *st);

/* ---- fit options and diagnostics ------------------------------------------ */
typedef struct sh_fit_opts {
    int N;                  /* degree of x, y, z (default 15; 1..SH_NMAX) */
    int method;             /* SH_FIT_* (default SH_FIT_NORMAL) */
    double lambda;          /* Tikhonov weight (default 0) */
    double target_error;    /* > 0: smallest N in [2, nmax] whose RMS radial
                               residual / r_eq <= target_error (default 0) */
    int nmax;               /* cap for target_error (default 30) */
    int nsamples;           /* rays for the LSQ methods (default: max(4225,
                               4 (N+1)^2)), Fibonacci directions */
    double max_nonstar;     /* refuse above this non-star fraction (0.01) */
    int diag_grid;          /* fitted surface tessellation for distances:
                               diag_grid x 2*diag_grid (default 96) */
} sh_fit_opts;
void sh_fit_opts_default(sh_fit_opts *o);

/* Diagnostics of one fit; stored as /shapes/i/fit (docs/FORMATS.md §4). */
typedef struct sh_fit_diag {
    char input_kind[16];    /* "mesh", "voxels", "points", "anm" */
    char method[16];
    int degree;
    int nsamples;           /* samples (rays, grid nodes or points) */
    double lambda;
    double centre[3];       /* parameterisation centre (input centroid) */
    double r_eq;            /* (3 V_input / 4 pi)^(1/3) (points: of the fit) */
    double rms, hausdorff;  /* L: RMS over both directions of the point to
                               surface distance input <-> fit; max of both */
    double rms_rel, max_rel;/* rms / r_eq, hausdorff / r_eq */
    double residual_rel;    /* RMS radial residual at the samples / r_eq */
    double volume_input, volume_fit, volume_error;  /* error: relative */
    double area_input, area_fit, area_error;        /* error: relative */
    double nonstar;         /* fraction of rays crossing != 1 times */
    int rays;               /* rays used for nonstar */
    double fit_seconds;     /* wall time of the least-squares/projection */
    sh_mesh_report mesh;    /* mesh clean-up (mesh and voxel inputs) */
    /* voxel inputs (0 otherwise) */
    long long voxels;       /* voxels of the grain (after clean-up) */
    int specks;             /* components dropped as specks */
    long long speck_voxels;
    int voids;              /* internal voids filled */
    long long void_voxels;
    int touches_border;     /* 1: the grain reaches the image boundary */
    int split_from;         /* >0: split from a component of that many grains */
} sh_fit_diag;

/* Fit a cleaned, closed mesh (sh_mesh_clean first).  *out is a prepared
 * shape named "grain"; d (may be NULL) gets the diagnostics. */
int sh_fit_mesh(const sh_mesh *m, const sh_fit_opts *o, sh_shape **out,
                sh_fit_diag *d, sh_status *st);
/* Fit a point cloud xyz[3n] (normals nrm[3n] or NULL).  Centre: the point
 * mean, then the volume centroid of a first fit (one refinement).  Weights:
 * equal-solid-angle binning of the directions (density compensation).
 * Non-star fraction: with normals, the fraction of points whose normal
 * faces the centre (n . (p - c) <= 0); without, the fraction of direction
 * bins whose radii spread by more than 10 % of r_eq. */
int sh_fit_points(size_t n, const double *xyz, const double *nrm,
                  const sh_fit_opts *o, sh_shape **out, sh_fit_diag *d,
                  sh_status *st);
/* Read "x y z [nx ny nz]" text (blank lines and '#' comments skipped). */
int sh_points_read(const char *path, size_t *n, double **xyz, double **nrm,
                   sh_status *st);

/* Ray casting from c: for each direction u[3*i], the number of crossings
 * and the largest t with c + t u on the mesh (r[i], 0 if none). */
typedef struct sh_raycaster sh_raycaster;
sh_raycaster *sh_raycaster_alloc(const sh_mesh *m, const double c[3]);
void sh_raycaster_free(sh_raycaster *rc);
int sh_raycast(const sh_raycaster *rc, const double u[3], double *rmax);

/* ---- voxel images -------------------------------------------------------- */
typedef struct sh_volume {
    int nx, ny, nz;         /* dims, x fastest: val[(k*ny + j)*nx + i] */
    double spacing[3];      /* voxel size, L */
    double origin[3];       /* position of voxel (0,0,0)'s centre, L */
    float *val;
} sh_volume;
sh_volume *sh_volume_alloc(int nx, int ny, int nz);
void sh_volume_free(sh_volume *v);

enum { SH_VOX_U8, SH_VOX_U16, SH_VOX_I16, SH_VOX_U32, SH_VOX_I32,
       SH_VOX_F32, SH_VOX_F64 };
/* "uint8", "uint16", "int16", "uint32", "int32", "float32", "float64"; -1. */
int sh_vox_type_id(const char *name);
/* Raw volume: dims[3], type SH_VOX_*, big_endian 0/1, header bytes skipped.
 * The file size must equal header + nx ny nz * size. */
int sh_volume_read_raw(const char *path, const int dims[3], int type,
                       int big_endian, long header, sh_volume **out,
                       sh_status *st);
/* HDF5 dataset (rank 3, C order (z, y, x), any integer or float type);
 * dataset NULL: the only rank-3 dataset in the file. */
int sh_volume_read_h5(const char *path, const char *dataset,
                      sh_volume **out, sh_status *st);
/* Multi-page TIFF, 8/16/32-bit grey, strips or tiles, uncompressed, LZW,
 * Deflate or PackBits, horizontal predictor (one page per
 * z slice, all pages of one size). */
int sh_volume_read_tiff(const char *path, sh_volume **out, sh_status *st);
/* Writers used by tests: raw in the native type, and multi-page TIFF
 * (8 or 16 bit, little-endian). */
int sh_volume_write_tiff(const char *path, const sh_volume *v, int bits,
                         sh_status *st);

typedef struct sh_voxel_opts {
    double threshold;       /* inside: value >= threshold; NAN: automatic
                               (binary: > min; grey: Otsu) */
    int connectivity;       /* 6 (default), 18 or 26, foreground */
    int all;                /* 1: every grain; 0: the largest only */
    double min_fraction;    /* components below this fraction of the
                               largest are specks (default 0.01) */
    long long min_voxels;   /* and below this count (default 8) */
    int fill_voids;         /* default 1 */
    int split;              /* split touching grains (default 1) */
    double split_ratio;     /* seeds: distance > split_ratio * max (0.5) */
    double sigma;           /* Gaussian smoothing, voxels; < 0: automatic
                               (1.0 binary, 0 grey) */
    int grey_volume;        /* grey images without smoothing: 1 (default)
                               the surface level is chosen to enclose the
                               partial-volume sum of the grain's
                               neighbourhood, sum (I - bg)/(fg - bg), which
                               the scanner's blur preserves; 0: the
                               threshold itself is the level (shrunk at
                               convex parts by ~ sigma_PSF^2 H) */
} sh_voxel_opts;
void sh_voxel_opts_default(sh_voxel_opts *o);

/* Image statistics of a segmentation pass. */
typedef struct sh_voxel_report {
    double threshold;       /* the one used */
    int binary;             /* 1 if the image has at most 2 distinct values */
    double bg_level;        /* grey: median of the background voxels more */
    double fg_level;        /* than 3 voxels from the grain (mean of the
                               grain voxels more than 2 from background);
                               0 for binary images, NAN if none */
    long long foreground;   /* voxels >= threshold */
    int components;         /* foreground components */
    int specks;
    long long speck_voxels;
    int grains;             /* surfaces produced */
    int splits;             /* components split into several grains */
    int unsplittable;       /* components that look multi-grain but could
                               not be split */
} sh_voxel_report;

/* Segment the image and build one closed surface mesh per grain (marching
 * tetrahedra on the smoothed indicator or the grey values, sub-voxel,
 * watertight, manifold; coordinates in L).  meshes[i] and diags[i]
 * (voxel fields and mesh report filled) are malloc'ed arrays of *n.
 * SH_EINVAL for an empty image (the message gives the value range). */
int sh_voxel_surfaces(const sh_volume *v, const sh_voxel_opts *o,
                      sh_mesh ***meshes, sh_fit_diag **diags, int *n,
                      sh_voxel_report *rep, sh_status *st);

/* Marching tetrahedra (Kuhn 6-tetrahedron split of every cube) of the
 * level set f = iso of a nx x ny x nz field (x fastest); inside is
 * f > iso.  Vertices in index units; the field must be below iso on the
 * border for a closed surface (pad it).  Appends to m. */
int sh_marching_tets(const float *f, int nx, int ny, int nz, double iso,
                     sh_mesh *m, sh_status *st);

/* ---- output ------------------------------------------------------------ */
/* sh_h5_write_shapes plus a /shapes/i/fit group per shape whose diags[i]
 * is given (diags may be NULL; diags[i].degree < 0 skips one). */
int sh_fit_write_h5(const char *path, sh_shape *const *shapes,
                    const sh_fit_diag *diags, int n,
                    const sh_provenance *prov, sh_status *st);

/* Point to mesh distances: for q[3i], the distance to the closest point of
 * mesh m (uniform-grid index, exact). */
typedef struct sh_mesh_index sh_mesh_index;
sh_mesh_index *sh_mesh_index_alloc(const sh_mesh *m);
void sh_mesh_index_free(sh_mesh_index *ix);
double sh_mesh_distance(const sh_mesh_index *ix, const double q[3]);

#ifdef __cplusplus
}
#endif
#endif
