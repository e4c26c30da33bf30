/* The shdda HDF5 shape file, format version 1 (layout: docs/FORMATS.md).
 *
 * Not thread-safe: the serial HDF5 library must not be entered from two
 * threads at once. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <hdf5.h>
#include "h5util.h"
#include "shdda/io.h"
#include "shdda/shape.h"
#include "shdda/status.h"

#define FORMAT_SHAPE "shdda-shape"
#define FORMAT_VERSION 1

static const char SH_CONVENTION[] =
    "real spherical harmonics of Fan et al. (2019) Eq. 2-4: "
    "Y_n^m(theta,phi) = K_n^|m| P_n^|m|(cos theta) cos(m phi) for m >= 0, "
    "K_n^|m| P_n^|m|(cos theta) sin(|m| phi) for m < 0; "
    "K_n^m = sqrt((2n+1)/(4 pi) (n-m)!/(n+m)!); "
    "P_n^m(x) = (-1)^m (1-x^2)^(m/2) d^m/dx^m P_n(x) (Condon-Shortley phase); "
    "no sqrt(2) for m != 0 (integral of Y_n^m^2 over the sphere is 1 for "
    "m = 0, 1/2 otherwise); theta in [0,pi] polar angle from +z, phi in "
    "[0,2pi) azimuth from +x, radians; surface x_d(theta,phi) = "
    "sum_k coef[d][k] Y_k(theta,phi), d = 0,1,2 for x,y,z";
static const char COEF_ORDERING[] = "k = n*n + n + m, m = -n..n";
static const char CHART2_DESC[] =
    "chart 1: coefficients of x(Q u), u the unit vector of (theta,phi), "
    "Q = [[0,0,1],[0,1,0],[-1,0,0]] (90 degrees about +y); informational, "
    "recomputed from coef on reading";
static const char MASS_DESC[] =
    "unit density, body frame, file length unit; informational, recomputed "
    "from coef on reading";

/* ---- small helpers -------------------------------------------------------*/

/* Open an existing file read-only (or read-write), with useful messages. */
static int open_file(const char *path, hid_t *fid, sh_status *st)
{
    *fid = -1;
    if (access(path, R_OK) != 0)
        return sh_status_set(st, SH_EIO, "%s: cannot open: %s", path,
                             strerror(errno));
    *fid = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (*fid < 0) {
        char why[200];
        h5u_reason(why, sizeof why);
        if (h5u_has_signature(path))
            return sh_status_set(st, SH_EFORMAT,
                                 "%s: damaged or truncated HDF5 file (HDF5: %s)",
                                 path, why);
        return sh_status_set(st, SH_EFORMAT, "%s: not an HDF5 file", path);
    }
    return SH_OK;
}

/* The root "format" attribute into fmt[len]. */
static int read_format(hid_t fid, const char *path, char *fmt, size_t len,
                       sh_status *st)
{
    char *s = NULL;
    sh_status ae;
    int r = h5u_read_str_attr(fid, "format", &s, &ae);
    if (r < 0)
        return sh_status_set(st, SH_EFORMAT, "%s: %s", path, ae.msg);
    if (r == 0)
        return sh_status_set(st, SH_EFORMAT,
                             "%s: no root 'format' attribute: not an shdda file",
                             path);
    snprintf(fmt, len, "%s", s);
    free(s);
    return SH_OK;
}

/* ---- writing -------------------------------------------------------------*/

static int write_mass(hid_t g, const sh_mass *m)
{
    hsize_t d3 = 3, d33[2] = {3, 3}, d10 = 10, d6 = 6;
    if (h5u_write_str_attr(g, "description", MASS_DESC) < 0 ||
        h5u_write_dbl_dset(g, "volume", 0, NULL, &m->volume) < 0 ||
        h5u_write_dbl_dset(g, "centroid", 1, &d3, m->centroid) < 0 ||
        h5u_write_dbl_dset(g, "inertia", 2, d33, m->inertia) < 0 ||
        h5u_write_dbl_dset(g, "principal_moments", 1, &d3, m->principal) < 0 ||
        h5u_write_dbl_dset(g, "principal_axes", 2, d33, m->axes) < 0 ||
        h5u_write_dbl_dset(g, "area", 0, NULL, &m->area) < 0 ||
        h5u_write_dbl_dset(g, "moments", 1, &d10, m->moments) < 0 ||
        h5u_write_dbl_dset(g, "bbox", 1, &d6, m->bbox) < 0 ||
        h5u_write_dbl_dset(g, "r_min", 0, NULL, &m->r_min) < 0 ||
        h5u_write_dbl_dset(g, "r_max", 0, NULL, &m->r_max) < 0 ||
        h5u_write_dbl_dset(g, "esd", 0, NULL, &m->esd) < 0 ||
        h5u_write_dbl_dset(g, "sphericity", 0, NULL, &m->sphericity) < 0)
        return -1;
    return 0;
}

