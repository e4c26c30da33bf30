/* Tests of the HDF5 shape file, format version 1 (lib/h5shape.c). */
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <hdf5.h>
#include "check.h"
#include "shdda.h"

static char tmpdir[256];

static void make_tmpdir(void)
{
    snprintf(tmpdir, sizeof tmpdir, "/tmp/shdda-test-h5-XXXXXX");
    if (!mkdtemp(tmpdir)) {
        perror("mkdtemp");
        exit(1);
    }
}

static void remove_tmpdir(void)
{
    DIR *d = opendir(tmpdir);
    if (d) {
        struct dirent *e;
        char p[600];
        while ((e = readdir(d)))
            if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) {
                snprintf(p, sizeof p, "%s/%s", tmpdir, e->d_name);
                unlink(p);
            }
        closedir(d);
    }
    rmdir(tmpdir);
}

static int count_dir_entries(void)
{
    DIR *d = opendir(tmpdir);
    int n = 0;
    struct dirent *e;
    while (d && (e = readdir(d)))
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, ".."))
            n++;
    if (d)
        closedir(d);
    return n;
}

static void tmp_path(char *buf, size_t len, const char *name)
{
    snprintf(buf, len, "%s/%s", tmpdir, name);
}

/* A converted, prepared sample shape. */
static sh_shape *sample_shape(const char *file, int N)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    if (sh_anm_read(file, N, &a, &st) != SH_OK ||
        sh_anm_to_shape(a, &s, &st) != SH_OK ||
        sh_shape_prepare(s, &st) != SH_OK) {
        fprintf(stderr, "  sample %s: %s\n", file, st.msg);
        sh_shape_free(s);
        s = NULL;
    }
    sh_anm_free(a);
    return s;
}

static int write_one(const char *path, sh_shape *s)
{
    sh_status st;
    sh_provenance prov = {"test_h5 write_one", "in.dat", NULL};
    int rc = sh_h5_write_shapes(path, &s, 1, &prov, &st);
    if (rc != SH_OK)
        fprintf(stderr, "  write %s: %s\n", path, st.msg);
    return rc;
}

/* Same shape, compared field by field. */
static void check_same_shape(const sh_shape *a, const sh_shape *b)
{
    CHECK(a->N == b->N && a->nc == b->nc, "degree %d vs %d", a->N, b->N);
    if (a->nc != b->nc)
        return;
    CHECK(memcmp(a->coef, b->coef, 3 * (size_t)a->nc * sizeof(double)) == 0,
          "coef not bit-identical");
    CHECK(strcmp(a->name, b->name) == 0, "name '%s' vs '%s'", a->name,
          b->name);
    CHECK(strcmp(a->length_unit, b->length_unit) == 0, "unit");
    CHECK((!a->source && !b->source) ||
          (a->source && b->source && strcmp(a->source, b->source) == 0),
          "source");
    CHECK(b->prepared, "read shape not prepared");
    /* recomputed from identical coefficients by the same code; 1e-13
     * relative allows only a different summation order (threads) */
    CHECK_CLOSE(b->mass.volume, a->mass.volume, 1e-13 * a->mass.volume,
                "volume");
    for (int i = 0; i < 3; i++)
        CHECK_CLOSE(b->mass.centroid[i], a->mass.centroid[i],
                    1e-13 * a->mass.esd, "centroid");
    for (int k = 0; k < 3 * a->nc; k++)
        if (fabs(a->coef2[k] - b->coef2[k]) > 1e-13 * a->mass.esd) {
            /* chart 2 is a fixed linear map of coef: same up to rounding
             * order, 1e-13 of the size */
            CHECK(0, "coef2[%d] %.17g vs %.17g", k, a->coef2[k], b->coef2[k]);
            break;
        }
}

/* ------------------------------------------------------------------------ */

