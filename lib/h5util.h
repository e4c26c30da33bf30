/* lib/h5util.h -- internal: the small HDF5 helpers shared by the shape,
 * scene and trajectory files (lib/h5shape.c, lib/scene.c, lib/traj.c). */
#ifndef SHDDA_H5UTIL_H
#define SHDDA_H5UTIL_H
#include <stddef.h>
#include <hdf5.h>

/* Close *id with fn if it is open; set it to -1. */
void h5u_close_id(hid_t *id, herr_t (*fn)(hid_t));
/* The innermost HDF5 error description (call right after the failing
 * call), or "unknown error". */
void h5u_reason(char *buf, size_t len);
/* Group without time stamps (files identical for identical content). */
hid_t h5u_make_group(hid_t loc, const char *name);
/* Scalar variable-length UTF-8 string attribute (replaces an existing one;
 * NULL writes ""); 0 or -1. */
int h5u_write_str_attr(hid_t obj, const char *name, const char *val);
/* String attribute (fixed or variable length, scalar or one element) into
 * a malloc'ed string: 1 read, 0 absent, -1 error (why[] filled). */
int h5u_read_str_attr(hid_t obj, const char *name, char **out, char *why,
                      size_t whylen);
#endif
