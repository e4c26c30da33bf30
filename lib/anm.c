/* VCCTL anm files (complex SH coefficients of the radius) and their exact
 * conversion to the paper's real SH surface form (see shdda/io.h and
 * docs/FORMATS.md). */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "shdda/io.h"
#include "shdda/basis.h"
#include "shdda/shape.h"
#include "shdda/status.h"

sh_anm *sh_anm_alloc(int N)
{
    if (N < 0 || N > SH_NMAX)
        return NULL;
    sh_anm *a = calloc(1, sizeof *a);
    if (!a)
        return NULL;
    size_t nc = SH_NCOEF((size_t)N);
    a->re = calloc(nc, sizeof(double));
    a->im = calloc(nc, sizeof(double));
    if (!a->re || !a->im) {
        sh_anm_free(a);
        return NULL;
    }
    a->N = N;
    a->file_degree = N;
    return a;
}

void sh_anm_free(sh_anm *a)
{
    if (!a)
        return;
    free(a->re);
    free(a->im);
    free(a->source);
    free(a);
}

/* ---- reading -------------------------------------------------------------*/

/* Split s (modified in place) into at most max whitespace-separated tokens;
 * returns the number found (max + 1 if there are more). */
static int split_tokens(char *s, char **tok, int max)
{
    int n = 0;
    char *save = NULL;
    for (char *t = strtok_r(s, " \t\r\n\v\f", &save); t;
         t = strtok_r(NULL, " \t\r\n\v\f", &save)) {
        if (n == max)
            return max + 1;
        tok[n++] = t;
    }
    return n;
}

static int parse_int(const char *s, long *v)
{
    char *end;
    errno = 0;
    *v = strtol(s, &end, 10);
    return errno == 0 && end != s && *end == '\0';
}

/* Parses a decimal number; NaN and Inf parse (and are rejected later with a
 * clearer message).  Hexadecimal floats are refused. */
static int parse_double(const char *s, double *v)
{
    char *end;
    const char *p = s;
    if (*p == '+' || *p == '-')
        p++;
    if (p[0] == '0' && (p[1] == 'x' || p[1] == 'X'))
        return 0;
    errno = 0;
    *v = strtod(s, &end);
    if (end == s || *end != '\0')
        return 0;
    /* ERANGE on underflow is harmless (the value is ~0); on overflow the
     * result is +-HUGE_VAL and is reported as infinite. */
    return 1;
}

static const char *nonfinite_name(double v)
{
    return isnan(v) ? "NaN" : "infinite";
}

/* Shorten a line for quoting in a message. */
static void quote_line(const char *line, char *buf, size_t len)
{
    size_t n = strcspn(line, "\r\n");
    if (n > 60)
        n = 60;
    snprintf(buf, len, "%.*s%s", (int)n, line, strlen(line) > n + 1 ? "..." : "");
}