static void test_roundtrip(void)
{
    char p[512];
    tmp_path(p, sizeof p, "one.h5");
    sh_shape *s = sample_shape(SAMPLE_OTTAWA("20001"), 16);
    CHECK(s != NULL, "sample");
    if (!s)
        return;
    CHECK(write_one(p, s) == SH_OK, "write");
    sh_shape **r = NULL;
    int n = -1;
    sh_status st;
    CHECK(sh_h5_read_shapes(p, &r, &n, &st) == SH_OK, "read: %s", st.msg);
    CHECK(n == 1 && r, "n = %d", n);
    if (r && n == 1)
        check_same_shape(s, r[0]);
    sh_h5_free_shapes(r, n);
    char kind[32];
    CHECK(sh_h5_file_kind(p, kind, sizeof kind, &st) == SH_OK &&
          strcmp(kind, "shape") == 0, "kind: %s", st.msg);
    char *h = NULL;
    CHECK(sh_h5_read_history(p, &h, &st) == SH_OK && h, "%s", st.msg);
    /* one line "YYYY-MM-DDTHH:MM:SSZ: command" */
    CHECK(h && strlen(h) > 22 && h[4] == '-' && h[10] == 'T' &&
          strcmp(h + 20, ": test_h5 write_one") == 0, "history '%s'",
          h ? h : "");
    free(h);
    CHECK(count_dir_entries() == 1, "temporary files left behind");
    unlink(p);
    sh_shape_free(s);
}

static void test_multiple(void)
{
    char p[512];
    tmp_path(p, sizeof p, "multi.h5");
    sh_shape *s[3] = {sample_shape(SAMPLE_OTTAWA("20001"), 16),
                      sample_shape(SAMPLE_OTTAWA("20002"), 5),
                      sample_shape(SAMPLE_AZ, 10)};
    CHECK(s[0] && s[1] && s[2], "samples");
    if (!(s[0] && s[1] && s[2]))
        goto out;
    snprintf(s[2]->length_unit, sizeof s[2]->length_unit, "m");
    sh_status st;
    CHECK(sh_h5_write_shapes(p, s, 3, NULL, &st) == SH_OK, "write: %s",
          st.msg);
    sh_shape **r = NULL;
    int n = -1;
    CHECK(sh_h5_read_shapes(p, &r, &n, &st) == SH_OK, "read: %s", st.msg);
    CHECK(n == 3, "n = %d", n);
    for (int i = 0; i < 3 && i < n && r; i++)
        check_same_shape(s[i], r[i]);
    sh_h5_free_shapes(r, n);
    /* overwrite in place with fewer shapes: replaced, not appended */
    CHECK(sh_h5_write_shapes(p, s + 1, 1, NULL, &st) == SH_OK, "%s", st.msg);
    r = NULL;
    CHECK(sh_h5_read_shapes(p, &r, &n, &st) == SH_OK && n == 1, "reread");
    if (r && n == 1)
        check_same_shape(s[1], r[0]);
    sh_h5_free_shapes(r, n);
    CHECK(count_dir_entries() == 1, "temporary files left behind");
    unlink(p);
out:
    for (int i = 0; i < 3; i++)
        sh_shape_free(s[i]);
}

static void test_history_append(void)
{
    char p[512];
    tmp_path(p, sizeof p, "hist.h5");
    sh_shape *s = sample_shape(SAMPLE_AZ, 2);
    if (!s) {
        CHECK(0, "sample");
        return;
    }
    sh_status st;
    sh_provenance prov = {"sh-second --x", NULL,
                          "2020-01-01T00:00:00Z: sh-first\n"};
    setenv("SOURCE_DATE_EPOCH", "86400", 1);
    CHECK(sh_h5_write_shapes(p, &s, 1, &prov, &st) == SH_OK, "%s", st.msg);
    unsetenv("SOURCE_DATE_EPOCH");
    char *h = NULL;
    CHECK(sh_h5_read_history(p, &h, &st) == SH_OK, "%s", st.msg);
    CHECK(h && strcmp(h, "2020-01-01T00:00:00Z: sh-first\n"
                         "1970-01-02T00:00:00Z: sh-second --x") == 0,
          "history '%s'", h ? h : "");
    free(h);
    unlink(p);
    sh_shape_free(s);
}