static int write_one_shape(hid_t gshapes, int i, const sh_shape *s)
{
    char nm[32];
    snprintf(nm, sizeof nm, "%d", i);
    hid_t g = h5u_make_group(gshapes, nm), gm = -1;
    int ok = 0;
    hsize_t dims[2] = {3, (hsize_t)s->nc};
    if (g >= 0 && h5u_write_int_attr(g, "degree", s->N) >= 0 &&
        h5u_write_str_attr(g, "name", s->name) >= 0 &&
        h5u_write_str_attr(g, "length_unit", s->length_unit) >= 0 &&
        h5u_write_str_attr(g, "source", s->source ? s->source : "") >= 0 &&
        h5u_write_dbl_dset(g, "coef", 2, dims, s->coef) >= 0 &&
        h5u_write_dbl_dset(g, "coef_chart2", 2, dims, s->coef2) >= 0 &&
        (gm = h5u_make_group(g, "mass")) >= 0 && write_mass(gm, &s->mass) >= 0)
        ok = 1;
    h5u_close_id(&gm, H5Gclose);
    h5u_close_id(&g, H5Gclose);
    return ok ? 0 : -1;
}

int sh_h5_write_shapes(const char *path, sh_shape *const *shapes, int n,
                       const sh_provenance *prov, sh_status *st)
{
    sh_init();
    if (!path || !*path || !shapes)
        return sh_status_set(st, SH_EUSAGE, "sh_h5_write_shapes: NULL argument");
    if (n < 1)
        return sh_status_set(st, SH_EUSAGE, "%s: no shapes to write (n = %d)",
                             path, n);
    for (int i = 0; i < n; i++) {
        const sh_shape *s = shapes[i];
        if (!s)
            return sh_status_set(st, SH_EUSAGE, "%s: shape %d is NULL", path, i);
        if (!s->prepared || !s->coef || !s->coef2)
            return sh_status_set(st, SH_EUSAGE,
                                 "%s: shape %d ('%s') is not prepared "
                                 "(call sh_shape_prepare first)",
                                 path, i, s->name);
        if (s->N < 0 || s->N > SH_NMAX || s->nc != SH_NCOEF(s->N))
            return sh_status_set(st, SH_EINVAL,
                                 "%s: shape %d ('%s'): bad degree %d / %d terms",
                                 path, i, s->name, s->N, s->nc);
        for (int k = 0; k < 3 * s->nc; k++)
            if (!isfinite(s->coef[k]))
                return sh_status_set(st, SH_EINVAL,
                                     "%s: shape %d ('%s'): non-finite "
                                     "coefficient (row %d, index %d)",
                                     path, i, s->name, k / s->nc, k % s->nc);
    }
    /* common length unit, or "mixed" */
    const char *unit = shapes[0]->length_unit;
    for (int i = 1; i < n; i++)
        if (strcmp(shapes[i]->length_unit, unit) != 0)
            unit = "mixed";
    char *hist = h5u_make_history(prov ? prov->history : NULL,
                                  prov ? prov->command_line : NULL);
    size_t tl = strlen(path) + 64;
    char *tmp = malloc(tl);
    if (!hist || !tmp) {
        free(hist);
        free(tmp);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    static unsigned counter = 0;
    hid_t fid = -1, gsh = -1;
    int rc = SH_OK;
    for (int attempt = 0; attempt < 100 && fid < 0; attempt++) {
        unsigned c;
        #pragma omp atomic capture
        c = counter++;
        snprintf(tmp, tl, "%s.tmp.%ld.%u", path, (long)getpid(), c);
        if (access(tmp, F_OK) == 0)
            continue;
        fid = H5Fcreate(tmp, H5F_ACC_EXCL, H5P_DEFAULT, H5P_DEFAULT);
        if (fid < 0) {
            if (access(tmp, F_OK) == 0)
                continue; /* raced with another writer: next name */
            char dir[4096], why[200];
            h5u_reason(why, sizeof why);
            h5u_dir_of(path, dir, sizeof dir);
            if (access(dir, W_OK | X_OK) != 0)
                rc = sh_status_set(st, SH_EIO, "%s: cannot create: %s: %s",
                                   path, dir, strerror(errno));
            else
                rc = sh_status_set(st, SH_EIO, "%s: cannot create (HDF5: %s)",
                                   path, why);
            free(hist);
            free(tmp);
            return rc;
        }
    }
    if (fid < 0) {
        free(hist);
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: cannot create a temporary file",
                             path);
    }
    char creator[64];
    snprintf(creator, sizeof creator, "shdda %s", sh_version());
    const char *stage = "root attributes";
    if (h5u_write_str_attr(fid, "format", FORMAT_SHAPE) < 0 ||
        h5u_write_int_attr(fid, "format_version", FORMAT_VERSION) < 0 ||
        h5u_write_str_attr(fid, "sh_convention", SH_CONVENTION) < 0 ||
        h5u_write_str_attr(fid, "coef_ordering", COEF_ORDERING) < 0 ||
        h5u_write_str_attr(fid, "coef_chart2", CHART2_DESC) < 0 ||
        h5u_write_str_attr(fid, "length_unit", unit) < 0 ||
        h5u_write_str_attr(fid, "history", hist) < 0 ||
        h5u_write_str_attr(fid, "creator", creator) < 0 ||
        h5u_write_str_attr(fid, "inputs",
                       prov && prov->inputs ? prov->inputs : "") < 0)
        goto fail;
    stage = "group /shapes";
    if ((gsh = h5u_make_group(fid, "shapes")) < 0)
        goto fail;
    for (int i = 0; i < n; i++)
        if (write_one_shape(gsh, i, shapes[i]) < 0) {
            stage = "a shape";
            goto fail;
        }
    h5u_close_id(&gsh, H5Gclose);
    stage = "the file (closing)";
    {
        herr_t e = H5Fclose(fid);
        fid = -1;
        if (e < 0)
            goto fail;
    }
    if (rename(tmp, path) != 0) {
        rc = sh_status_set(st, SH_EIO, "%s: cannot rename %s into place: %s",
                           path, tmp, strerror(errno));
        unlink(tmp);
        free(hist);
        free(tmp);
        return rc;
    }
    free(hist);
    free(tmp);
    sh_status_clear(st);
    return SH_OK;
fail: {
        char why[200];
        h5u_reason(why, sizeof why);
        h5u_close_id(&gsh, H5Gclose);
        if (fid >= 0) {
            H5Fclose(fid);
            fid = -1;
        }
        unlink(tmp);
        rc = sh_status_set(st, SH_EIO, "%s: cannot write %s (HDF5: %s)", path,
                           stage, why[0] ? why : "unknown error");
        free(hist);
        free(tmp);
        return rc;
    }
}