int sh_anm_read(const char *path, int N_trunc, sh_anm **out, sh_status *st)
{
    if (out)
        *out = NULL;
    if (!path || !out)
        return sh_status_set(st, SH_EUSAGE, "sh_anm_read: NULL argument");
    if (N_trunc > SH_NMAX)
        return sh_status_set(st, SH_ERANGE,
                             "degree %d larger than the supported maximum (%d)",
                             N_trunc, SH_NMAX);
    FILE *f = fopen(path, "r");
    if (!f)
        return sh_status_set(st, SH_EIO, "cannot open: %s", strerror(errno));

    const size_t ncmax = SH_NCOEF((size_t)SH_NMAX);
    double *re = malloc(ncmax * sizeof(double));
    double *im = malloc(ncmax * sizeof(double));
    long *where = calloc(ncmax, sizeof(long)); /* line of each (n,m), 0 = absent */
    char *line = NULL;
    size_t cap = 0;
    int rc = SH_OK;
    long lineno = 0, header_line = 0;
    int header_deg = -1, maxn = -1, nread = 0, first = 1;
    sh_anm *a = NULL;

    if (!re || !im || !where) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (;;) {
        errno = 0;
        ssize_t len = getline(&line, &cap, f);
        if (len < 0) {
            if (ferror(f)) {
                rc = sh_status_set(st, SH_EIO, "read error after line %ld: %s",
                                   lineno, strerror(errno ? errno : EIO));
                goto done;
            }
            break;
        }
        lineno++;
        if ((size_t)len != strlen(line)) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "line %ld: NUL byte (not a text file)", lineno);
            goto done;
        }
        char quoted[80];
        quote_line(line, quoted, sizeof quoted);
        char *tok[5];
        int nt = split_tokens(line, tok, 4);
        if (nt == 0)
            continue; /* blank line */
        if (first && nt == 1) {
            long d;
            if (!parse_int(tok[0], &d)) {
                rc = sh_status_set(st, SH_EFORMAT,
                                   "line %ld: malformed degree line '%s' "
                                   "(expected one integer or 'n m re im')",
                                   lineno, quoted);
                goto done;
            }
            if (d < 0 || d > SH_NMAX) {
                rc = sh_status_set(st, SH_ERANGE,
                                   "line %ld: degree %ld outside 0..%d", lineno,
                                   d, SH_NMAX);
                goto done;
            }
            header_deg = (int)d;
            header_line = lineno;
            first = 0;
            continue;
        }
        first = 0;
        if (nt != 4) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "line %ld: malformed line '%s' (%s%d field%s, "
                               "expected 4: n m re im)",
                               lineno, quoted, nt > 4 ? "more than " : "",
                               nt > 4 ? 4 : nt, nt == 1 ? "" : "s");
            goto done;
        }
        long n, m;
        double vr, vi;
        if (!parse_int(tok[0], &n) || !parse_int(tok[1], &m)) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "line %ld: malformed line '%s' (n and m must "
                               "be integers, got '%s' '%s')",
                               lineno, quoted, tok[0], tok[1]);
            goto done;
        }
        int okr = parse_double(tok[2], &vr), oki = parse_double(tok[3], &vi);
        if (!okr || !oki) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "line %ld: malformed number '%.40s' (%s part, "
                               "n=%ld, m=%ld)",
                               lineno, okr ? tok[3] : tok[2],
                               okr ? "imaginary" : "real", n, m);
            goto done;
        }
        if (n < 0 || n > SH_NMAX) {
            rc = sh_status_set(st, n < 0 ? SH_EFORMAT : SH_ERANGE,
                               "line %ld: degree n=%ld outside 0..%d", lineno,
                               n, SH_NMAX);
            goto done;
        }
        if (m < -n || m > n) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "line %ld: order m=%ld outside -n..n (n=%ld)",
                               lineno, m, n);
            goto done;
        }
        if (header_deg >= 0 && n > header_deg) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "line %ld: degree n=%ld larger than the degree "
                               "%d given on line %ld",
                               lineno, n, header_deg, header_line);
            goto done;
        }
        if (!isfinite(vr) || !isfinite(vi)) {
            rc = sh_status_set(st, SH_EINVAL,
                               "line %ld: %s coefficient (n=%ld, m=%ld): '%s'",
                               lineno, nonfinite_name(isfinite(vr) ? vi : vr),
                               n, m, isfinite(vr) ? tok[3] : tok[2]);
            goto done;
        }
        size_t k = SH_IDX((size_t)n, m);
        if (where[k]) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "line %ld: duplicate coefficient (n=%ld, m=%ld), "
                               "first given on line %ld",
                               lineno, n, m, where[k]);
            goto done;
        }
        where[k] = lineno;
        re[k] = vr;
        im[k] = vi;
        if (n > maxn)
            maxn = (int)n;
        nread++;
    }
    if (nread == 0) {
        rc = sh_status_set(st, SH_EFORMAT, "no coefficient lines (%ld lines read)",
                           lineno);
        goto done;
    }
    int fdeg = header_deg >= 0 ? header_deg : maxn;
    /* Every coefficient up to the file's degree must be present: a file cut
     * short (missing lines) is an error, not a silently lower degree. */
    for (int n = 0; n <= fdeg; n++)
        for (int m = n; m >= -n; m--)
            if (!where[SH_IDX(n, m)]) {
                rc = sh_status_set(st, SH_EFORMAT,
                                   "missing coefficient (n=%d, m=%d): %d of %d "
                                   "lines of a degree-%d file present "
                                   "(truncated file?)",
                                   n, m, nread, (fdeg + 1) * (fdeg + 1), fdeg);
                goto done;
            }
    if (N_trunc > fdeg) {
        rc = sh_status_set(st, SH_ERANGE,
                           "degree %d larger than the file's degree (%d)",
                           N_trunc, fdeg);
        goto done;
    }
    int N = N_trunc < 0 ? fdeg : N_trunc;
    a = sh_anm_alloc(N);
    if (!a || !(a->source = strdup(path))) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    a->file_degree = fdeg;
    memcpy(a->re, re, SH_NCOEF((size_t)N) * sizeof(double));
    memcpy(a->im, im, SH_NCOEF((size_t)N) * sizeof(double));

    /* Reality symmetry a_{n,-m} = (-1)^m conj(a_nm), checked over the whole
     * file, relative to the largest |a_nm|.  m = 0: Im a_n0 must vanish. */
    double amax = 0.0;
    size_t ncf = SH_NCOEF((size_t)fdeg);
    for (size_t k = 0; k < ncf; k++)
        amax = fmax(amax, hypot(re[k], im[k]));
    double tol = 1e-9 * amax;
    for (int n = 0; n <= fdeg; n++)
        for (int m = 0; m <= n; m++) {
            size_t kp = SH_IDX(n, m), km = SH_IDX(n, -m);
            double sg = (m & 1) ? -1.0 : 1.0;
            double dev = hypot(re[km] - sg * re[kp], im[km] + sg * im[kp]);
            if (m == 0)
                dev = fabs(im[kp]);
            if (dev > tol) {
                a->sym_warnings++;
                a->sym_maxdev = fmax(a->sym_maxdev, dev);
            }
        }
    sh_status_clear(st);
