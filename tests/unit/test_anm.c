/* Tests of the VCCTL anm reader/writer and the exact radial -> xyz
 * conversion (lib/anm.c). */
#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <gsl/gsl_sf_legendre.h>
#include "check.h"
#include "shdda.h"

static char tmpdir[256];

static void make_tmpdir(void)
{
    snprintf(tmpdir, sizeof tmpdir, "/tmp/shdda-test-anm-XXXXXX");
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

static void write_text(const char *path, const char *text, size_t len)
{
    FILE *f = fopen(path, "wb");
    if (!f) {
        perror(path);
        exit(1);
    }
    fwrite(text, 1, len, f);
    fclose(f);
}

static char *slurp(const char *path, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *b = malloc((size_t)n + 1);
    if (b && fread(b, 1, (size_t)n, f) != (size_t)n) {
        free(b);
        b = NULL;
    }
    if (b)
        b[n] = '\0';
    fclose(f);
    if (len)
        *len = (size_t)n;
    return b;
}

static double urand(void) { return rand() / (RAND_MAX + 1.0); }

/* r(theta, phi) straight from the complex a_nm (all m, both signs), through
 * GSL's orthonormal Legendre functions with the Condon-Shortley phase: a
 * path independent of lib/basis.c. */
static double r_complex(const sh_anm *a, double theta, double phi)
{
    size_t nl = gsl_sf_legendre_array_n((size_t)a->N);
    double *P = malloc(nl * sizeof(double));
    gsl_sf_legendre_array_e(GSL_SF_LEGENDRE_SPHARM, (size_t)a->N, cos(theta),
                            -1.0, P);
    double r = 0.0;
    for (int n = 0; n <= a->N; n++)
        for (int m = -n; m <= n; m++) {
            int am = abs(m);
            double p = P[gsl_sf_legendre_array_index((size_t)n, (size_t)am)];
            if (m < 0 && (am & 1))
                p = -p; /* Y_{n,-m} = (-1)^m conj(Y_nm) */
            double c = cos(m * phi), s = sin(m * phi);
            size_t k = SH_IDX(n, m);
            r += p * (a->re[k] * c - a->im[k] * s); /* Re(a Y) */
        }
    free(P);
    return r;
}

/* ------------------------------------------------------------------------ */

static void test_read_full(void)
{
    sh_anm *a = NULL;
    sh_status st;
    int rc = sh_anm_read(SAMPLE_OTTAWA("20001"), -1, &a, &st);
    CHECK(rc == SH_OK, "read: %s", st.msg);
    if (!a)
        return;
    CHECK(a->N == 30 && a->file_degree == 30, "degree %d/%d", a->N,
          a->file_degree);
    CHECK(a->sym_warnings == 0, "sym warnings %d (max %g)", a->sym_warnings,
          a->sym_maxdev);
    /* exact: strtod of the printed digits on both sides */
    CHECK(a->re[0] == 449.6187622068 && a->im[0] == 0.0, "a00");
    CHECK(a->re[SH_IDX(1, 1)] == -4.8117368257 &&
          a->im[SH_IDX(1, 1)] == 11.0779196368, "a11");
    CHECK(a->re[SH_IDX(1, -1)] == 4.8117368257, "a1-1");
    CHECK(a->source && strcmp(a->source, SAMPLE_OTTAWA("20001")) == 0,
          "source");
    sh_anm_free(a);
}

static void test_write_byte_identical(void)
{
    const char *files[] = {SAMPLE_OTTAWA("20001"), SAMPLE_OTTAWA("20002"),
                           SAMPLE_OTTAWA("20013"), SAMPLE_OTTAWA("20039"),
                           SAMPLE_OTTAWA("20066"), SAMPLE_OTTAWA("20072"),
                           SAMPLE_OTTAWA("20076"), SAMPLE_OTTAWA("20088"),
                           SAMPLE_AZ};
    char out[512];
    tmp_path(out, sizeof out, "rewrite.dat");
    for (size_t i = 0; i < sizeof files / sizeof files[0]; i++) {
        sh_anm *a = NULL;
        sh_status st;
        CHECK(sh_anm_read(files[i], -1, &a, &st) == SH_OK, "%s: %s", files[i],
              st.msg);
        if (!a)
            continue;
        CHECK(sh_anm_write(out, a, &st) == SH_OK, "write: %s", st.msg);
        size_t l1 = 0, l2 = 0;
        char *b1 = slurp(files[i], &l1), *b2 = slurp(out, &l2);
        CHECK(b1 && b2 && l1 == l2 && memcmp(b1, b2, l1) == 0,
              "%s: rewritten file differs (%zu vs %zu bytes)", files[i], l1, l2);
        free(b1);
        free(b2);
        sh_anm_free(a);
    }
    unlink(out);
    CHECK(count_dir_entries() == 0, "temporary files left behind");
}

static void test_truncate(void)
{
    sh_anm *a = NULL, *f = NULL;
    sh_status st;
    CHECK(sh_anm_read(SAMPLE_OTTAWA("20001"), 16, &a, &st) == SH_OK, "%s",
          st.msg);
    CHECK(sh_anm_read(SAMPLE_OTTAWA("20001"), -1, &f, &st) == SH_OK, "%s",
          st.msg);
    if (a && f) {
        CHECK(a->N == 16 && a->file_degree == 30, "degree %d/%d", a->N,
              a->file_degree);
        CHECK(memcmp(a->re, f->re, SH_NCOEF(16) * sizeof(double)) == 0 &&
              memcmp(a->im, f->im, SH_NCOEF(16) * sizeof(double)) == 0,
              "truncated values differ");
    }
    sh_anm_free(a);
    sh_anm_free(f);
    a = NULL;
    int rc = sh_anm_read(SAMPLE_OTTAWA("20001"), 31, &a, &st);
    CHECK(rc == SH_ERANGE && !a, "N=31: rc %d", rc);
    CHECK(strstr(st.msg, "31") && strstr(st.msg, "30"), "message '%s'", st.msg);
    CHECK(sh_anm_read(SAMPLE_OTTAWA("20001"), 0, &a, &st) == SH_OK && a &&
          a->N == 0, "N=0");
    sh_anm_free(a);
}

/* A header line with the degree, lines in reverse order, blank lines,
 * tabs: same values as the plain layout. */
static void test_header_and_order(void)
{
    sh_anm *ref = NULL, *a = NULL;
    sh_status st;
    char p[512], q[512];
    CHECK(sh_anm_read(SAMPLE_OTTAWA("20002"), 3, &ref, &st) == SH_OK, "%s",
          st.msg);
    if (!ref)
        return;
    tmp_path(p, sizeof p, "deg3.dat");
    CHECK(sh_anm_write(p, ref, &st) == SH_OK, "%s", st.msg);
    char *txt = slurp(p, NULL);
    /* reverse the 16 lines */
    char *lines[16];
    int nl = 0;
    for (char *s = strtok(txt, "\n"); s && nl < 16; s = strtok(NULL, "\n"))
        lines[nl++] = s;
    CHECK(nl == 16, "%d lines", nl);
    char buf[4096] = "  3  \n\n";
    for (int i = nl - 1; i >= 0; i--) {
        strcat(buf, lines[i]);
        strcat(buf, i == 5 ? "\n\t\n" : "\n");
    }
    /* one line with tabs and a missing final newline is fine */
    buf[strlen(buf) - 1] = '\0';
    tmp_path(q, sizeof q, "deg3-rev.dat");
    write_text(q, buf, strlen(buf));
    CHECK(sh_anm_read(q, -1, &a, &st) == SH_OK, "reversed: %s", st.msg);
    if (a) {
        CHECK(a->N == 3 && a->file_degree == 3, "degree %d", a->N);
        CHECK(memcmp(a->re, ref->re, 16 * sizeof(double)) == 0 &&
              memcmp(a->im, ref->im, 16 * sizeof(double)) == 0, "values");
    }
    sh_anm_free(a);
    a = NULL;
    /* tabs as separators */
    write_text(q, "0\t0\t1.5\t0\n", 10);
    CHECK(sh_anm_read(q, -1, &a, &st) == SH_OK && a && a->re[0] == 1.5,
          "tabs: %s", st.msg);
    sh_anm_free(a);
    free(txt);
    sh_anm_free(ref);
    unlink(p);
    unlink(q);
}

/* A valid degree-2 file, 9 lines, as a base for corrupt variants. */
static const char *base2[9] = {
    "   0   0      449.6187622068        0.0000000000",
    "   1   1       -4.8117368257       11.0779196368",
    "   1   0       12.3128295797        0.0000000000",
    "   1  -1        4.8117368257       11.0779196368",
    "   2   2       38.4324406308       42.8262323968",
    "   2   1        1.2500000000        2.5000000000",
    "   2   0       -3.0000000000        0.0000000000",
    "   2  -1       -1.2500000000        2.5000000000",
    "   2  -2       38.4324406308      -42.8262323968"};

/* Build a file from base2 with line `repl` (1-based; 0 = none) replaced by
 * `text` (NULL = deleted), `header` prepended if non-NULL, and keeping only
 * the first `keep` lines. */
static void build(const char *path, const char *header, int repl,
                  const char *text, int keep)
{
    char buf[4096] = "";
    if (header) {
        strcat(buf, header);
        strcat(buf, "\n");
    }
    for (int i = 0; i < keep; i++) {
        if (i + 1 == repl) {
            if (text) {
                strcat(buf, text);
                strcat(buf, "\n");
            }
        } else {
            strcat(buf, base2[i]);
            strcat(buf, "\n");
        }
    }
    write_text(path, buf, strlen(buf));
}

static void expect_fail(const char *what, const char *path, int code,
                        const char *s1, const char *s2)
{
    sh_anm *a = (sh_anm *)1;
    sh_status st;
    int rc = sh_anm_read(path, -1, &a, &st);
    if (getenv("SH_TEST_VERBOSE"))
        fprintf(stderr, "  %s: %s\n", what, st.msg);
    CHECK(rc == code && st.code == code, "%s: rc %d (want %d): %s", what, rc,
          code, st.msg);
    CHECK(a == NULL, "%s: *out not NULL", what);
    CHECK(!s1 || strstr(st.msg, s1), "%s: message '%s' lacks '%s'", what,
          st.msg, s1);
    CHECK(!s2 || strstr(st.msg, s2), "%s: message '%s' lacks '%s'", what,
          st.msg, s2);
}

static void test_errors(void)
{
    char p[512];
    tmp_path(p, sizeof p, "bad.dat");
    sh_anm *a = NULL;
    sh_status st;
    build(p, NULL, 0, NULL, 9);
    CHECK(sh_anm_read(p, -1, &a, &st) == SH_OK && a && a->N == 2 &&
          a->sym_warnings == 0, "base file: %s", st.msg);
    sh_anm_free(a);

    build(p, NULL, 3, "   1   0  abc  0.0", 9);
    expect_fail("malformed", p, SH_EFORMAT, "line 3:", "abc");
    build(p, NULL, 3, "   1   0  nan  0.0", 9);
    expect_fail("NaN", p, SH_EINVAL, "line 3: NaN", "(n=1, m=0)");
    build(p, NULL, 4, "   1  -1  1.0  -inf", 9);
    expect_fail("Inf", p, SH_EINVAL, "line 4: infinite", "(n=1, m=-1)");
    build(p, NULL, 4, "   1  -1  1.0  1e999", 9);
    expect_fail("overflow", p, SH_EINVAL, "line 4: infinite", "1e999");
    build(p, NULL, 5, "   2   2  1.0", 9);
    expect_fail("3 fields", p, SH_EFORMAT, "line 5:", "3 fields");
    build(p, NULL, 5, "   2   2  1.0 2.0 3.0", 9);
    expect_fail("5 fields", p, SH_EFORMAT, "line 5:", "more than 4");
    build(p, NULL, 2, "   1.5   1  1.0 2.0", 9);
    expect_fail("non-integer n", p, SH_EFORMAT, "line 2:", "1.5");
    build(p, NULL, 2, "   1   1  0x1p3 2.0", 9);
    expect_fail("hex float", p, SH_EFORMAT, "line 2:", "0x1p3");
    build(p, NULL, 2, "   1   2  1.0 2.0", 9);
    expect_fail("|m| > n", p, SH_EFORMAT, "line 2:", "m=2");
    build(p, NULL, 2, "  -1   0  1.0 2.0", 9);
    expect_fail("n < 0", p, SH_EFORMAT, "line 2:", "n=-1");
    build(p, NULL, 2, " 101   0  1.0 2.0", 9);
    expect_fail("n > NMAX", p, SH_ERANGE, "line 2:", "n=101");
    build(p, NULL, 9, base2[2], 9);
    expect_fail("duplicate", p, SH_EFORMAT, "line 9: duplicate",
                "first given on line 3");
    build(p, NULL, 3, NULL, 9);
    expect_fail("missing", p, SH_EFORMAT, "missing coefficient", "(n=1, m=0)");
    build(p, NULL, 0, NULL, 6);
    expect_fail("truncated", p, SH_EFORMAT, "missing coefficient", "(n=2, m=0)");
    build(p, "1", 0, NULL, 9);
    expect_fail("header too small", p, SH_EFORMAT, "line 6: degree n=2",
                "degree 1 given on line 1");
    build(p, "3", 0, NULL, 9);
    expect_fail("header too large", p, SH_EFORMAT, "missing coefficient",
                "(n=3, m=3)");
    build(p, "x", 0, NULL, 9);
    expect_fail("bad header", p, SH_EFORMAT, "line 1:", "'x'");
    build(p, NULL, 4, "2", 9);
    expect_fail("degree line not first", p, SH_EFORMAT, "line 4:", "1 field,");
    write_text(p, "", 0);
    expect_fail("empty", p, SH_EFORMAT, "no coefficient lines", NULL);
    write_text(p, "   0   0 1.0\0 0.0\n", 18);
    expect_fail("NUL byte", p, SH_EFORMAT, "line 1:", "NUL");
    tmp_path(p, sizeof p, "does-not-exist.dat");
    expect_fail("missing file", p, SH_EIO, "No such file", NULL);
    tmp_path(p, sizeof p, "bad.dat");

    /* a real file cut short: the first 500 of 961 lines (n = 22 is partly
     * there: 22^2 = 484 lines before it) */
    size_t len;
    char *txt = slurp(SAMPLE_OTTAWA("20001"), &len);
    size_t cut = 0;
    for (int nl = 0; cut < len && nl < 500; cut++)
        if (txt[cut] == '\n')
            nl++;
    write_text(p, txt, cut);
    expect_fail("real truncated", p, SH_EFORMAT, "missing coefficient",
                "(n=22, m=6)");
    /* and cut in the middle of a line */
    write_text(p, txt, cut + 20);
    expect_fail("cut mid-line", p, SH_EFORMAT, "line 501:", "3 fields");
    free(txt);
    unlink(p);
}

static void test_symmetry_warning(void)
{
    char p[512];
    tmp_path(p, sizeof p, "asym.dat");
    sh_anm *a = NULL;
    sh_status st;
    /* (2,-1) should be (-1)^1 conj(a_21) = (-1.25, 2.5); make Re -1.26 */
    build(p, NULL, 8, "   2  -1       -1.2600000000        2.5000000000", 9);
    CHECK(sh_anm_read(p, -1, &a, &st) == SH_OK && a, "read: %s", st.msg);
    if (a) {
        CHECK(a->sym_warnings == 1, "warnings %d", a->sym_warnings);
        /* the deviation is the 0.01 edit, up to decimal->binary rounding */
        CHECK_CLOSE(a->sym_maxdev, 0.01, 1e-12, "sym_maxdev");
        /* the real part of r is kept: rc(2,1) = Re(a21 - conj(a2-1)) */
        double rc[9];
        sh_anm_radial_real(a, rc);
        /* 1e-15: a few roundings of numbers of size ~2.5 */
        CHECK_CLOSE(rc[SH_IDX(2, 1)], 1.25 + 1.26, 1e-15, "rc(2,1)");
        CHECK_CLOSE(rc[SH_IDX(2, -1)], -2.0 * 2.5, 1e-15, "rc(2,-1)");
    }
    sh_anm_free(a);
    a = NULL;
    /* m = 0 with an imaginary part: tolerated, counted */
    build(p, NULL, 7, "   2   0       -3.0000000000        0.5000000000", 9);
    CHECK(sh_anm_read(p, -1, &a, &st) == SH_OK && a, "read: %s", st.msg);
    if (a) {
        CHECK(a->sym_warnings == 1, "m=0 warnings %d", a->sym_warnings);
        CHECK(a->sym_maxdev == 0.5, "m=0 maxdev %g", a->sym_maxdev);
    }
    sh_anm_free(a);
    unlink(p);
}

static void test_radial_real(void)
{
    sh_anm *a = NULL;
    sh_status st;
    CHECK(sh_anm_read(SAMPLE_OTTAWA("20013"), -1, &a, &st) == SH_OK, "%s",
          st.msg);
    if (!a)
        return;
    int N = a->N, nc = SH_NCOEF(N);
    double *rc = malloc(nc * sizeof(double)), *Y = malloc(nc * sizeof(double));
    sh_anm_radial_real(a, rc);
    CHECK(rc[0] == a->re[0], "rc00");
    CHECK(rc[SH_IDX(1, 1)] == 2 * a->re[SH_IDX(1, 1)] &&
          rc[SH_IDX(1, -1)] == -2 * a->im[SH_IDX(1, 1)], "rc(1,+-1)");
    sh_basis_ws *ws = sh_basis_ws_alloc(N);
    double scale = a->re[0] / sqrt(4 * M_PI), maxerr = 0;
    srand(7);
    for (int i = 0; i < 500; i++) {
        double th = acos(2 * urand() - 1), ph = 2 * M_PI * urand();
        sh_basis_eval(N, th, ph, Y, NULL, NULL, NULL, NULL, NULL, ws);
        double r = 0;
        for (int k = 0; k < nc; k++)
            r += rc[k] * Y[k];
        maxerr = fmax(maxerr, fabs(r - r_complex(a, th, ph)));
    }
    /* two sums of 961 terms of size <= a00*Y00 each, in different orders:
     * rounding ~1e-14 relative; 1e-12 leaves margin but catches any sign or
     * normalisation slip (those are O(1)) */
    CHECK(maxerr <= 1e-12 * scale, "max |r_real - r_complex| = %g (scale %g)",
          maxerr, scale);
    sh_basis_ws_free(ws);
    free(rc);
    free(Y);
    sh_anm_free(a);
}

/* The converted shape reproduces r*u at random points. */
static void check_conversion(const char *file, int N)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    CHECK(sh_anm_read(file, N, &a, &st) == SH_OK, "%s: %s", file, st.msg);
    if (!a)
        return;
    CHECK(sh_anm_to_shape(a, &s, &st) == SH_OK && s, "convert: %s", st.msg);
    if (!s) {
        sh_anm_free(a);
        return;
    }
    CHECK(s->N == a->N + 1 && s->nc == SH_NCOEF(a->N + 1), "degree %d", s->N);
    sh_basis_ws *ws = sh_basis_ws_alloc(s->N);
    double scale = a->re[0] / sqrt(4 * M_PI), maxerr = 0;
    srand(11);
    for (int i = 0; i < 2000; i++) {
        double th = acos(2 * urand() - 1), ph = 2 * M_PI * urand();
        if (i < 2) /* the poles too */
            th = i ? M_PI : 0.0;
        sh_surf_point pt;
        sh_coef_eval(s->N, s->coef, th, ph, 0, &pt, ws);
        double r = r_complex(a, th, ph);
        double u[3] = {sin(th) * cos(ph), sin(th) * sin(ph), cos(th)};
        for (int d = 0; d < 3; d++)
            maxerr = fmax(maxerr, fabs(pt.x[d] - r * u[d]));
    }
    /* quadrature projection of a band-limited product is exact; what is
     * left is rounding of ~1000-term sums of terms <= a00*Y00: ~1e-14
     * relative.  Any truncation error would be >= 1e-6 */
    if (getenv("SH_TEST_VERBOSE"))
        fprintf(stderr, "  %s N=%d: max |x - r u| / (a00 Y00) = %.2g\n", file,
                N, maxerr / scale);
    CHECK(maxerr <= 1e-12 * scale, "%s N=%d: max |x - r u| = %g (scale %g)",
          file, N, maxerr, scale);
    sh_basis_ws_free(ws);
    sh_shape_free(s);
    sh_anm_free(a);
}