static void expect_read_fail(const char *what, const char *path, int code,
                             const char *s1, const char *s2)
{
    sh_shape **r = (sh_shape **)1;
    int n = -1;
    sh_status st;
    int rc = sh_h5_read_shapes(path, &r, &n, &st);
    if (getenv("SH_TEST_VERBOSE"))
        fprintf(stderr, "  %s: %s\n", what, st.msg);
    CHECK(rc == code && st.code == code, "%s: rc %d (want %d): %s", what, rc,
          code, st.msg);
    CHECK(r == NULL && n == 0, "%s: outputs not cleared", what);
    CHECK(strstr(st.msg, path) != NULL, "%s: message '%s' lacks the file",
          what, st.msg);
    CHECK(!s1 || strstr(st.msg, s1), "%s: message '%s' lacks '%s'", what,
          st.msg, s1);
    CHECK(!s2 || strstr(st.msg, s2), "%s: message '%s' lacks '%s'", what,
          st.msg, s2);
}

static void test_not_hdf5(void)
{
    char p[512];
    tmp_path(p, sizeof p, "random.h5");
    FILE *f = fopen(p, "wb");
    srand(3);
    for (int i = 0; i < 4096; i++)
        fputc(rand() & 0xff, f);
    fclose(f);
    expect_read_fail("random bytes", p, SH_EFORMAT, "not an HDF5 file", NULL);
    char kind[32];
    sh_status st;
    CHECK(sh_h5_file_kind(p, kind, sizeof kind, &st) == SH_EFORMAT, "kind");
    tmp_path(p, sizeof p, "empty.h5");
    f = fopen(p, "wb");
    fclose(f);
    expect_read_fail("empty file", p, SH_EFORMAT, "not an HDF5 file", NULL);
    unlink(p);
    tmp_path(p, sizeof p, "random.h5");
    unlink(p);
    tmp_path(p, sizeof p, "does-not-exist.h5");
    expect_read_fail("missing file", p, SH_EIO, "No such file", NULL);
}

static void test_truncated(void)
{
    char p[512];
    tmp_path(p, sizeof p, "trunc.h5");
    sh_shape *s = sample_shape(SAMPLE_OTTAWA("20001"), 16);
    if (!s || write_one(p, s) != SH_OK) {
        CHECK(0, "setup");
        sh_shape_free(s);
        return;
    }
    FILE *f = fopen(p, "rb");
    fseek(f, 0, SEEK_END);
    long len = ftell(f);
    fclose(f);
    CHECK(truncate(p, len / 2) == 0, "truncate");
    expect_read_fail("truncated", p, SH_EFORMAT, "damaged or truncated", NULL);
    unlink(p);
    sh_shape_free(s);
}

/* Helpers that edit a valid file with the HDF5 API. */
static void set_int_attr(hid_t obj, const char *name, long long v)
{
    if (H5Aexists(obj, name) > 0)
        H5Adelete(obj, name);
    hid_t sp = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(obj, name, H5T_STD_I64LE, sp, H5P_DEFAULT,
                         H5P_DEFAULT);
    H5Awrite(a, H5T_NATIVE_LLONG, &v);
    H5Aclose(a);
    H5Sclose(sp);
}

/* fixed-length string, as some writers (h5py with numpy bytes) use */
static void set_str_attr(hid_t obj, const char *name, const char *v)
{
    if (H5Aexists(obj, name) > 0)
        H5Adelete(obj, name);
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, strlen(v));
    hid_t sp = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(obj, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, v);
    H5Aclose(a);
    H5Sclose(sp);
    H5Tclose(t);
}

