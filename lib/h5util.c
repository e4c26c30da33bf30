/* Small HDF5 helpers shared by lib/h5shape.c, lib/scene.c, lib/traj.c and
 * lib/dda_io.c (contract in lib/h5util.h). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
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

/* ---- files and provenance ------------------------------------------------*/

int h5u_has_signature(const char *path)
{
    static const unsigned char sig[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a,
                                         '\n'};
    FILE *f = fopen(path, "rb");
    if (!f)
        return 0;
    int found = 0;
    for (long off = 0; off <= (1L << 30) && !found; off = off ? 2 * off : 512) {
        unsigned char b[8];
        if (fseek(f, off, SEEK_SET) != 0 || fread(b, 1, 8, f) != 8)
            break;
        found = memcmp(b, sig, 8) == 0;
    }
    fclose(f);
    return found;
}

void h5u_dir_of(const char *path, char *dir, size_t len)
{
    const char *sl = strrchr(path, '/');
    if (!sl)
        snprintf(dir, len, ".");
    else if (sl == path)
        snprintf(dir, len, "/");
    else
        snprintf(dir, len, "%.*s", (int)(sl - path), path);
}

void h5u_iso_date(char *buf, size_t len)
{
    time_t t = time(NULL);
    const char *sde = getenv("SOURCE_DATE_EPOCH"); /* reproducible files */
    if (sde && *sde) {
        char *end;
        long long v = strtoll(sde, &end, 10);
        if (*end == '\0' && v >= 0)
            t = (time_t)v;
    }
    struct tm tm;
    if (gmtime_r(&t, &tm) && strftime(buf, len, "%Y-%m-%dT%H:%M:%SZ", &tm) > 0)
        return;
    snprintf(buf, len, "unknown date");
}

char *h5u_make_history(const char *history, const char *command_line)
{
    char date[64];
    h5u_iso_date(date, sizeof date);
    const char *old = history ? history : "";
    const char *cmd = command_line;
    size_t lo = strlen(old);
    while (lo > 0 && old[lo - 1] == '\n')
        lo--;
    char fallback[64];
    if (!cmd) {
        snprintf(fallback, sizeof fallback, "shdda %s (library call)",
                 sh_version());
        cmd = fallback;
    }
    size_t len = lo + strlen(date) + strlen(cmd) + 8;
    char *h = malloc(len);
    if (!h)
        return NULL;
    snprintf(h, len, "%.*s%s%s: %s", (int)lo, old, lo ? "\n" : "", date, cmd);
    return h;
}

/* ---- dataset writers ------------------------------------------------------*/

int h5u_write_dset(hid_t loc, const char *name, int rank, const hsize_t *dims,
                   hid_t ftype, hid_t mtype, const void *data)
{
    hid_t sp = -1, pl = -1, d = -1;
    int ok = 0;
    sp = rank == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(rank, dims, NULL);
    if (sp >= 0 && (pl = H5Pcreate(H5P_DATASET_CREATE)) >= 0 &&
        H5Pset_obj_track_times(pl, 0) >= 0 &&
        (d = H5Dcreate2(loc, name, ftype, sp, H5P_DEFAULT, pl, H5P_DEFAULT)) >=
            0 &&
        H5Dwrite(d, mtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) >= 0)
        ok = 1;
    h5u_close_id(&d, H5Dclose);
    h5u_close_id(&pl, H5Pclose);
    h5u_close_id(&sp, H5Sclose);
    return ok ? 0 : -1;
}

int h5u_write_dbl_dset(hid_t loc, const char *name, int rank,
                       const hsize_t *dims, const double *data)
{
    return h5u_write_dset(loc, name, rank, dims, H5T_IEEE_F64LE,
                          H5T_NATIVE_DOUBLE, data);
}

/* ---- attribute writers ----------------------------------------------------*/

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

/* n values of memory type mtype as file type ftype: scalar if n == 0, else
 * 1-D of n. */
static int write_num_attr(hid_t obj, const char *name, hid_t ftype,
                          hid_t mtype, int n, const void *v)
{
    hid_t sp = -1, a = -1;
    int ok = 0;
    hsize_t dim = (hsize_t)n;
    sp = n == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &dim, NULL);
    if (sp >= 0 &&
        (a = H5Acreate2(obj, name, ftype, sp, H5P_DEFAULT, H5P_DEFAULT)) >= 0 &&
        H5Awrite(a, mtype, v) >= 0)
        ok = 1;
    h5u_close_id(&a, H5Aclose);
    h5u_close_id(&sp, H5Sclose);
    return ok ? 0 : -1;
}

int h5u_write_int_attr(hid_t obj, const char *name, int val)
{
    return write_num_attr(obj, name, H5T_STD_I32LE, H5T_NATIVE_INT, 0, &val);
}

int h5u_write_int64_attr(hid_t obj, const char *name, long long val)
{
    return write_num_attr(obj, name, H5T_STD_I64LE, H5T_NATIVE_LLONG, 0, &val);
}