static void test_to_shape_exact(void)
{
    check_conversion(SAMPLE_OTTAWA("20001"), 16);
    check_conversion(SAMPLE_OTTAWA("20001"), 30);
    check_conversion(SAMPLE_OTTAWA("20088"), 24);
    check_conversion(SAMPLE_AZ, -1);
    check_conversion(SAMPLE_AZ, 0); /* a sphere: degree-1 x, y, z */
}

static void test_to_shape_meta(void)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    CHECK(sh_anm_read(SAMPLE_OTTAWA("20001"), 5, &a, &st) == SH_OK, "%s",
          st.msg);
    if (!a)
        return;
    CHECK(sh_anm_to_shape(a, &s, &st) == SH_OK && s, "%s", st.msg);
    if (s) {
        CHECK(strcmp(s->name, "Ottawa-sand-anm-20001") == 0, "name '%s'",
              s->name);
        CHECK(strcmp(s->length_unit, "file units") == 0, "unit '%s'",
              s->length_unit);
        CHECK(s->source && strcmp(s->source, SAMPLE_OTTAWA("20001")) == 0,
              "source");
        CHECK(!s->prepared, "must not be prepared");
    }
    sh_shape_free(s);
    /* built in memory: no source, generic name */
    sh_anm *b = sh_anm_alloc(0);
    CHECK(b != NULL, "alloc");
    if (b) {
        b->re[0] = 2.0 * sqrt(4 * M_PI); /* sphere of radius 2 */
        s = NULL;
        CHECK(sh_anm_to_shape(b, &s, &st) == SH_OK && s, "%s", st.msg);
        if (s) {
            CHECK(strcmp(s->name, "anm") == 0 && s->source == NULL, "name");
            /* x = 2 sin t cos p = 2 * Y_1^1 / K_1^1 * (-1), K_1^1 =
             * sqrt(3/(8 pi)); 1e-14: rounding of an exact projection */
            double K11 = sqrt(3 / (8 * M_PI)), K10 = sqrt(3 / (4 * M_PI));
            CHECK_CLOSE(s->coef[SH_IDX(1, 1)], -2.0 / K11, 1e-14, "cx(1,1)");
            CHECK_CLOSE(s->coef[s->nc + SH_IDX(1, -1)], -2.0 / K11, 1e-14,
                        "cy(1,-1)");
            CHECK_CLOSE(s->coef[2 * s->nc + SH_IDX(1, 0)], 2.0 / K10, 1e-14,
                        "cz(1,0)");
        }
        sh_shape_free(s);
    }
    sh_anm_free(b);
    /* degree limit: N + 1 must fit */
    b = sh_anm_alloc(SH_NMAX);
    s = (sh_shape *)1;
    CHECK(b && sh_anm_to_shape(b, &s, &st) == SH_ERANGE && s == NULL,
          "N = NMAX must be refused");
    sh_anm_free(b);
    sh_anm_free(a);
    sh_anm_free(NULL);
}

