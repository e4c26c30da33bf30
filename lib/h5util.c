/* Small HDF5 helpers shared by lib/h5shape.c, lib/scene.c and lib/traj.c
 * (see lib/h5util.h). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "h5util.h"

void h5u_close_id(hid_t *id, herr_t (*fn)(hid_t))
{
    if (*id >= 0)
        fn(*id);
    *id = -1;
}

static herr_t walk_cb(unsigned n, const H5E_error2_t *e, void *data)
{
    if (n == 0 && e && e->desc)
        snprintf((char *)data, 200, "%s", e->desc);
    return 0;
}

void h5u_reason(char *buf, size_t len)
{
    char inner[200] = ""; /* UPWARD: entry 0 is where the error arose */
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, walk_cb, inner);
    snprintf(buf, len, "%s", inner[0] ? inner : "unknown error");
}

hid_t h5u_make_group(hid_t loc, const char *name)
{
    hid_t pl = H5Pcreate(H5P_GROUP_CREATE);
    if (pl < 0)
        return -1;
    hid_t g = -1;
    if (H5Pset_obj_track_times(pl, 0) >= 0)
        g = H5Gcreate2(loc, name, H5P_DEFAULT, pl, H5P_DEFAULT);
    H5Pclose(pl);
    return g;
}

int h5u_write_str_attr(hid_t obj, const char *name, const char *val)
{
    hid_t t = -1, sp = -1, a = -1;
    int ok = 0;
    const char *v = val ? val : "";
    if (H5Aexists(obj, name) > 0 && H5Adelete(obj, name) < 0)
        return -1;
    if ((t = H5Tcopy(H5T_C_S1)) >= 0 && H5Tset_size(t, H5T_VARIABLE) >= 0 &&
        H5Tset_cset(t, H5T_CSET_UTF8) >= 0 &&
        (sp = H5Screate(H5S_SCALAR)) >= 0 &&
        (a = H5Acreate2(obj, name, t, sp, H5P_DEFAULT, H5P_DEFAULT)) >= 0 &&
        H5Awrite(a, t, &v) >= 0)
        ok = 1;
    h5u_close_id(&a, H5Aclose);
    h5u_close_id(&sp, H5Sclose);
    h5u_close_id(&t, H5Tclose);
    return ok ? 0 : -1;
}

/* Read a string attribute (fixed or variable length, scalar or one
 * element) into a malloc'ed string.  Returns 1 if read, 0 if absent, -1 on
 * error (why[] filled). */
int h5u_read_str_attr(hid_t obj, const char *name, char **out, char *why,
                      size_t whylen)
{
    *out = NULL;
    htri_t ex = H5Aexists(obj, name);
    if (ex < 0) {
        snprintf(why, whylen, "cannot query attribute '%s'", name);
        return -1;
    }
    if (ex == 0)
        return 0;
    hid_t a = -1, t = -1, sp = -1, mt = -1;
    int rc = -1;
    if ((a = H5Aopen(obj, name, H5P_DEFAULT)) < 0 ||
        (t = H5Aget_type(a)) < 0 || (sp = H5Aget_space(a)) < 0) {
        snprintf(why, whylen, "cannot open attribute '%s'", name);
        goto done;
    }
    if (H5Tget_class(t) != H5T_STRING) {
        snprintf(why, whylen, "attribute '%s' is not a string", name);
        goto done;
    }
    if (H5Sget_simple_extent_npoints(sp) != 1) {
        snprintf(why, whylen, "attribute '%s' is not a single string", name);
        goto done;
    }
    htri_t var = H5Tis_variable_str(t);
    if (var > 0) {
        char *p = NULL;
        if ((mt = H5Tcopy(H5T_C_S1)) < 0 || H5Tset_size(mt, H5T_VARIABLE) < 0 ||
            H5Tset_cset(mt, H5Tget_cset(t)) < 0 ||
            H5Aread(a, mt, &p) < 0) {
            snprintf(why, whylen, "cannot read attribute '%s'", name);
            goto done;
        }
        *out = strdup(p ? p : "");
        if (p)
            H5free_memory(p);
    } else if (var == 0) {
        size_t sz = H5Tget_size(t);
        char *buf = calloc(sz + 1, 1);
        if (!buf || (mt = H5Tcopy(t)) < 0 || H5Aread(a, mt, buf) < 0) {
            free(buf);
            snprintf(why, whylen, "cannot read attribute '%s'", name);
            goto done;
        }
        *out = buf;
    } else {
        snprintf(why, whylen, "cannot read attribute '%s'", name);
        goto done;
    }
    if (!*out) {
        snprintf(why, whylen, "out of memory");
        goto done;
    }
    rc = 1;
done:
    h5u_close_id(&mt, H5Tclose);
    h5u_close_id(&sp, H5Sclose);
    h5u_close_id(&t, H5Tclose);
    h5u_close_id(&a, H5Aclose);
    return rc;
}