/* ---- reading -------------------------------------------------------------*/

static int read_one_shape(hid_t gsh, int i, const char *path,
                          const char *root_unit, sh_shape **out, sh_status *st)
{
    char nm[32], why[200] = "";
    sh_status ae;
    snprintf(nm, sizeof nm, "%d", i);
    *out = NULL;
    htri_t ex = H5Lexists(gsh, nm, H5P_DEFAULT);
    if (ex <= 0)
        return sh_status_set(st, SH_EFORMAT,
                             "%s: no group /shapes/%s (the shapes must be "
                             "numbered 0, 1, ... without gaps)",
                             path, nm);
    hid_t g = H5Gopen2(gsh, nm, H5P_DEFAULT), d = -1, t = -1, sp = -1;
    sh_shape *s = NULL;
    char *str = NULL;
    int rc = SH_OK;
    if (g < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes/%s is not a group",
                           path, nm);
        goto done;
    }
    long long deg;
    int r = h5u_read_int_attr(g, "degree", &deg, &ae);
    if (r <= 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes/%s: %s", path, nm,
                           r < 0 ? ae.msg : "no 'degree' attribute");
        goto done;
    }
    if (deg < 0 || deg > SH_NMAX) {
        rc = sh_status_set(st, SH_ERANGE,
                           "%s: /shapes/%s: degree %lld outside 0..%d", path,
                           nm, deg, SH_NMAX);
        goto done;
    }
    int N = (int)deg, nc = SH_NCOEF(N);
    ex = H5Lexists(g, "coef", H5P_DEFAULT);
    if (ex <= 0 || (d = H5Dopen2(g, "coef", H5P_DEFAULT)) < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes/%s: no dataset 'coef'",
                           path, nm);
        goto done;
    }
    if ((t = H5Dget_type(d)) < 0 || H5Tget_class(t) != H5T_FLOAT) {
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: /shapes/%s/coef is not floating point", path,
                           nm);
        goto done;
    }
    hsize_t dims[H5S_MAX_RANK];
    int rank = (sp = H5Dget_space(d)) < 0 ? -1 :
               H5Sget_simple_extent_ndims(sp);
    if (rank != 2 || H5Sget_simple_extent_dims(sp, dims, NULL) != 2 ||
        dims[0] != 3 || dims[1] != (hsize_t)nc) {
        char got[64] = "unreadable";
        if (rank >= 0 && rank <= H5S_MAX_RANK &&
            H5Sget_simple_extent_dims(sp, dims, NULL) == rank) {
            int w = snprintf(got, sizeof got, "rank %d", rank);
            for (int j = 0; j < rank && w > 0 && (size_t)w < sizeof got; j++)
                w += snprintf(got + w, sizeof got - w, "%s%llu",
                              j ? " x " : ", ", (unsigned long long)dims[j]);
        }
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: /shapes/%s/coef has %s; degree %d needs "
                           "3 x %d",
                           path, nm, got, N, nc);
        goto done;
    }
    if (!(s = sh_shape_alloc(N))) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    if (H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT,
                s->coef) < 0) {
        h5u_reason(why, sizeof why);
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: /shapes/%s/coef cannot be read (HDF5: %s)",
                           path, nm, why);
        goto done;
    }
    for (int k = 0; k < 3 * nc; k++)
        if (!isfinite(s->coef[k])) {
            int kk = k % nc, n = (int)floor(sqrt((double)kk));
            while (n * n > kk)
                n--;
            while ((n + 1) * (n + 1) <= kk)
                n++;
            rc = sh_status_set(st, SH_EINVAL,
                               "%s: /shapes/%s/coef: %s coefficient "
                               "(%c, n=%d, m=%d)",
                               path, nm, isnan(s->coef[k]) ? "NaN" : "infinite",
                               "xyz"[k / nc], n, kk - n * n - n);
            goto done;
        }
    r = h5u_read_str_attr(g, "name", &str, &ae);
    if (r < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes/%s: %s", path, nm,
                           ae.msg);
        goto done;
    }
    snprintf(s->name, sizeof s->name, "%s", r ? str : nm);
    free(str);
    str = NULL;
    r = h5u_read_str_attr(g, "length_unit", &str, &ae);
    if (r < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes/%s: %s", path, nm,
                           ae.msg);
        goto done;
    }
    snprintf(s->length_unit, sizeof s->length_unit, "%s",
             r ? str : root_unit ? root_unit : "unknown");
    free(str);
    str = NULL;
    r = h5u_read_str_attr(g, "source", &str, &ae);
    if (r < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes/%s: %s", path, nm,
                           ae.msg);
        goto done;
    }
    if (r && str[0]) {
        s->source = str;
        str = NULL;
    }
    sh_status tmp;
    sh_status_clear(&tmp);
    if (sh_shape_prepare(s, &tmp) != SH_OK) {
        rc = sh_status_set(st, tmp.code ? tmp.code : SH_EINVAL,
                           "%s: /shapes/%s ('%s'): %s", path, nm, s->name,
                           tmp.msg);
        goto done;
    }