int h5u_write_dbl_attr(hid_t obj, const char *name, int n, const double *v)
{
    return write_num_attr(obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, n, v);
}

/* ---- attribute readers ----------------------------------------------------*/

static void attr_close(hid_t *a, hid_t *t, hid_t *sp)
{
    h5u_close_id(sp, H5Sclose);
    h5u_close_id(t, H5Tclose);
    h5u_close_id(a, H5Aclose);
}

/* Open attribute `name` of obj with its type and dataspace: 1 open (close
 * with attr_close), 0 absent, -1 error (st set; nothing left open). */
static int attr_open(hid_t obj, const char *name, hid_t *a, hid_t *t,
                     hid_t *sp, sh_status *st)
{
    *a = *t = *sp = -1;
    htri_t ex = H5Aexists(obj, name);
    if (ex < 0) {
        sh_status_set(st, SH_EFORMAT, "cannot query attribute '%s'", name);
        return -1;
    }
    if (ex == 0)
        return 0;
    if ((*a = H5Aopen(obj, name, H5P_DEFAULT)) < 0 ||
        (*t = H5Aget_type(*a)) < 0 || (*sp = H5Aget_space(*a)) < 0) {
        sh_status_set(st, SH_EFORMAT, "cannot open attribute '%s'", name);
        attr_close(a, t, sp);
        return -1;
    }
    return 1;
}

int h5u_read_str_attr(hid_t obj, const char *name, char **out, sh_status *st)
{
    *out = NULL;
    hid_t a, t, sp, mt = -1;
    int rc = attr_open(obj, name, &a, &t, &sp, st);
    if (rc <= 0)
        return rc;
    rc = -1;
    if (H5Tget_class(t) != H5T_STRING) {
        sh_status_set(st, SH_EFORMAT, "attribute '%s' is not a string", name);
        goto done;
    }
    if (H5Sget_simple_extent_npoints(sp) != 1) {
        sh_status_set(st, SH_EFORMAT, "attribute '%s' is not a single string",
                      name);
        goto done;
    }
    htri_t var = H5Tis_variable_str(t);
    if (var > 0) {
        char *p = NULL;
        if ((mt = H5Tcopy(H5T_C_S1)) < 0 || H5Tset_size(mt, H5T_VARIABLE) < 0 ||
            H5Tset_cset(mt, H5Tget_cset(t)) < 0 ||
            H5Aread(a, mt, &p) < 0) {
            sh_status_set(st, SH_EFORMAT, "cannot read attribute '%s'", name);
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
            sh_status_set(st, SH_EFORMAT, "cannot read attribute '%s'", name);
            goto done;
        }
        *out = buf;
    } else {
        sh_status_set(st, SH_EFORMAT, "cannot read attribute '%s'", name);
        goto done;
    }
    if (!*out) {
        sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    rc = 1;
done:
    h5u_close_id(&mt, H5Tclose);
    attr_close(&a, &t, &sp);
    return rc;
}

/* count values of an integer (or, unless want_int, float) attribute as
 * memory type mtype into v.  single: the count message is "is not a single
 * integer" (count 1) rather than "has N values, expected count". */
static int read_num_attr(hid_t obj, const char *name, hid_t mtype, int count,
                         int want_int, int single, void *v, sh_status *st)
{
    hid_t a, t, sp;
    int rc = attr_open(obj, name, &a, &t, &sp, st);
    if (rc <= 0)
        return rc;
    rc = -1;
    H5T_class_t cl = H5Tget_class(t);
    hssize_t np = H5Sget_simple_extent_npoints(sp);
    if (cl != H5T_INTEGER && (want_int || cl != H5T_FLOAT))
        sh_status_set(st, SH_EFORMAT, "attribute '%s' is not %s", name,
                      want_int ? "an integer" : "a number");
    else if (np != count && single)
        sh_status_set(st, SH_EFORMAT, "attribute '%s' is not a single integer",
                      name);
    else if (np != count)
        sh_status_set(st, SH_EFORMAT,
                      "attribute '%s' has %lld values, expected %d", name,
                      (long long)np, count);
    else if (H5Aread(a, mtype, v) < 0)
        sh_status_set(st, SH_EFORMAT, "cannot read attribute '%s'", name);
    else
        rc = 1;
    attr_close(&a, &t, &sp);
    return rc;
}

int h5u_read_int_attr(hid_t obj, const char *name, long long *v,
                      sh_status *st)
{
    return read_num_attr(obj, name, H5T_NATIVE_LLONG, 1, 1, 1, v, st);
}

int h5u_read_num_attr(hid_t obj, const char *name, int count, double *v,
                      int want_int, sh_status *st)
{
    return read_num_attr(obj, name, H5T_NATIVE_DOUBLE, count, want_int, 0, v,
                         st);
}
