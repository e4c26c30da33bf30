/* Small HDF5 helpers shared by lib/h5shape.c, lib/scene.c and lib/traj.c
 * (see lib/h5util.h). */
#include <stdio.h>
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