done:
    free(str);
    h5u_close_id(&sp, H5Sclose);
    h5u_close_id(&t, H5Tclose);
    h5u_close_id(&d, H5Dclose);
    h5u_close_id(&g, H5Gclose);
    if (rc != SH_OK)
        sh_shape_free(s);
    else
        *out = s;
    return rc;
}

int sh_h5_read_shapes(const char *path, sh_shape ***shapes, int *n,
                      sh_status *st)
{
    sh_init();
    if (shapes)
        *shapes = NULL;
    if (n)
        *n = 0;
    if (!path || !shapes || !n)
        return sh_status_set(st, SH_EUSAGE, "sh_h5_read_shapes: NULL argument");
    hid_t fid, gsh = -1;
    int rc = open_file(path, &fid, st);
    if (rc != SH_OK)
        return rc;
    sh_shape **arr = NULL;
    int cnt = 0;
    char fmt[64], *unit = NULL;
    sh_status ae;
    if ((rc = read_format(fid, path, fmt, sizeof fmt, st)) != SH_OK)
        goto done;
    if (strcmp(fmt, FORMAT_SHAPE) != 0) {
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: format '%s', expected '" FORMAT_SHAPE "'",
                           path, fmt);
        goto done;
    }
    long long ver;
    int r = h5u_read_int_attr(fid, "format_version", &ver, &ae);
    if (r <= 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: %s", path,
                           r < 0 ? ae.msg : "no 'format_version' attribute");
        goto done;
    }
    if (ver != FORMAT_VERSION) {
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: format_version %lld not supported (this "
                           "version of shdda reads " FORMAT_SHAPE
                           " version %d)",
                           path, ver, FORMAT_VERSION);
        goto done;
    }
    if (h5u_read_str_attr(fid, "length_unit", &unit, &ae) < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: %s", path, ae.msg);
        goto done;
    }
    H5G_info_t info;
    if (H5Lexists(fid, "shapes", H5P_DEFAULT) <= 0 ||
        (gsh = H5Gopen2(fid, "shapes", H5P_DEFAULT)) < 0 ||
        H5Gget_info(gsh, &info) < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: no group /shapes", path);
        goto done;
    }
    if (info.nlinks == 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes holds no shapes", path);
        goto done;
    }
    if (info.nlinks > 100000000) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes holds %llu objects",
                           path, (unsigned long long)info.nlinks);
        goto done;
    }
    int total = (int)info.nlinks;
    if (!(arr = calloc((size_t)total, sizeof *arr))) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (cnt = 0; cnt < total; cnt++)
        if ((rc = read_one_shape(gsh, cnt, path, unit, &arr[cnt], st)) != SH_OK)
            goto done;
    rc = SH_OK;