static void replace_coef(hid_t g, int rank, const hsize_t *dims,
                         const double *data)
{
    H5Ldelete(g, "coef", H5P_DEFAULT);
    hid_t sp = H5Screate_simple(rank, dims, NULL);
    hid_t d = H5Dcreate2(g, "coef", H5T_IEEE_F64LE, sp, H5P_DEFAULT,
                         H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
    H5Dclose(d);
    H5Sclose(sp);
}

/* Write a valid file of s, then let edit() change it. */
static void corrupt(const char *p, sh_shape *s, void (*edit)(hid_t, sh_shape *))
{
    if (write_one(p, s) != SH_OK) {
        CHECK(0, "setup write");
        return;
    }
    hid_t f = H5Fopen(p, H5F_ACC_RDWR, H5P_DEFAULT);
    CHECK(f >= 0, "reopen");
    edit(f, s);
    H5Fclose(f);
}

static void ed_version2(hid_t f, sh_shape *s) { (void)s; set_int_attr(f, "format_version", 2); }
static void ed_version_str(hid_t f, sh_shape *s) { (void)s; set_str_attr(f, "format_version", "1"); }
static void ed_no_format(hid_t f, sh_shape *s) { (void)s; H5Adelete(f, "format"); }
static void ed_scene(hid_t f, sh_shape *s) { (void)s; set_str_attr(f, "format", "shdda-scene"); }
static void ed_foreign(hid_t f, sh_shape *s) { (void)s; set_str_attr(f, "format", "netcdf-thing"); }

static void ed_nan(hid_t f, sh_shape *s)
{
    double *c = malloc(3 * (size_t)s->nc * sizeof(double));
    memcpy(c, s->coef, 3 * (size_t)s->nc * sizeof(double));
    c[1 * s->nc + SH_IDX(2, -1)] = NAN;
    hid_t d = H5Dopen2(f, "shapes/0/coef", H5P_DEFAULT);
    H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, c);
    H5Dclose(d);
    free(c);
}

static void ed_inf(hid_t f, sh_shape *s)
{
    double *c = malloc(3 * (size_t)s->nc * sizeof(double));
    memcpy(c, s->coef, 3 * (size_t)s->nc * sizeof(double));
    c[2 * s->nc + SH_IDX(s->N, s->N)] = -INFINITY;
    hid_t d = H5Dopen2(f, "shapes/0/coef", H5P_DEFAULT);
    H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, c);
    H5Dclose(d);
    free(c);
}

static void ed_short_coef(hid_t f, sh_shape *s)
{
    hid_t g = H5Gopen2(f, "shapes/0", H5P_DEFAULT);
    hsize_t dims[2] = {3, (hsize_t)s->nc - 1};
    replace_coef(g, 2, dims, s->coef);
    H5Gclose(g);
}

static void ed_transposed(hid_t f, sh_shape *s)
{
    hid_t g = H5Gopen2(f, "shapes/0", H5P_DEFAULT);
    hsize_t dims[2] = {(hsize_t)s->nc, 3};
    replace_coef(g, 2, dims, s->coef);
    H5Gclose(g);
}

static void ed_rank1(hid_t f, sh_shape *s)
{
    hid_t g = H5Gopen2(f, "shapes/0", H5P_DEFAULT);
    hsize_t dims[1] = {3 * (hsize_t)s->nc};
    replace_coef(g, 1, dims, s->coef);
    H5Gclose(g);
}

static void ed_degree_big(hid_t f, sh_shape *s)
{
    (void)s;
    hid_t g = H5Gopen2(f, "shapes/0", H5P_DEFAULT);
    set_int_attr(g, "degree", 101);
    H5Gclose(g);
}

static void ed_degree_wrong(hid_t f, sh_shape *s)
{
    hid_t g = H5Gopen2(f, "shapes/0", H5P_DEFAULT);
    set_int_attr(g, "degree", s->N - 1);
    H5Gclose(g);
}

static void ed_no_coef(hid_t f, sh_shape *s)
{
    (void)s;
    H5Ldelete(f, "shapes/0/coef", H5P_DEFAULT);
}

static void ed_gap(hid_t f, sh_shape *s)
{
    (void)s;
    H5Lmove(f, "shapes/0", f, "shapes/1", H5P_DEFAULT, H5P_DEFAULT);
}