done:
    if (rc != SH_OK) {
        sh_anm_free(a);
        a = NULL;
    }
    *out = a;
    free(line);
    free(re);
    free(im);
    free(where);
    fclose(f);
    return rc;
}

/* ---- writing -------------------------------------------------------------*/

/* Create a new temporary file next to path (same directory, so rename is
 * atomic); mode 0666 minus umask, like an ordinary output file. */
static FILE *open_temp_beside(const char *path, char *tmp, size_t tmplen)
{
    static unsigned counter = 0;
    for (int attempt = 0; attempt < 100; attempt++) {
        unsigned c;
        #pragma omp atomic capture
        c = counter++;
        int w = snprintf(tmp, tmplen, "%s.tmp.%ld.%u", path, (long)getpid(), c);
        if (w < 0 || (size_t)w >= tmplen) {
            errno = ENAMETOOLONG;
            return NULL;
        }
        int fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd >= 0) {
            FILE *f = fdopen(fd, "w");
            if (!f) {
                int e = errno;
                close(fd);
                unlink(tmp);
                errno = e;
            }
            return f;
        }
        if (errno != EEXIST)
            return NULL;
    }
    return NULL;
}

int sh_anm_write(const char *path, const sh_anm *a, sh_status *st)
{
    if (!path || !a || !a->re || !a->im)
        return sh_status_set(st, SH_EUSAGE, "sh_anm_write: NULL argument");
    if (a->N < 0 || a->N > SH_NMAX)
        return sh_status_set(st, SH_ERANGE, "degree %d outside 0..%d", a->N,
                             SH_NMAX);
    for (int n = 0; n <= a->N; n++)
        for (int m = n; m >= -n; m--) {
            size_t k = SH_IDX(n, m);
            if (!isfinite(a->re[k]) || !isfinite(a->im[k]))
                return sh_status_set(st, SH_EINVAL,
                                     "%s coefficient (n=%d, m=%d)",
                                     nonfinite_name(isfinite(a->re[k]) ?
                                                    a->im[k] : a->re[k]), n, m);
        }
    size_t tl = strlen(path) + 64;
    char *tmp = malloc(tl);
    if (!tmp)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    FILE *f = open_temp_beside(path, tmp, tl);
    if (!f) {
        int rc = sh_status_set(st, SH_EIO, "cannot create a file next to %s: %s",
                               path, strerror(errno));
        free(tmp);
        return rc;
    }
    int ok = 1;
    for (int n = 0; n <= a->N && ok; n++)
        for (int m = n; m >= -n && ok; m--) {
            size_t k = SH_IDX(n, m);
            /* the VCCTL layout; %20.10f keeps 10 decimals (values near 1e10
             * or larger simply widen the field) */
            ok = fprintf(f, "%4d%4d%20.10f%20.10f\n", n, m, a->re[k],
                         a->im[k]) > 0;
        }
    int e = errno;
    if (ok && fflush(f) != 0) {
        ok = 0;
        e = errno;
    }
    if (ok && fsync(fileno(f)) != 0 && errno != EINVAL && errno != EROFS) {
        ok = 0;
        e = errno;
    }
    if (fclose(f) != 0 && ok) {
        ok = 0;
        e = errno;
    }
    if (ok && rename(tmp, path) != 0) {
        ok = 0;
        e = errno;
    }
    int rc = SH_OK;
    if (!ok) {
        unlink(tmp);
        rc = sh_status_set(st, SH_EIO, "cannot write %s: %s", path,
                           strerror(e ? e : EIO));
    } else {
        sh_status_clear(st);
    }
    free(tmp);
    return rc;
}

