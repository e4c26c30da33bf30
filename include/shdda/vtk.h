/* shdda/vtk.h -- VTK XML writers for ParaView: PolyData (.vtp, ASCII) and
 * the time-series collection (.pvd).
 *
 * The .vtp files are VTK XML "PolyData" version 1.0, ASCII, with
 * header_type UInt64: Points (Float64, 3 components), optional vertex cells
 * (one per point, for point clouds such as contacts), polygon cells given by
 * VTK's offsets/connectivity pair, and named point and cell data arrays.
 * Cell data hold one tuple per cell, vertex cells first, then polygons (VTK's
 * order).  Floating-point values are written with 10 significant digits
 * (relative rounding error <= 5e-10: ample for viewing, a third of the
 * size of exact 17-digit output); .pvd times with 12.
 *
 * Both writers write a temporary file in the same directory and rename it
 * into place on success; they validate their input (finite points and
 * float data, indices in range, monotone offsets, non-empty XML-safe names)
 * and leave nothing behind on failure.  Units are the caller's (shdda: m,
 * m/s, N, s).
 */
#ifndef SHDDA_VTK_H
#define SHDDA_VTK_H

#include <stddef.h>
#include <stdint.h>
#include "shdda/status.h"

#ifdef __cplusplus
extern "C" {
#endif

enum sh_vtk_type { SH_VTK_FLOAT64 = 0, SH_VTK_INT32 = 1 };

/* A named data array: n_tuples x ncomp values, row-major, of type
 * double (SH_VTK_FLOAT64) or int32_t (SH_VTK_INT32). */
typedef struct sh_vtk_array {
    const char *name;       /* non-empty; characters < > & " are refused */
    int type;               /* enum sh_vtk_type */
    int ncomp;              /* components per tuple, 1..16 */
    const void *data;
} sh_vtk_array;

typedef struct sh_vtk_polydata {
    size_t n_points;
    const double *points;       /* 3 * n_points (may be NULL when 0) */
    int verts;                  /* 1: one vertex cell per point */
    size_t n_polys;
    const int64_t *offsets;     /* n_polys: end of polygon i in conn (VTK) */
    const int64_t *conn;        /* offsets[n_polys - 1] point indices */
    int n_point_data;
    const sh_vtk_array *point_data; /* n_points tuples each */
    int n_cell_data;
    const sh_vtk_array *cell_data;  /* (verts ? n_points : 0) + n_polys
                                       tuples each */
} sh_vtk_polydata;

int sh_vtk_write_polydata(const char *path, const sh_vtk_polydata *p,
                          sh_status *st);

/* One data set of a .pvd collection: file (relative to the .pvd) at time
 * `time` (s), block `part` (0, 1, ...) named `name` (may be NULL). */
typedef struct sh_vtk_pvd_entry {
    double time;
    int part;
    const char *name;
    const char *file;
} sh_vtk_pvd_entry;

int sh_vtk_write_pvd(const char *path, size_t n, const sh_vtk_pvd_entry *e,
                     sh_status *st);

#ifdef __cplusplus
}
#endif
#endif