static void ed_inside_out(hid_t f, sh_shape *s)
{
    /* mirror x: the surface is then inside out (negative volume) */
    double *c = malloc(3 * (size_t)s->nc * sizeof(double));
    memcpy(c, s->coef, 3 * (size_t)s->nc * sizeof(double));
    for (int k = 0; k < s->nc; k++)
        c[k] = -c[k];
    hid_t d = H5Dopen2(f, "shapes/0/coef", H5P_DEFAULT);
    H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, c);
    H5Dclose(d);
    free(c);
}

static void test_rejections(void)
{
    char p[512];
    tmp_path(p, sizeof p, "bad.h5");
    sh_shape *s = sample_shape(SAMPLE_OTTAWA("20013"), 4);
    if (!s) {
        CHECK(0, "sample");
        return;
    }
    sh_status st;
    char kind[32];
    corrupt(p, s, ed_version2);
    expect_read_fail("version 2", p, SH_EFORMAT, "format_version 2",
                     "version 1");
    corrupt(p, s, ed_version_str);
    expect_read_fail("version string", p, SH_EFORMAT, "format_version",
                     "not an integer");
    corrupt(p, s, ed_no_format);
    expect_read_fail("no format", p, SH_EFORMAT, "no root 'format'", NULL);
    corrupt(p, s, ed_scene);
    expect_read_fail("scene file", p, SH_EFORMAT, "'shdda-scene'",
                     "expected 'shdda-shape'");
    CHECK(sh_h5_file_kind(p, kind, sizeof kind, &st) == SH_OK &&
          strcmp(kind, "scene") == 0, "kind scene: %s", st.msg);
    CHECK(sh_h5_file_kind(p, kind, 5, &st) == SH_EUSAGE, "small buffer");
    corrupt(p, s, ed_foreign);
    CHECK(sh_h5_file_kind(p, kind, sizeof kind, &st) == SH_EFORMAT &&
          strstr(st.msg, "netcdf-thing"), "kind foreign: %s", st.msg);
    corrupt(p, s, ed_nan);
    expect_read_fail("NaN", p, SH_EINVAL, "NaN coefficient", "(y, n=2, m=-1)");
    corrupt(p, s, ed_inf);
    expect_read_fail("Inf", p, SH_EINVAL, "infinite coefficient",
                     "(z, n=5, m=5)");
    corrupt(p, s, ed_short_coef);
    expect_read_fail("short coef", p, SH_EFORMAT, "rank 2, 3 x 35",
                     "needs 3 x 36");
    corrupt(p, s, ed_transposed);
    expect_read_fail("transposed coef", p, SH_EFORMAT, "rank 2, 36 x 3",
                     "needs 3 x 36");
    corrupt(p, s, ed_rank1);
    expect_read_fail("rank-1 coef", p, SH_EFORMAT, "rank 1, 108", NULL);
    corrupt(p, s, ed_degree_wrong);
    expect_read_fail("degree mismatch", p, SH_EFORMAT, "degree 4 needs 3 x 25",
                     NULL);
    corrupt(p, s, ed_degree_big);
    expect_read_fail("degree 101", p, SH_ERANGE, "degree 101", NULL);
    corrupt(p, s, ed_no_coef);
    expect_read_fail("no coef", p, SH_EFORMAT, "no dataset 'coef'", NULL);
    corrupt(p, s, ed_gap);
    expect_read_fail("numbering gap", p, SH_EFORMAT, "/shapes/0", NULL);
    corrupt(p, s, ed_inside_out);
    expect_read_fail("inside out", p, SH_EINVAL, "/shapes/0", NULL);
    unlink(p);
    CHECK(count_dir_entries() == 0, "files left behind");
    sh_shape_free(s);
}

/* A file written by a minimal foreign program: only the required items,
 * 64-bit integers, fixed-length strings (as h5py writes numpy bytes). */