/* ---- conversion ----------------------------------------------------------*/

void sh_anm_radial_real(const sh_anm *a, double *rc)
{
    for (int n = 0; n <= a->N; n++) {
        rc[SH_IDX(n, 0)] = a->re[SH_IDX(n, 0)];
        for (int m = 1; m <= n; m++) {
            size_t kp = SH_IDX(n, m), km = SH_IDX(n, -m);
            double sg = (m & 1) ? -1.0 : 1.0;
            /* b = (a_nm + (-1)^m conj(a_{n,-m})) / 2 is a_nm for data with
             * the reality symmetry (exactly, in floating point) and gives
             * the real part of r otherwise. */
            double br = 0.5 * (a->re[kp] + sg * a->re[km]);
            double bi = 0.5 * (a->im[kp] - sg * a->im[km]);
            rc[kp] = 2.0 * br;
            rc[km] = -2.0 * bi;
        }
    }
}

/* Name of a shape from its file: basename without a ".dat" suffix. */
static void name_from_path(const char *path, char *name, size_t len)
{
    if (!path || !*path) {
        snprintf(name, len, "anm");
        return;
    }
    const char *b = strrchr(path, '/');
    b = b ? b + 1 : path;
    size_t n = strlen(b);
    if (n > 4 && strcmp(b + n - 4, ".dat") == 0)
        n -= 4;
    if (n == 0) {
        snprintf(name, len, "anm");
        return;
    }
    if (n >= len)
        n = len - 1;
    memcpy(name, b, n);
    name[n] = '\0';
}