done:
    free(unit);
    h5u_close_id(&gsh, H5Gclose);
    if (H5Fclose(fid) < 0 && rc == SH_OK)
        rc = sh_status_set(st, SH_EIO, "%s: error closing the file", path);
    if (rc != SH_OK) {
        sh_h5_free_shapes(arr, cnt);
        return rc;
    }
    *shapes = arr;
    *n = cnt;
    sh_status_clear(st);
    return SH_OK;
}

void sh_h5_free_shapes(sh_shape **shapes, int n)
{
    if (!shapes)
        return;
    for (int i = 0; i < n; i++)
        sh_shape_free(shapes[i]);
    free(shapes);
}

int sh_h5_file_kind(const char *path, char *kind, size_t kind_len,
                    sh_status *st)
{
    sh_init();
    if (!path || !kind || kind_len == 0)
        return sh_status_set(st, SH_EUSAGE, "sh_h5_file_kind: bad argument");
    kind[0] = '\0';
    hid_t fid;
    int rc = open_file(path, &fid, st);
    if (rc != SH_OK)
        return rc;
    char fmt[64];
    rc = read_format(fid, path, fmt, sizeof fmt, st);
    H5Fclose(fid);
    if (rc != SH_OK)
        return rc;
    static const char *const map[][2] = {{"shdda-shape", "shape"},
                                         {"shdda-scene", "scene"},
                                         {"shdda-trajectory", "trajectory"}};
    for (size_t i = 0; i < sizeof map / sizeof map[0]; i++)
        if (strcmp(fmt, map[i][0]) == 0) {
            if (strlen(map[i][1]) >= kind_len)
                return sh_status_set(st, SH_EUSAGE,
                                     "sh_h5_file_kind: buffer too small");
            snprintf(kind, kind_len, "%s", map[i][1]);
            sh_status_clear(st);
            return SH_OK;
        }
    return sh_status_set(st, SH_EFORMAT,
                         "%s: format '%s' is not an shdda format (expected "
                         "shdda-shape, shdda-scene or shdda-trajectory)",
                         path, fmt);
}

int sh_h5_read_history(const char *path, char **history, sh_status *st)
{
    sh_init();
    if (history)
        *history = NULL;
    if (!path || !history)
        return sh_status_set(st, SH_EUSAGE, "sh_h5_read_history: NULL argument");
    hid_t fid;
    int rc = open_file(path, &fid, st);
    if (rc != SH_OK)
        return rc;
    char *h = NULL;
    sh_status ae;
    int r = h5u_read_str_attr(fid, "history", &h, &ae);
    H5Fclose(fid);
    if (r < 0)
        return sh_status_set(st, SH_EFORMAT, "%s: %s", path, ae.msg);
    if (r == 0 && !(h = strdup("")))
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    *history = h;
    sh_status_clear(st);
    return SH_OK;
}