static void test_minimal_foreign(void)
{
    char p[512];
    tmp_path(p, sizeof p, "foreign.h5");
    sh_shape *s = sample_shape(SAMPLE_AZ, 3);
    if (!s) {
        CHECK(0, "sample");
        return;
    }
    hid_t f = H5Fcreate(p, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    set_str_attr(f, "format", "shdda-shape");
    set_int_attr(f, "format_version", 1);
    hid_t g = H5Gcreate2(f, "shapes", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    hid_t g0 = H5Gcreate2(g, "0", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    set_int_attr(g0, "degree", s->N);
    hsize_t dims[2] = {3, (hsize_t)s->nc};
    hid_t sp = H5Screate_simple(2, dims, NULL);
    hid_t d = H5Dcreate2(g0, "coef", H5T_IEEE_F64LE, sp, H5P_DEFAULT,
                         H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, s->coef);
    H5Dclose(d);
    H5Sclose(sp);
    H5Gclose(g0);
    H5Gclose(g);
    H5Fclose(f);
    sh_shape **r = NULL;
    int n = 0;
    sh_status st;
    CHECK(sh_h5_read_shapes(p, &r, &n, &st) == SH_OK && n == 1, "read: %s",
          st.msg);
    if (r && n == 1) {
        CHECK(memcmp(r[0]->coef, s->coef, 3 * (size_t)s->nc * 8) == 0, "coef");
        CHECK(strcmp(r[0]->name, "0") == 0, "default name '%s'", r[0]->name);
        CHECK(strcmp(r[0]->length_unit, "unknown") == 0, "default unit '%s'",
              r[0]->length_unit);
        CHECK(r[0]->source == NULL, "source");
        /* 1e-13: same computation, possibly another summation order */
        CHECK_CLOSE(r[0]->mass.volume, s->mass.volume, 1e-13 * s->mass.volume,
                    "volume");
    }
    sh_h5_free_shapes(r, n);
    char *h = NULL;
    CHECK(sh_h5_read_history(p, &h, &st) == SH_OK && h && !h[0], "history");
    free(h);
    unlink(p);
    sh_shape_free(s);
}

static void test_write_errors(void)
{
    char p[512];
    tmp_path(p, sizeof p, "w.h5");
    sh_status st;
    sh_shape *s = sample_shape(SAMPLE_AZ, 2);
    if (!s) {
        CHECK(0, "sample");
        return;
    }
    CHECK(sh_h5_write_shapes(p, &s, 0, NULL, &st) == SH_EUSAGE, "n = 0");
    CHECK(sh_h5_write_shapes("/nonexistent-dir-shdda/w.h5", &s, 1, NULL,
                             &st) == SH_EIO &&
          strstr(st.msg, "/nonexistent-dir-shdda"), "missing dir: %s", st.msg);
    sh_shape *u = sh_shape_alloc(2);
    u->coef[0] = 1.0;
    sh_shape *two[2] = {s, u};
    CHECK(sh_h5_write_shapes(p, two, 2, NULL, &st) == SH_EUSAGE &&
          strstr(st.msg, "shape 1") && strstr(st.msg, "not prepared"),
          "unprepared: %s", st.msg);
    CHECK(count_dir_entries() == 0, "a file was written despite the error");
    /* a failed write leaves an existing output untouched */
    CHECK(write_one(p, s) == SH_OK, "write");
    CHECK(sh_h5_write_shapes(p, two, 2, NULL, &st) == SH_EUSAGE, "unprepared");
    sh_shape **r = NULL;
    int n = 0;
    CHECK(sh_h5_read_shapes(p, &r, &n, &st) == SH_OK && n == 1,
          "old file lost: %s", st.msg);
    sh_h5_free_shapes(r, n);
    sh_h5_free_shapes(NULL, 0);
    CHECK(count_dir_entries() == 1, "temporary files left behind");
    unlink(p);
    sh_shape_free(u);
    sh_shape_free(s);
}

int main(void)
{
    sh_init();
    make_tmpdir();
    RUN(test_roundtrip);
    RUN(test_multiple);
    RUN(test_history_append);
    RUN(test_not_hdf5);
    RUN(test_truncated);
    RUN(test_rejections);
    RUN(test_minimal_foreign);
    RUN(test_write_errors);
    remove_tmpdir();
    CHECK_EXIT();
}