static void check_volume(const char *file, int N, double V, double S)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    CHECK(sh_anm_read(file, N, &a, &st) == SH_OK, "%s", st.msg);
    if (a && sh_anm_to_shape(a, &s, &st) == SH_OK) {
        CHECK(sh_shape_prepare(s, &st) == SH_OK, "prepare: %s", st.msg);
        /* SOURCE.md prints V to 7 digits (half a unit: 5e-7 relative) */
        CHECK(fabs(s->mass.volume - V) <= 1e-6 * V, "%s N=%d: V %.7g vs %.7g",
              file, N, s->mass.volume, V);
        /* SOURCE.md: S tabulated to 7 digits, converged to ~1e-5 */
        CHECK(fabs(s->mass.area - S) <= 1e-4 * S, "%s N=%d: S %.7g vs %.7g",
              file, N, s->mass.area, S);
    } else {
        CHECK(0, "convert: %s", st.msg);
    }
    sh_shape_free(s);
    sh_anm_free(a);
}

static void test_to_shape_volume(void)
{
    check_volume(SAMPLE_OTTAWA("20001"), 16, 1.016771e7, 2.975669e5);
    check_volume(SAMPLE_OTTAWA("20002"), 16, 2.617213e7, 5.048239e5);
    check_volume(SAMPLE_OTTAWA("20039"), 30, 5.284608e7, 7.524603e5);
    check_volume(SAMPLE_OTTAWA("20072"), 20, 4.918265e5, 4.278388e4);
}