int sh_anm_to_shape(const sh_anm *a, sh_shape **out, sh_status *st)
{
    if (out)
        *out = NULL;
    if (!a || !out || !a->re || !a->im)
        return sh_status_set(st, SH_EUSAGE, "sh_anm_to_shape: NULL argument");
    const int N = a->N;
    if (N < 0 || N + 1 > SH_NMAX)
        return sh_status_set(st, SH_ERANGE,
                             "anm degree %d: the converted shape (degree %d) "
                             "would exceed the supported maximum %d",
                             N, N + 1, SH_NMAX);
    for (int k = 0; k < SH_NCOEF(N); k++)
        if (!isfinite(a->re[k]) || !isfinite(a->im[k]))
            return sh_status_set(st, SH_EINVAL, "non-finite anm coefficient "
                                 "(flat index %d)", k);
    const int L = N + 1;
    const int nr = SH_NCOEF(N), nc = SH_NCOEF(L);
    /* The integrand x_d * Y_k (degree <= 2L) is, after the phi sum picks
     * equal |m|, a polynomial of degree <= 2L in cos(theta): K >= L + 1
     * Gauss-Legendre nodes suffice; its phi frequencies are <= 2L, so the
     * trapezoid rule with M > 2L points is exact.  One spare node each. */
    const int K = N + 3, M = 2 * N + 4;
    sh_shape *s = sh_shape_alloc(L);
    double *xg = malloc((size_t)K * sizeof(double));
    double *wg = malloc((size_t)K * sizeof(double));
    double *rc = malloc((size_t)nr * sizeof(double));
    double *Y = malloc((size_t)nc * sizeof(double));
    double *acc = calloc(3 * (size_t)nc, sizeof(double));
    sh_basis_ws *ws = sh_basis_ws_alloc(L);
    int rc_ = SH_OK;
    if (!s || !xg || !wg || !rc || !Y || !acc || !ws) {
        rc_ = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    if ((rc_ = sh_gauss_legendre(K, xg, wg)) != SH_OK) {
        rc_ = sh_status_set(st, rc_, "Gauss-Legendre nodes (%d) failed", K);
        goto done;
    }
    sh_anm_radial_real(a, rc);
    const double dphi = 2.0 * M_PI / M;
    for (int i = 0; i < K; i++) {
        double ct = xg[i], stt = sqrt(fmax(0.0, 1.0 - ct * ct));
        double theta = acos(ct);
        for (int j = 0; j < M; j++) {
            double phi = dphi * j;
            if ((rc_ = sh_basis_eval(L, theta, phi, Y, NULL, NULL, NULL, NULL,
                                     NULL, ws)) != SH_OK) {
                rc_ = sh_status_set(st, rc_, "basis evaluation failed");
                goto done;
            }
            double r = 0.0;
            for (int k = 0; k < nr; k++) /* degree-N bases come first */
                r += rc[k] * Y[k];
            double w = wg[i] * dphi * r;
            double fx = w * stt * cos(phi), fy = w * stt * sin(phi),
                   fz = w * ct;
            for (int k = 0; k < nc; k++) {
                acc[k] += fx * Y[k];
                acc[nc + k] += fy * Y[k];
                acc[2 * nc + k] += fz * Y[k];
            }
        }
    }
    for (int n = 0; n <= L; n++)
        for (int m = -n; m <= n; m++) {
            int k = SH_IDX(n, m);
            double inv = 1.0 / sh_basis_norm2(n, m);
            for (int d = 0; d < 3; d++)
                s->coef[d * nc + k] = acc[d * nc + k] * inv;
        }
    name_from_path(a->source, s->name, sizeof s->name);
    snprintf(s->length_unit, sizeof s->length_unit, "file units");
    if (a->source && !(s->source = strdup(a->source))) {
        rc_ = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    sh_status_clear(st);
done:
    if (rc_ != SH_OK) {
        sh_shape_free(s);
        s = NULL;
    }
    *out = s;
    free(xg);
    free(wg);
    free(rc);
    free(Y);
    free(acc);
    sh_basis_ws_free(ws);
    return rc_;
}
