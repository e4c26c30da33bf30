/* shdda/io.h -- reading and writing shapes: VCCTL anm files and the shdda
 * HDF5 shape file (format version 1, docs/FORMATS.md).
 *
 * VCCTL anm (*-anm-*.dat): lines "n m Re(a_nm) Im(a_nm)" of complex
 * orthonormal SH coefficients of the radius r(theta, phi) (Condon-Shortley
 * phase; = scipy.special.sph_harm(m, n, phi, theta)), any line order, an
 * optional leading line holding the degree.  Lengths in file units.
 *
 * Conversion: r(theta,phi) u(theta,phi), u the unit direction, is an exact
 * degree-(N+1) expansion of x, y, z in the paper's real SH (shdda/basis.h);
 * sh_anm_to_shape computes it exactly (quadrature projection of a
 * band-limited product).
 */
#ifndef SHDDA_IO_H
#define SHDDA_IO_H
#include <stdio.h>
#include "shdda/shape.h"
#ifdef __cplusplus
extern "C" {
#endif

/* Radial expansion: real coefficients of r in the paper's real SH,
 * rc[SH_IDX(n,m)], n <= N.  From complex a_nm: rc(n,0) = Re a_n0,
 * rc(n,m) = 2 Re a_nm, rc(n,-m) = -2 Im a_nm  (m > 0). */
typedef struct sh_anm {
    int N;              /* degree held (after truncation) */
    int file_degree;    /* largest degree present in the file */
    double *re, *im;    /* complex a_nm, flat index SH_IDX(n,m), n <= N */
    int sym_warnings;   /* pairs violating a_{n,-m} = (-1)^m conj(a_nm) */
    double sym_maxdev;  /* largest such deviation (absolute) */
    char *source;       /* path read from (malloc'ed, freed by sh_anm_free);
                           NULL if built in memory */
} sh_anm;

/* A zeroed degree-N set (N in 0..SH_NMAX), for callers that build one;
 * NULL on bad N or no memory. */
sh_anm *sh_anm_alloc(int N);

/* Read an anm file.  N_trunc < 0 keeps the file's degree; otherwise
 * truncates to N_trunc (SH_ERANGE if larger than the file's degree).
 * Errors name the line number: malformed line, NaN/Inf, n/m out of range,
 * duplicate (n,m), missing coefficient, m=0 with non-zero imaginary part is
 * tolerated and counted as a symmetry warning. */
int sh_anm_read(const char *path, int N_trunc, sh_anm **out, sh_status *st);
void sh_anm_free(sh_anm *a);    /* NULL is safe */
/* Write in VCCTL's layout ("%4d%4d%20.10f%20.10f", n ascending, m
 * descending, no header line). */
int sh_anm_write(const char *path, const sh_anm *a, sh_status *st);

/* Real radial coefficients rc[(N+1)^2] of r (see sh_anm above). */
void sh_anm_radial_real(const sh_anm *a, double *rc);

/* Exact conversion to a degree N+1 shape (coef filled, not prepared). */
int sh_anm_to_shape(const sh_anm *a, sh_shape **out, sh_status *st);

/* ---- HDF5 shape file ----------------------------------------------------
 * One file holds one or more shapes.  Writing goes to a temporary file in
 * the same directory and is renamed into place only on success. */
typedef struct sh_provenance {
    const char *command_line;   /* the creating command, may be NULL */
    const char *inputs;         /* input file names, may be NULL */
    const char *history;        /* history of the inputs (lines kept before
                                   the new one), may be NULL */
} sh_provenance;

int sh_h5_write_shapes(const char *path, sh_shape *const *shapes, int n,
                       const sh_provenance *prov, sh_status *st);
/* Read all shapes (each prepared).  *shapes is malloc'ed; free with
 * sh_h5_free_shapes. */
int sh_h5_read_shapes(const char *path, sh_shape ***shapes, int *n,
                      sh_status *st);
void sh_h5_free_shapes(sh_shape **shapes, int n);
/* The root "history" attribute of an shdda HDF5 file (malloc'ed, "" if
 * absent), to pass on as sh_provenance.history. */
int sh_h5_read_history(const char *path, char **history, sh_status *st);
/* Kind of an shdda HDF5 file: "shape", "scene", "trajectory" (from its
 * "format" attribute) into kind[kind_len]. */
int sh_h5_file_kind(const char *path, char *kind, size_t kind_len,
                    sh_status *st);

#ifdef __cplusplus
}
#endif
#endif