static void test_write_errors(void)
{
    char p[512];
    sh_status st;
    sh_anm *a = sh_anm_alloc(1);
    if (!a) {
        CHECK(0, "alloc");
        return;
    }
    a->re[0] = 1.0;
    CHECK(sh_anm_write("/nonexistent-dir-shdda/x.dat", a, &st) == SH_EIO,
          "missing dir");
    CHECK(strstr(st.msg, "/nonexistent-dir-shdda/x.dat") != NULL, "msg '%s'",
          st.msg);
    tmp_path(p, sizeof p, "nan.dat");
    a->im[SH_IDX(1, -1)] = NAN;
    CHECK(sh_anm_write(p, a, &st) == SH_EINVAL && strstr(st.msg, "n=1, m=-1"),
          "NaN: %s", st.msg);
    CHECK(access(p, F_OK) != 0, "file written despite the error");
    CHECK(count_dir_entries() == 0, "temporary files left behind");
    /* replacing an existing file */
    a->im[SH_IDX(1, -1)] = 0.0;
    write_text(p, "old\n", 4);
    CHECK(sh_anm_write(p, a, &st) == SH_OK, "%s", st.msg);
    char *t = slurp(p, NULL);
    CHECK(t && strncmp(t, "   0   0        1.0000000000        0.0000000000\n",
                       48) == 0, "content '%s'", t ? t : "(null)");
    free(t);
    CHECK(count_dir_entries() == 1, "temporary files left behind");
    unlink(p);
    sh_anm_free(a);
}

int main(void)
{
    make_tmpdir();
    RUN(test_read_full);
    RUN(test_write_byte_identical);
    RUN(test_truncate);
    RUN(test_header_and_order);
    RUN(test_errors);
    RUN(test_symmetry_warning);
    RUN(test_radial_real);
    RUN(test_to_shape_exact);
    RUN(test_to_shape_meta);
    RUN(test_to_shape_volume);
    RUN(test_write_errors);
    remove_tmpdir();
    CHECK_EXIT();
}
