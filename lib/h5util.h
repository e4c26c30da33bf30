/* lib/h5util.h -- internal: the small HDF5 helpers shared by the shape,
 * scene, trajectory and checkpoint files (lib/h5shape.c, lib/scene.c,
 * lib/traj.c, lib/dda_io.c).
 *
 * One contract for all:
 *   writers (attributes and datasets) create the object (the string
 *   attribute writer replaces an existing one, the others fail on one) and
 *   return 0, or -1 with nothing set: the caller names what it was writing
 *   and h5u_reason() gives the HDF5 cause;
 *   readers return 1 read, 0 absent (st untouched), or -1 with st set to
 *   SH_EFORMAT (SH_ENOMEM when out of memory) and a message that names the
 *   attribute but not the file or group ("attribute 'degree' is not an
 *   integer"): the caller prefixes those.  st may be NULL;
 *   the file and provenance helpers cannot fail, except h5u_make_history,
 *   which returns NULL when out of memory (the caller reports SH_ENOMEM).
 * None of them prints or aborts. */
#ifndef SHDDA_H5UTIL_H
#define SHDDA_H5UTIL_H
#include <stddef.h>
#include <hdf5.h>
#include "shdda/status.h"

/* Close *id with fn if it is open; set it to -1. */
void h5u_close_id(hid_t *id, herr_t (*fn)(hid_t));
/* The innermost HDF5 error description (call right after the failing
 * call), or "unknown error". */
void h5u_reason(char *buf, size_t len);
/* Group without time stamps (files identical for identical content). */
hid_t h5u_make_group(hid_t loc, const char *name);

/* ---- files and provenance ---- */
/* 1 if path holds the HDF5 signature at offset 0, 512, 1024, 2048, ...
 * (up to 1 GiB), else 0 (also when it cannot be read): to tell "not an
 * HDF5 file" from "damaged HDF5 file" after H5Fopen fails. */
int h5u_has_signature(const char *path);
/* The directory of path into dir[len]: "." if path has no '/', "/" for a
 * name in the root (to say which directory a failed create needed). */
void h5u_dir_of(const char *path, char *dir, size_t len);
/* The time, UTC "YYYY-MM-DDTHH:MM:SSZ", into buf[len]: SOURCE_DATE_EPOCH
 * (whole seconds >= 0) if set, for reproducible files, else now;
 * "unknown date" if it cannot be formatted. */
void h5u_iso_date(char *buf, size_t len);
/* A "history" attribute value: history (may be NULL; trailing newlines
 * dropped) and, on a line of its own, "DATE: command_line" (DATE from
 * h5u_iso_date; command_line NULL: "shdda VERSION (library call)").
 * malloc'ed; NULL when out of memory. */
char *h5u_make_history(const char *history, const char *command_line);

/* ---- writers: 0 or -1 ---- */
/* Dataset without time stamps, of file type ftype from memory type mtype:
 * scalar if rank == 0, else of dims[0..rank-1]. */
int h5u_write_dset(hid_t loc, const char *name, int rank, const hsize_t *dims,
                   hid_t ftype, hid_t mtype, const void *data);
/* float64 (little-endian) dataset, as h5u_write_dset. */
int h5u_write_dbl_dset(hid_t loc, const char *name, int rank,
                       const hsize_t *dims, const double *data);
/* Scalar variable-length UTF-8 string attribute (replaces an existing one;
 * NULL writes ""). */
int h5u_write_str_attr(hid_t obj, const char *name, const char *val);
/* Scalar int32 (little-endian) attribute. */
int h5u_write_int_attr(hid_t obj, const char *name, int val);
/* Scalar int64 (little-endian) attribute. */
int h5u_write_int64_attr(hid_t obj, const char *name, long long val);
/* float64 (little-endian) attribute: scalar if n == 0, else 1-D of n. */
int h5u_write_dbl_attr(hid_t obj, const char *name, int n, const double *v);

/* ---- readers: 1 read, 0 absent, -1 error (st set) ---- */
/* String attribute (fixed or variable length, scalar or one element) into
 * a malloc'ed string (*out NULL unless 1). */
int h5u_read_str_attr(hid_t obj, const char *name, char **out, sh_status *st);
/* Integer attribute (any integer type, scalar or one element). */
int h5u_read_int_attr(hid_t obj, const char *name, long long *v,
                      sh_status *st);
/* Numeric attribute of exactly count values (1: scalar or one element),
 * any integer type, or also any float type unless want_int, into doubles. */
int h5u_read_num_attr(hid_t obj, const char *name, int count, double *v,
                      int want_int, sh_status *st);
#endif
