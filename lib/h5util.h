/* lib/h5util.h -- internal: the small HDF5 helpers shared by the shape,
 * scene, trajectory and checkpoint files (lib/h5shape.c, lib/scene.c,
 * lib/traj.c, lib/dda_io.c).
 *
 * Attribute helpers, one contract for all:
 *   writers create the attribute (the string writer replaces an existing
 *   one, the numeric writers fail on one) and return 0, or -1 with nothing
 *   set: the caller names what it was writing and h5u_reason() gives the
 *   HDF5 cause;
 *   readers return 1 read, 0 absent (st untouched), or -1 with st set to
 *   SH_EFORMAT (SH_ENOMEM when out of memory) and a message that names the
 *   attribute but not the file or group ("attribute 'degree' is not an
 *   integer"): the caller prefixes those.  st may be NULL.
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

/* ---- writers: 0 or -1 ---- */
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
