/* lib/fit.c -- least-squares and quadrature fits of SH-body surfaces to
 * meshes and point clouds, their diagnostics, and the shape file's "fit"
 * group (see shdda/fit.h, docs/FIT.md). */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include <lapacke.h>
#include <gsl/gsl_cblas.h>
#include <hdf5.h>
#include "shdda/fit.h"
#include "shdda/basis.h"
#include "shdda/io.h"

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

const char *sh_fit_method_name(int m)
{
    switch (m) {
    case SH_FIT_NORMAL: return "normal";
    case SH_FIT_QR: return "qr";
    case SH_FIT_SVD: return "svd";
    case SH_FIT_QUADRATURE: return "quadrature";
    }
    return NULL;
}

int sh_fit_method_id(const char *name)
{
    for (int m = 0; m < 4; m++)
        if (name && strcmp(name, sh_fit_method_name(m)) == 0)
            return m;
    return -1;
}

void sh_fit_opts_default(sh_fit_opts *o)
{
    memset(o, 0, sizeof *o);
    o->N = 15;
    o->method = SH_FIT_NORMAL;
    o->lambda = 0.0;
    o->target_error = 0.0;
    o->nmax = 30;
    o->nsamples = 0;
    o->max_nonstar = 0.01;
    o->diag_grid = 96;
}

/* ---- least squares ------------------------------------------------------ */

static double penalty(int k)
{
    int n = (int)floor(sqrt((double)k) + 1e-9);
    int m = k - n * n - n;
    double l = (double)n * (n + 1);
    return l * l * sh_basis_norm2(n, m);
}

int sh_fit_lsq(int N, size_t n, const double *theta, const double *phi,
               const double *xyz, const double *w, int method, double lambda,
               double *coef, int *rank, sh_status *st)
{
    sh_init();
    if (N < 0 || N > SH_NMAX)
        return sh_status_set(st, SH_ERANGE, "degree %d outside 0..%d", N,
                             SH_NMAX);
    if (method < SH_FIT_NORMAL || method > SH_FIT_SVD)
        return sh_status_set(st, SH_EUSAGE, "sh_fit_lsq: method %d is not "
                             "a least-squares method", method);
    if (!(lambda >= 0) || !isfinite(lambda))
        return sh_status_set(st, SH_EINVAL, "Tikhonov weight %g is not a "
                             "non-negative number", lambda);
    const int nc = SH_NCOEF(N);
    if (n < (size_t)nc && lambda == 0)
        return sh_status_set(st, SH_EINVAL, "%zu samples are too few for "
                             "degree %d (needs at least (N+1)^2 = %d)", n, N,
                             nc);
    double W = 0;
    for (size_t i = 0; i < n; i++) {
        double wi = w ? w[i] : 1.0;
        if (!isfinite(theta[i]) || !isfinite(phi[i]) || !isfinite(xyz[3 * i])
            || !isfinite(xyz[3 * i + 1]) || !isfinite(xyz[3 * i + 2]) ||
            !(wi >= 0) || !isfinite(wi))
            return sh_status_set(st, SH_EINVAL, "sample %zu is not finite "
                                 "(or has a negative weight)", i);
        W += wi;
    }
    if (!(W > 0))
        return sh_status_set(st, SH_EINVAL, "all sample weights are zero");
    const double lam = lambda * W / (4 * M_PI);
    sh_basis_ws *bws = sh_basis_ws_alloc(N);
    double *Y = malloc((size_t)nc * sizeof *Y);
    int rc = SH_OK;
    if (!bws || !Y) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto out0;
    }
    if (rank)
        *rank = nc;
    if (method == SH_FIT_NORMAL) {
        /* G = A^T W A and B = A^T W X by the system BLAS (dsyrk/dgemm),
         * samples in chunks of CS: each chunk's sqrt(w)-scaled basis values
         * form the row-major CS x nc matrix At (sample-major, so each
         * sample's basis row is written contiguously). */
        enum { CS = 1024 };
        double *At = malloc((size_t)nc * CS * sizeof(double));
        double *Xt = malloc((size_t)CS * 3 * sizeof(double));
        double *G = calloc((size_t)nc * nc, sizeof(double));
        double *B = calloc(3 * (size_t)nc, sizeof(double));
        if (!At || !Xt || !G || !B) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto outn;
        }
        for (size_t s0 = 0; s0 < n; s0 += CS) {
            size_t cs = n - s0 < CS ? n - s0 : CS;
            for (size_t ls = 0; ls < cs; ls++) {
                size_t s = s0 + ls;
                sh_basis_eval(N, theta[s], phi[s], Y, NULL, NULL, NULL,
                              NULL, NULL, bws);
                double sw = sqrt(w ? w[s] : 1.0);
                double *row = At + ls * (size_t)nc;
                for (int k = 0; k < nc; k++)
                    row[k] = sw * Y[k];
                for (int d = 0; d < 3; d++)
                    Xt[ls * 3 + d] = sw * xyz[3 * s + d];
            }
            cblas_dsyrk(CblasRowMajor, CblasUpper, CblasTrans, nc, (int)cs,
                        1.0, At, nc, 1.0, G, nc);
            cblas_dgemm(CblasRowMajor, CblasTrans, CblasNoTrans, nc, 3,
                        (int)cs, 1.0, At, nc, Xt, 3, 1.0, B, 3);
        }
        for (int k = 0; k < nc; k++)
            G[(size_t)k * nc + k] += lam * penalty(k);
        /* row-major upper == column-major lower */
        lapack_int info = LAPACKE_dposv(LAPACK_ROW_MAJOR, 'U', nc, 3, G, nc,
                                        B, 3);
        if (info != 0) {
            rc = sh_status_set(st, SH_EINVAL, "normal equations of degree %d "
                               "are singular (%zu samples; LAPACK dposv info "
                               "%d): use more samples, a lower degree or "
                               "Tikhonov regularisation", N, n, (int)info);
            goto outn;
        }
        for (int k = 0; k < nc; k++)
            for (int d = 0; d < 3; d++)
                coef[d * nc + k] = B[k * 3 + d];
outn:
        free(At);
        free(Xt);
        free(G);
        free(B);
    } else {
        size_t rows = n + (lam > 0 ? (size_t)nc : 0);
        double *A = calloc(rows * (size_t)nc, sizeof(double));
        double *B = calloc(rows * 3, sizeof(double));
        double *S = malloc((size_t)nc * sizeof(double));
        if (!A || !B || !S) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto outq;
        }
        for (size_t s = 0; s < n; s++) {
            sh_basis_eval(N, theta[s], phi[s], Y, NULL, NULL, NULL, NULL,
                          NULL, bws);
            double sw = sqrt(w ? w[s] : 1.0);
            for (int k = 0; k < nc; k++)
                A[s + (size_t)k * rows] = sw * Y[k];
            for (int d = 0; d < 3; d++)
                B[s + (size_t)d * rows] = sw * xyz[3 * s + d];
        }
        if (lam > 0)
            for (int k = 0; k < nc; k++)
                A[n + k + (size_t)k * rows] = sqrt(lam * penalty(k));
        lapack_int info, rk = nc;
        if (method == SH_FIT_QR)
            info = LAPACKE_dgels(LAPACK_COL_MAJOR, 'N', (lapack_int)rows, nc,
                                 3, A, (lapack_int)rows, B, (lapack_int)rows);
        else
            info = LAPACKE_dgelsd(LAPACK_COL_MAJOR, (lapack_int)rows, nc, 3,
                                  A, (lapack_int)rows, B, (lapack_int)rows,
                                  S, 1e-13, &rk);
        if (info != 0) {
            rc = sh_status_set(st, SH_EINVAL, "least squares of degree %d "
                               "failed (%zu samples; LAPACK %s info %d)", N,
                               n, method == SH_FIT_QR ? "dgels" : "dgelsd",
                               (int)info);
            goto outq;
        }
        if (rank)
            *rank = (int)rk;
        for (int k = 0; k < nc; k++)
            for (int d = 0; d < 3; d++)
                coef[d * nc + k] = B[k + (size_t)d * rows];
outq:
        free(A);
        free(B);
        free(S);
    }
    if (rc == SH_OK)
        sh_status_clear(st);
out0:
    sh_basis_ws_free(bws);
    free(Y);
    return rc;
}

/* ---- quadrature ----------------------------------------------------------*/

void sh_fit_quad_size(int L, int *K, int *M)
{
    *K = 2 * L + 2;
    *M = 4 * L + 4;
}

int sh_fit_quad_project(int L, int K, int M, const double *r,
                        const double c[3], double *coef, double *rc_out,
                        sh_status *st)
{
    if (L < 0 || L + 1 > SH_NMAX)
        return sh_status_set(st, SH_ERANGE, "radial degree %d outside 0..%d",
                             L, SH_NMAX - 1);
    if (K < L + 1 || M < 2 * L + 1)
        return sh_status_set(st, SH_EUSAGE, "quadrature grid %d x %d too "
                             "small for degree %d", K, M, L);
    const int nr = SH_NCOEF(L);
    double *x = malloc((size_t)K * sizeof *x), *wg = malloc((size_t)K * sizeof *wg);
    double *Y = malloc((size_t)nr * sizeof *Y);
    double *acc = calloc((size_t)nr, sizeof *acc);
    sh_basis_ws *ws = sh_basis_ws_alloc(L);
    sh_anm *a = sh_anm_alloc(L);
    sh_shape *s = NULL;
    int rc = SH_OK;
    if (!x || !wg || !Y || !acc || !ws || !a) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    if ((rc = sh_gauss_legendre(K, x, wg)) != SH_OK) {
        rc = sh_status_set(st, rc, "Gauss-Legendre nodes (%d) failed", K);
        goto done;
    }
    const double dphi = 2 * M_PI / M;
    for (int i = 0; i < K; i++) {
        double th = acos(x[i]);
        for (int j = 0; j < M; j++) {
            double v = r[(size_t)i * M + j];
            if (!isfinite(v)) {
                rc = sh_status_set(st, SH_EINVAL, "radius sample (%d, %d) is "
                                   "not finite", i, j);
                goto done;
            }
            sh_basis_eval(L, th, dphi * j, Y, NULL, NULL, NULL, NULL, NULL, ws);
            double f = v * wg[i] * dphi;
            for (int k = 0; k < nr; k++)
                acc[k] += f * Y[k];
        }
    }
    for (int n = 0; n <= L; n++)
        for (int m = -n; m <= n; m++)
            acc[SH_IDX(n, m)] /= sh_basis_norm2(n, m);
    if (rc_out)
        memcpy(rc_out, acc, (size_t)nr * sizeof *acc);
    /* real radial coefficients -> complex a_nm (inverse of
     * sh_anm_radial_real), then the exact conversion of sh_anm_to_shape */
    for (int n = 0; n <= L; n++) {
        a->re[SH_IDX(n, 0)] = acc[SH_IDX(n, 0)];
        a->im[SH_IDX(n, 0)] = 0;
        for (int m = 1; m <= n; m++) {
            double cr = 0.5 * acc[SH_IDX(n, m)], ci = -0.5 * acc[SH_IDX(n, -m)];
            double sg = (m & 1) ? -1.0 : 1.0;
            a->re[SH_IDX(n, m)] = cr;
            a->im[SH_IDX(n, m)] = ci;
            a->re[SH_IDX(n, -m)] = sg * cr;
            a->im[SH_IDX(n, -m)] = -sg * ci;
        }
    }
    if ((rc = sh_anm_to_shape(a, &s, st)) != SH_OK)
        goto done;
    {
        const int nc = SH_NCOEF(L + 1);
        memcpy(coef, s->coef, 3 * (size_t)nc * sizeof(double));
        for (int d = 0; d < 3; d++)
            coef[d * nc] += c[d] * sqrt(4 * M_PI); /* Y_00 = 1/sqrt(4 pi) */
    }
    sh_status_clear(st);
done:
    free(x);
    free(wg);
    free(Y);
    free(acc);
    sh_basis_ws_free(ws);
    sh_anm_free(a);
    sh_shape_free(s);
    return rc;
}

/* ---- ray casting -----------------------------------------------------------*/

struct sh_raycaster {
    const sh_mesh *m;
    double c[3];
    int gt, gp;         /* theta, phi bins */
    int *start, *idx;   /* CSR of triangles per bin */
    double scale;
};

static void dir_angles(const double u[3], double *th, double *ph)
{
    double r = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    double z = u[2] / r;
    if (z > 1) z = 1;
    if (z < -1) z = -1;
    *th = acos(z);
    double p = atan2(u[1], u[0]);
    if (p < 0)
        p += 2 * M_PI;
    if (p >= 2 * M_PI)
        p = 0;
    *ph = p;
}

/* bins covered by triangle t: calls fn(bin) for each (twice-pass CSR) */
static void tri_bins(const sh_raycaster *rc, int t, int *cnt, int *fill,
                     int *pos)
{
    const sh_mesh *m = rc->m;
    double d[3][3], s[3] = {0, 0, 0};
    for (int a = 0; a < 3; a++) {
        const double *p = m->v + 3 * (size_t)m->t[3 * t + a];
        double l = 0;
        for (int e = 0; e < 3; e++) {
            d[a][e] = p[e] - rc->c[e];
            l += d[a][e] * d[a][e];
        }
        l = sqrt(l);
        if (l == 0)
            l = 1; /* a vertex at the centre: the full sphere below */
        for (int e = 0; e < 3; e++) {
            d[a][e] /= l;
            s[e] += d[a][e];
        }
    }
    double ls = sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    double alpha = M_PI;
    if (ls > 1e-9) {
        alpha = 0;
        for (int a = 0; a < 3; a++) {
            double cd = (d[a][0] * s[0] + d[a][1] * s[1] + d[a][2] * s[2]) / ls;
            if (cd > 1) cd = 1;
            if (cd < -1) cd = -1;
            double an = acos(cd);
            if (an > alpha)
                alpha = an;
        }
        alpha += 1e-7;
    }
    int i0 = 0, i1 = rc->gt - 1, full = 1;
    double thc = 0, phc = 0, dph = M_PI;
    if (alpha < M_PI / 2) {
        dir_angles(s, &thc, &phc);
        double t0 = thc - alpha, t1 = thc + alpha;
        if (t0 > 0 && t1 < M_PI) {
            full = 0;
            double sa = sin(alpha) / sin(thc);
            dph = sa >= 1 ? M_PI : asin(sa) + 1e-7;
            if (dph >= M_PI)
                full = 1;
        }
        if (t0 < 0) t0 = 0;
        if (t1 > M_PI) t1 = M_PI;
        i0 = (int)floor(t0 / M_PI * rc->gt);
        i1 = (int)floor(t1 / M_PI * rc->gt);
        if (i1 >= rc->gt) i1 = rc->gt - 1;
    }
    int j0 = 0, j1 = rc->gp - 1;
    if (!full) {
        j0 = (int)floor((phc - dph) / (2 * M_PI) * rc->gp);
        j1 = (int)floor((phc + dph) / (2 * M_PI) * rc->gp);
        if (j1 - j0 >= rc->gp) {
            j0 = 0;
            j1 = rc->gp - 1;
        }
    }
    for (int i = i0; i <= i1; i++)
        for (int jj = j0; jj <= j1; jj++) {
            int j = ((jj % rc->gp) + rc->gp) % rc->gp;
            int b = i * rc->gp + j;
            if (cnt)
                cnt[b]++;
            else
                fill[pos[b]++] = t;
        }
}

sh_raycaster *sh_raycaster_alloc(const sh_mesh *m, const double c[3])
{
    sh_raycaster *rc = calloc(1, sizeof *rc);
    if (!rc)
        return NULL;
    rc->m = m;
    memcpy(rc->c, c, sizeof rc->c);
    int g = (int)sqrt((double)m->nt / 4.0);
    if (g < 8) g = 8;
    if (g > 256) g = 256;
    rc->gt = g;
    rc->gp = 2 * g;
    int nb = rc->gt * rc->gp;
    int *cnt = calloc((size_t)nb + 1, sizeof *cnt);
    rc->start = calloc((size_t)nb + 1, sizeof *rc->start);
    if (!cnt || !rc->start) {
        free(cnt);
        sh_raycaster_free(rc);
        return NULL;
    }
    double sc = 0;
    for (int i = 0; i < m->nv; i++)
        for (int e = 0; e < 3; e++)
            sc = fmax(sc, fabs(m->v[3 * i + e] - c[e]));
    rc->scale = sc > 0 ? sc : 1;
    for (int t = 0; t < m->nt; t++)
        tri_bins(rc, t, cnt, NULL, NULL);
    for (int b = 0; b < nb; b++)
        rc->start[b + 1] = rc->start[b] + cnt[b];
    rc->idx = malloc(((size_t)rc->start[nb] + 1) * sizeof *rc->idx);
    if (!rc->idx) {
        free(cnt);
        sh_raycaster_free(rc);
        return NULL;
    }
    memcpy(cnt, rc->start, (size_t)nb * sizeof *cnt);
    for (int t = 0; t < m->nt; t++)
        tri_bins(rc, t, NULL, rc->idx, cnt);
    free(cnt);
    return rc;
}

void sh_raycaster_free(sh_raycaster *rc)
{
    if (!rc)
        return;
    free(rc->start);
    free(rc->idx);
    free(rc);
}

static int cmp_dbl(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int sh_raycast(const sh_raycaster *rc, const double u[3], double *rmax)
{
    double th, ph;
    dir_angles(u, &th, &ph);
    int i = (int)(th / M_PI * rc->gt), j = (int)(ph / (2 * M_PI) * rc->gp);
    if (i >= rc->gt) i = rc->gt - 1;
    if (j >= rc->gp) j = rc->gp - 1;
    int b = i * rc->gp + j;
    double hits[64];
    int nh = 0;
    const sh_mesh *m = rc->m;
    for (int q = rc->start[b]; q < rc->start[b + 1]; q++) {
        const int *tv = m->t + 3 * (size_t)rc->idx[q];
        const double *p0 = m->v + 3 * (size_t)tv[0], *p1 = m->v + 3 * (size_t)tv[1],
                     *p2 = m->v + 3 * (size_t)tv[2];
        double e1[3], e2[3], pv[3], tv3[3], qv[3];
        for (int e = 0; e < 3; e++) {
            e1[e] = p1[e] - p0[e];
            e2[e] = p2[e] - p0[e];
        }
        pv[0] = u[1] * e2[2] - u[2] * e2[1];
        pv[1] = u[2] * e2[0] - u[0] * e2[2];
        pv[2] = u[0] * e2[1] - u[1] * e2[0];
        double det = e1[0] * pv[0] + e1[1] * pv[1] + e1[2] * pv[2];
        if (det == 0)
            continue;
        double inv = 1 / det;
        for (int e = 0; e < 3; e++)
            tv3[e] = rc->c[e] - p0[e];
        double bu = (tv3[0] * pv[0] + tv3[1] * pv[1] + tv3[2] * pv[2]) * inv;
        if (bu < 0 || bu > 1)
            continue;
        qv[0] = tv3[1] * e1[2] - tv3[2] * e1[1];
        qv[1] = tv3[2] * e1[0] - tv3[0] * e1[2];
        qv[2] = tv3[0] * e1[1] - tv3[1] * e1[0];
        double bv = (u[0] * qv[0] + u[1] * qv[1] + u[2] * qv[2]) * inv;
        if (bv < 0 || bu + bv > 1)
            continue;
        double t = (e2[0] * qv[0] + e2[1] * qv[1] + e2[2] * qv[2]) * inv;
        if (t <= 0)
            continue;
        if (nh < 64)
            hits[nh++] = t;
    }
    qsort(hits, (size_t)nh, sizeof *hits, cmp_dbl);
    /* a ray through a shared edge or vertex hits several triangles at the
     * same t: count distinct crossings */
    int n = 0;
    double last = -1;
    for (int k = 0; k < nh; k++)
        if (n == 0 || hits[k] - last > 1e-9 * rc->scale) {
            n++;
            last = hits[k];
        }
    *rmax = nh ? hits[nh - 1] : 0;
    return n;
}

/* ---- point to mesh distance -------------------------------------------------*/

struct sh_mesh_index {
    const sh_mesh *m;
    double lo[3], h;
    int g[3];
    int *start, *idx;
};

static int clampi(int v, int lo, int hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

sh_mesh_index *sh_mesh_index_alloc(const sh_mesh *m)
{
    sh_mesh_index *ix = calloc(1, sizeof *ix);
    if (!ix || m->nv == 0 || m->nt == 0) {
        free(ix);
        return NULL;
    }
    ix->m = m;
    double hi[3];
    for (int e = 0; e < 3; e++)
        ix->lo[e] = hi[e] = m->v[e];
    for (int i = 0; i < m->nv; i++)
        for (int e = 0; e < 3; e++) {
            ix->lo[e] = fmin(ix->lo[e], m->v[3 * i + e]);
            hi[e] = fmax(hi[e], m->v[3 * i + e]);
        }
    double ext = fmax(fmax(hi[0] - ix->lo[0], hi[1] - ix->lo[1]), hi[2] - ix->lo[2]);
    if (!(ext > 0))
        ext = 1;
    /* about 2 triangles per occupied cell: a closed surface meets about
     * 6 ga^2 cells of a ga^3 grid, so ga ~ sqrt(nt / 12) */
    int ga = (int)sqrt((double)m->nt / 12.0);
    if (ga < 4) ga = 4;
    if (ga > 200) ga = 200;
    ix->h = ext / ga;
    size_t nb = 1;
    for (int e = 0; e < 3; e++) {
        ix->g[e] = (int)((hi[e] - ix->lo[e]) / ix->h) + 1;
        nb *= (size_t)ix->g[e];
    }
    int *cnt = calloc(nb + 1, sizeof *cnt);
    ix->start = calloc(nb + 1, sizeof *ix->start);
    if (!cnt || !ix->start) {
        free(cnt);
        sh_mesh_index_free(ix);
        return NULL;
    }
    for (int pass = 0; pass < 2; pass++) {
        for (int t = 0; t < m->nt; t++) {
            int b0[3], b1[3];
            for (int e = 0; e < 3; e++) {
                double mn = 1e300, mx = -1e300;
                for (int a = 0; a < 3; a++) {
                    double x = m->v[3 * (size_t)m->t[3 * t + a] + e];
                    mn = fmin(mn, x);
                    mx = fmax(mx, x);
                }
                b0[e] = clampi((int)((mn - ix->lo[e]) / ix->h), 0, ix->g[e] - 1);
                b1[e] = clampi((int)((mx - ix->lo[e]) / ix->h), 0, ix->g[e] - 1);
            }
            for (int k = b0[2]; k <= b1[2]; k++)
                for (int j = b0[1]; j <= b1[1]; j++)
                    for (int i = b0[0]; i <= b1[0]; i++) {
                        size_t b = ((size_t)k * ix->g[1] + j) * ix->g[0] + i;
                        if (pass == 0)
                            cnt[b]++;
                        else
                            ix->idx[cnt[b]++] = t;
                    }
        }
        if (pass == 0) {
            for (size_t b = 0; b < nb; b++)
                ix->start[b + 1] = ix->start[b] + cnt[b];
            ix->idx = malloc(((size_t)ix->start[nb] + 1) * sizeof *ix->idx);
            if (!ix->idx) {
                free(cnt);
                sh_mesh_index_free(ix);
                return NULL;
            }
            memcpy(cnt, ix->start, nb * sizeof *cnt);
        }
    }
    free(cnt);
    return ix;
}

void sh_mesh_index_free(sh_mesh_index *ix)
{
    if (!ix)
        return;
    free(ix->start);
    free(ix->idx);
    free(ix);
}

static double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* squared distance from p to triangle abc (Ericson, Real-Time Collision
 * Detection, 5.1.5); a point "triangle" a = b = c is handled too */
static double pt_tri_d2(const double *p, const double *a, const double *b,
                        const double *c)
{
    double ab[3], ac[3], ap[3], r[3];
    for (int e = 0; e < 3; e++) {
        ab[e] = b[e] - a[e];
        ac[e] = c[e] - a[e];
        ap[e] = p[e] - a[e];
    }
    double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    if (d1 <= 0 && d2 <= 0) {
        return dot3(ap, ap);
    }
    double bp[3], cp[3];
    for (int e = 0; e < 3; e++) {
        bp[e] = p[e] - b[e];
        cp[e] = p[e] - c[e];
    }
    double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0 && d4 <= d3)
        return dot3(bp, bp);
    double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        double v = d1 / (d1 - d3);
        for (int e = 0; e < 3; e++)
            r[e] = p[e] - (a[e] + v * ab[e]);
        return dot3(r, r);
    }
    double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0 && d5 <= d6)
        return dot3(cp, cp);
    double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        double w = d2 / (d2 - d6);
        for (int e = 0; e < 3; e++)
            r[e] = p[e] - (a[e] + w * ac[e]);
        return dot3(r, r);
    }
    double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
        double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        for (int e = 0; e < 3; e++)
            r[e] = p[e] - (b[e] + w * (c[e] - b[e]));
        return dot3(r, r);
    }
    double den = va + vb + vc;
    if (!(fabs(den) > 0)) /* degenerate: nearest vertex */
        return fmin(dot3(ap, ap), fmin(dot3(bp, bp), dot3(cp, cp)));
    double v = vb / den, w = vc / den;
    for (int e = 0; e < 3; e++)
        r[e] = p[e] - (a[e] + ab[e] * v + ac[e] * w);
    return dot3(r, r);
}

double sh_mesh_distance(const sh_mesh_index *ix, const double q[3])
{
    const sh_mesh *m = ix->m;
    int c0[3];
    for (int e = 0; e < 3; e++)
        c0[e] = clampi((int)floor((q[e] - ix->lo[e]) / ix->h), 0, ix->g[e] - 1);
    double best = INFINITY;
    int gmax = ix->g[0] > ix->g[1] ? ix->g[0] : ix->g[1];
    if (ix->g[2] > gmax) gmax = ix->g[2];
    /* distance from q to the clamped cell's box (q may lie outside) */
    double out2 = 0;
    for (int e = 0; e < 3; e++) {
        double lo = ix->lo[e] + c0[e] * ix->h, hi = lo + ix->h;
        double d = q[e] < lo ? lo - q[e] : q[e] > hi ? q[e] - hi : 0;
        out2 += d * d;
    }
    double base = sqrt(out2);
    for (int k = 0; k <= gmax; k++) {
        for (int dz = -k; dz <= k; dz++) {
            int z = c0[2] + dz;
            if (z < 0 || z >= ix->g[2]) continue;
            for (int dy = -k; dy <= k; dy++) {
                int y = c0[1] + dy;
                if (y < 0 || y >= ix->g[1]) continue;
                for (int dx = -k; dx <= k; dx++) {
                    if (abs(dx) != k && abs(dy) != k && abs(dz) != k)
                        continue;
                    int x = c0[0] + dx;
                    if (x < 0 || x >= ix->g[0]) continue;
                    size_t b = ((size_t)z * ix->g[1] + y) * ix->g[0] + x;
                    for (int s = ix->start[b]; s < ix->start[b + 1]; s++) {
                        const int *tv = m->t + 3 * (size_t)ix->idx[s];
                        double d2 = pt_tri_d2(q, m->v + 3 * (size_t)tv[0],
                                              m->v + 3 * (size_t)tv[1],
                                              m->v + 3 * (size_t)tv[2]);
                        if (d2 < best)
                            best = d2;
                    }
                }
            }
        }
        /* any cell outside the (2k+1)^3 block is at least `bound` away:
         * the distance from q to the block's nearest face that has grid
         * cells beyond it (q inside the grid), else base + k h */
        if (best < INFINITY) {
            double bound = base + k * ix->h;
            if (base == 0) {
                bound = INFINITY;
                for (int e = 0; e < 3; e++) {
                    if (c0[e] - k > 0)
                        bound = fmin(bound, q[e] - (ix->lo[e] + (c0[e] - k) * ix->h));
                    if (c0[e] + k + 1 < ix->g[e])
                        bound = fmin(bound, ix->lo[e] + (c0[e] + k + 1) * ix->h - q[e]);
                }
            }
            if (best <= bound * bound)
                break;
        }
    }
    return sqrt(best);
}

/* ---- sample directions ------------------------------------------------------*/

/* Fibonacci (golden spiral) directions: equal-area, quasi-uniform. */
static void fibonacci(int n, double *u)
{
    const double ga = M_PI * (3 - sqrt(5.0));
    for (int i = 0; i < n; i++) {
        double z = 1 - (2.0 * i + 1) / n;
        double r = sqrt(fmax(0, 1 - z * z));
        double p = ga * i;
        u[3 * i] = r * cos(p);
        u[3 * i + 1] = r * sin(p);
        u[3 * i + 2] = z;
    }
}

/* Surface distances input <-> fit: input points pin[3*nin] to the fitted
 * surface (tessellated), fitted grid points to the input mesh min (or to the
 * input points when min is a point "mesh"). */
static int surface_distances(const sh_shape *s, const sh_mesh *min,
                             int grid, int both, sh_fit_diag *d, sh_status *st)
{
    sh_mesh *fm = NULL;
    int rc = sh_mesh_from_shape(s, grid, 2 * grid, &fm, st);
    if (rc)
        return rc;
    sh_mesh_index *ifit = sh_mesh_index_alloc(fm);
    sh_mesh_index *iin = sh_mesh_index_alloc(min);
    if (!ifit || !iin) {
        sh_mesh_index_free(ifit);
        sh_mesh_index_free(iin);
        sh_mesh_free(fm);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    double ss = 0, mx = 0;
    size_t cnt = 0;
    int stride = min->nv > 40000 ? min->nv / 40000 + 1 : 1;
    for (int i = 0; i < min->nv; i += stride) {
        double dd = sh_mesh_distance(ifit, min->v + 3 * (size_t)i);
        ss += dd * dd;
        mx = fmax(mx, dd);
        cnt++;
    }
    for (int i = 0; both && i < fm->nv; i++) {
        double dd = sh_mesh_distance(iin, fm->v + 3 * (size_t)i);
        ss += dd * dd;
        mx = fmax(mx, dd);
        cnt++;
    }
    d->rms = sqrt(ss / (double)cnt);
    d->hausdorff = mx;
    d->rms_rel = d->rms / d->r_eq;
    d->max_rel = d->hausdorff / d->r_eq;
    sh_mesh_index_free(ifit);
    sh_mesh_index_free(iin);
    sh_mesh_free(fm);
    return SH_OK;
}

/* Weighted RMS of |x_fit(theta_i, phi_i) - p_i| over the samples. */
static double residual(const sh_shape *s, size_t n, const double *th,
                       const double *ph, const double *p, const double *w)
{
    sh_basis_ws *ws = sh_basis_ws_alloc(s->N);
    if (!ws)
        return NAN;
    double ss = 0, W = 0;
    for (size_t i = 0; i < n; i++) {
        sh_surf_point sp;
        sh_coef_eval(s->N, s->coef, th[i], ph[i], 0, &sp, ws);
        double dx = sp.x[0] - p[3 * i], dy = sp.x[1] - p[3 * i + 1],
               dz = sp.x[2] - p[3 * i + 2];
        double wi = w ? w[i] : 1;
        ss += wi * (dx * dx + dy * dy + dz * dz);
        W += wi;
    }
    sh_basis_ws_free(ws);
    return sqrt(ss / W);
}

/* Samples of the mesh along rays from c. */
typedef struct rays {
    size_t n;
    double *th, *ph, *p, *w, *r;
    int bad;                /* rays crossing != 1 times */
    double bad_w, W;        /* their weight, total weight */
} rays;

static void rays_free(rays *r)
{
    free(r->th);
    free(r->ph);
    free(r->p);
    free(r->w);
    free(r->r);
    memset(r, 0, sizeof *r);
}

static int rays_cast(const sh_raycaster *rc, const double c[3], size_t n,
                     const double *u, const double *w, rays *out,
                     sh_status *st)
{
    memset(out, 0, sizeof *out);
    out->n = n;
    out->th = malloc(n * sizeof(double));
    out->ph = malloc(n * sizeof(double));
    out->p = malloc(3 * n * sizeof(double));
    out->w = malloc(n * sizeof(double));
    out->r = malloc(n * sizeof(double));
    if (!out->th || !out->ph || !out->p || !out->w || !out->r) {
        rays_free(out);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    for (size_t i = 0; i < n; i++) {
        double r;
        int k = sh_raycast(rc, u + 3 * i, &r);
        dir_angles(u + 3 * i, &out->th[i], &out->ph[i]);
        out->w[i] = w ? w[i] : 1;
        out->W += out->w[i];
        if (k != 1) {
            out->bad++;
            out->bad_w += out->w[i];
        }
        out->r[i] = r;
        for (int e = 0; e < 3; e++)
            out->p[3 * i + e] = c[e] + r * u[3 * i + e];
    }
    return SH_OK;
}

static int finish_shape(sh_shape *s, sh_status *st)
{
    snprintf(s->name, sizeof s->name, "grain");
    snprintf(s->length_unit, sizeof s->length_unit, "unknown");
    return sh_shape_prepare(s, st);
}

/* One fit of degree N from the ray samples (LSQ) or the quadrature grid. */
static int fit_once(int N, int method, double lambda, const rays *ls,
                    const rays *qd, int K, int M, const double c[3],
                    sh_shape **out, double *secs, double *resid,
                    sh_status *st)
{
    sh_shape *s = sh_shape_alloc(N);
    int rc;
    if (!s)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    double t0 = now_s();
    if (method == SH_FIT_QUADRATURE) {
        rc = sh_fit_quad_project(N - 1, K, M, qd->r, c, s->coef, NULL, st);
    } else {
        rc = sh_fit_lsq(N, ls->n, ls->th, ls->ph, ls->p, ls->w, method,
                        lambda, s->coef, NULL, st);
    }
    *secs = now_s() - t0;
    if (rc == SH_OK)
        rc = finish_shape(s, st);
    if (rc) {
        sh_shape_free(s);
        return rc;
    }
    const rays *rr = method == SH_FIT_QUADRATURE ? qd : ls;
    *resid = residual(s, rr->n, rr->th, rr->ph, rr->p, rr->w);
    *out = s;
    return SH_OK;
}

int sh_fit_mesh(const sh_mesh *m, const sh_fit_opts *opt, sh_shape **out,
                sh_fit_diag *dg, sh_status *st)
{
    sh_fit_opts o;
    sh_fit_diag dloc;
    sh_fit_diag *d = dg ? dg : &dloc;
    sh_raycaster *rc = NULL;
    rays ls = {0}, qd = {0};
    double *u = NULL, *qw = NULL, *xg = NULL, *wg = NULL;
    sh_shape *best = NULL;
    int ret = SH_OK;
    if (opt)
        o = *opt;
    else
        sh_fit_opts_default(&o);
    *out = NULL;
    if (!m || m->nt < 4 || m->nv < 4)
        return sh_status_set(st, SH_EINVAL, "mesh has %d triangles: not a "
                             "closed surface", m ? m->nt : 0);
    int Nlo = o.target_error > 0 ? 2 : o.N, Nhi = o.target_error > 0 ? o.nmax : o.N;
    if (Nlo < 1 || Nhi > SH_NMAX || Nlo > Nhi)
        return sh_status_set(st, SH_ERANGE, "degree %d outside 1..%d", Nhi,
                             SH_NMAX);
    if (o.method < 0 || o.method > SH_FIT_QUADRATURE)
        return sh_status_set(st, SH_EUSAGE, "unknown fit method %d", o.method);
    {
        sh_mesh_report keep = d->mesh;
        long long vx = d->voxels, sv = d->speck_voxels, vv = d->void_voxels;
        int sp = d->specks, vo = d->voids, tb = d->touches_border, sf = d->split_from;
        char kind[16];
        memcpy(kind, d->input_kind, sizeof kind);
        memset(d, 0, sizeof *d);
        d->mesh = keep;
        d->voxels = vx; d->speck_voxels = sv; d->void_voxels = vv;
        d->specks = sp; d->voids = vo; d->touches_border = tb; d->split_from = sf;
        memcpy(d->input_kind, kind, sizeof kind);
        if (!d->input_kind[0])
            snprintf(d->input_kind, sizeof d->input_kind, "mesh");
    }
    double V, A, c[3];
    sh_mesh_props(m, &V, &A, c);
    if (!(V > 0) || !isfinite(V))
        return sh_status_set(st, SH_EINVAL, "mesh encloses volume %g: not a "
                             "closed, outward-oriented surface", V);
    d->volume_input = V;
    d->area_input = A;
    memcpy(d->centre, c, sizeof d->centre);
    d->r_eq = cbrt(3 * V / (4 * M_PI));
    if (!(rc = sh_raycaster_alloc(m, c))) {
        ret = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    /* LSQ rays: Fibonacci directions */
    int nls = o.nsamples > 0 ? o.nsamples : 4 * SH_NCOEF(Nhi);
    if (o.nsamples <= 0 && nls < 4225)
        nls = 4225;
    if (o.method != SH_FIT_QUADRATURE) {
        if (!(u = malloc(3 * (size_t)nls * sizeof *u))) {
            ret = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        fibonacci(nls, u);
        if ((ret = rays_cast(rc, c, (size_t)nls, u, NULL, &ls, st)))
            goto done;
        d->rays = nls;
        d->nonstar = ls.bad_w / ls.W;
    }
    int K = 0, M = 0;
    if (o.method == SH_FIT_QUADRATURE) {
        sh_fit_quad_size(Nhi - 1, &K, &M);
        size_t nq = (size_t)K * M;
        xg = malloc((size_t)K * sizeof *xg);
        wg = malloc((size_t)K * sizeof *wg);
        free(u);
        u = malloc(3 * nq * sizeof *u);
        qw = malloc(nq * sizeof *qw);
        if (!xg || !wg || !u || !qw) {
            ret = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        sh_gauss_legendre(K, xg, wg);
        for (int i = 0; i < K; i++) {
            double stt = sqrt(fmax(0, 1 - xg[i] * xg[i]));
            for (int j = 0; j < M; j++) {
                double p = 2 * M_PI * j / M;
                size_t q = (size_t)i * M + j;
                u[3 * q] = stt * cos(p);
                u[3 * q + 1] = stt * sin(p);
                u[3 * q + 2] = xg[i];
                qw[q] = wg[i] * 2 * M_PI / M;
            }
        }
        if ((ret = rays_cast(rc, c, nq, u, qw, &qd, st)))
            goto done;
        d->rays = (int)nq;
        d->nonstar = qd.bad_w / qd.W;
    }
    if (d->nonstar > o.max_nonstar) {
        ret = sh_status_set(st, SH_EINVAL, "not star-shaped about its "
                            "centroid: %.1f%% of the rays from the centroid "
                            "cross the surface other than once (limit %.1f%%)"
                            "; radial parameterisation refused",
                            100 * d->nonstar, 100 * o.max_nonstar);
        goto done;
    }
    for (int N = Nlo; N <= Nhi; N++) {
        sh_shape *s = NULL;
        double secs = 0, res = 0;
        int K2 = K, M2 = M;
        if (o.method == SH_FIT_QUADRATURE && N != Nhi) {
            /* re-cast on the grid of this degree */
            rays_free(&qd);
            sh_fit_quad_size(N - 1, &K2, &M2);
            size_t nq = (size_t)K2 * M2;
            double *u2 = malloc(3 * nq * sizeof *u2), *w2 = malloc(nq * sizeof *w2);
            if (!u2 || !w2 || sh_gauss_legendre(K2, xg, wg)) {
                free(u2);
                free(w2);
                ret = sh_status_set(st, SH_ENOMEM, "out of memory");
                goto done;
            }
            for (int i = 0; i < K2; i++) {
                double stt = sqrt(fmax(0, 1 - xg[i] * xg[i]));
                for (int j = 0; j < M2; j++) {
                    double p = 2 * M_PI * j / M2;
                    size_t q = (size_t)i * M2 + j;
                    u2[3 * q] = stt * cos(p);
                    u2[3 * q + 1] = stt * sin(p);
                    u2[3 * q + 2] = xg[i];
                    w2[q] = wg[i] * 2 * M_PI / M2;
                }
            }
            ret = rays_cast(rc, c, nq, u2, w2, &qd, st);
            free(u2);
            free(w2);
            if (ret)
                goto done;
        } else if (o.method == SH_FIT_QUADRATURE && N == Nhi && Nlo != Nhi) {
            rays_free(&qd);
            if ((ret = rays_cast(rc, c, (size_t)K * M, u, qw, &qd, st)))
                goto done;
        }
        if ((ret = fit_once(N, o.method, o.lambda, &ls, &qd, K2, M2, c, &s,
                            &secs, &res, st)))
            goto done;
        sh_shape_free(best);
        best = s;
        d->degree = N;
        d->fit_seconds = secs;
        d->residual_rel = res / d->r_eq;
        d->nsamples = (int)(o.method == SH_FIT_QUADRATURE ? qd.n : ls.n);
        if (o.target_error > 0 && d->residual_rel <= o.target_error)
            break;
    }
    snprintf(d->method, sizeof d->method, "%s", sh_fit_method_name(o.method));
    d->lambda = o.lambda;
    d->volume_fit = best->mass.volume;
    d->area_fit = best->mass.area;
    d->volume_error = (d->volume_fit - V) / V;
    d->area_error = (d->area_fit - A) / A;
    if ((ret = surface_distances(best, m, o.diag_grid > 8 ? o.diag_grid : 96,
                                 1, d, st)))
        goto done;
    *out = best;
    best = NULL;
    sh_status_clear(st);
done:
    sh_shape_free(best);
    sh_raycaster_free(rc);
    rays_free(&ls);
    rays_free(&qd);
    free(u);
    free(qw);
    free(xg);
    free(wg);
    return ret;
}

/* ---- point clouds -------------------------------------------------------------*/

int sh_points_read(const char *path, size_t *n, double **xyz, double **nrm,
                   sh_status *st)
{
    FILE *f = fopen(path, "r");
    *n = 0;
    *xyz = *nrm = NULL;
    if (!f)
        return sh_status_set(st, SH_EIO, "%s: cannot open: %s", path,
                             strerror(errno));
    char line[1024];
    size_t cap = 0, cnt = 0;
    double *p = NULL, *q = NULL;
    int ncol = -1, rc = SH_OK;
    long ln = 0;
    while (fgets(line, sizeof line, f)) {
        ln++;
        char *h = strchr(line, '#');
        if (h)
            *h = 0;
        double v[7];
        int k = 0;
        char *s = line, *e;
        while (k < 7) {
            while (*s == ' ' || *s == '\t' || *s == ',' || *s == '\r' || *s == '\n')
                s++;
            if (!*s)
                break;
            v[k] = strtod(s, &e);
            if (e == s) {
                rc = sh_status_set(st, SH_EFORMAT, "%s: line %ld: not a "
                                   "number (%.20s)", path, ln, s);
                goto done;
            }
            if (!isfinite(v[k])) {
                rc = sh_status_set(st, SH_EINVAL, "%s: line %ld: non-finite "
                                   "value", path, ln);
                goto done;
            }
            k++;
            s = e;
        }
        if (k == 0)
            continue;
        if ((k != 3 && k != 6) || (ncol >= 0 && k != ncol)) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: line %ld: %d values; "
                               "expected 'x y z' or 'x y z nx ny nz'%s", path,
                               ln, k, ncol > 0 ? " as on the first line" : "");
            goto done;
        }
        ncol = k;
        if (cnt == cap) {
            cap = cap ? 2 * cap : 1024;
            double *np_ = realloc(p, 3 * cap * sizeof *p);
            if (!np_) { rc = sh_status_set(st, SH_ENOMEM, "out of memory"); goto done; }
            p = np_;
            if (ncol == 6) {
                double *nq = realloc(q, 3 * cap * sizeof *q);
                if (!nq) { rc = sh_status_set(st, SH_ENOMEM, "out of memory"); goto done; }
                q = nq;
            }
        }
        memcpy(p + 3 * cnt, v, 3 * sizeof *v);
        if (ncol == 6)
            memcpy(q + 3 * cnt, v + 3, 3 * sizeof *v);
        cnt++;
    }
    if (cnt == 0)
        rc = sh_status_set(st, SH_EINVAL, "%s: no points", path);
done:
    fclose(f);
    if (rc) {
        free(p);
        free(q);
        return rc;
    }
    *n = cnt;
    *xyz = p;
    *nrm = q;
    sh_status_clear(st);
    return SH_OK;
}

/* Non-star fraction of a point cloud about c.  With normals: the fraction
 * of points whose normal faces c.  Without: the fraction of points that
 * have a neighbour in almost the same direction at a radius a star-shaped
 * surface of bounded slope cannot reach, |r_i - r_j| > r_ref (L |u_i - u_j|
 * + tol), with L = 10 (relative slope |grad r| / r_ref up to 10: the flat
 * and elongated shipped grains reach 3-6 at their rims and tips),
 * tol = 0.05 (noise) and r_ref the median radius.  A second surface layer
 * breaks the bound at small angles, a single steep layer does not.
 * Neighbours are searched in the 3 x 3 blocks of an equal-area direction
 * grid (bands in cos theta x phi, about 4 points per cell).  Needs nothing
 * from a fit, so a non-star cloud is refused before fitting.  Measured
 * (tests/unit/test_fit.c): every shipped grain 0 % at 800 and 20000
 * points; a dumbbell refused at 1000 to 20000 points. */
enum { NS_L = 10, NS_TOL100 = 5 };
static int cloud_nonstar(size_t n, const double *xyz, const double *nrm,
                         const double c[3], double *frac, int *used)
{
    *frac = 0;
    *used = (int)n;
    if (!n)
        return 0;
    if (nrm) {
        size_t bad = 0;
        for (size_t i = 0; i < n; i++) {
            double v[3] = {xyz[3 * i] - c[0], xyz[3 * i + 1] - c[1], xyz[3 * i + 2] - c[2]};
            if (dot3(v, nrm + 3 * i) <= 0)
                bad++;
        }
        *frac = (double)bad / (double)n;
        return 0;
    }
    int gz = (int)sqrt((double)n / 8.0);
    if (gz < 2)
        gz = 2;
    const int gp = 2 * gz, nb = gz * gp;
    double *u = malloc(4 * n * sizeof *u), *rad = malloc(n * sizeof *rad);
    size_t *start = calloc((size_t)nb + 1, sizeof *start), *ord = malloc(n * sizeof *ord);
    size_t *fill = malloc((size_t)nb * sizeof *fill);
    int *bin = malloc(n * sizeof *bin);
    int rc = -1;
    if (!u || !rad || !start || !ord || !fill || !bin)
        goto out;
    for (size_t i = 0; i < n; i++) {
        double v[3] = {xyz[3 * i] - c[0], xyz[3 * i + 1] - c[1], xyz[3 * i + 2] - c[2]};
        double r = sqrt(dot3(v, v));
        if (r == 0) {
            v[2] = 1;
            r = 1e-300;
        }
        for (int e = 0; e < 3; e++)
            u[4 * i + e] = v[e] / r;
        u[4 * i + 3] = rad[i] = r;
        double ph = atan2(v[1], v[0]);
        if (ph < 0)
            ph += 2 * M_PI;
        int iz = clampi((int)((u[4 * i + 2] + 1) / 2 * gz), 0, gz - 1);
        int ip = clampi((int)(ph / (2 * M_PI) * gp), 0, gp - 1);
        bin[i] = iz * gp + ip;
        start[bin[i] + 1]++;
    }
    for (int b = 0; b < nb; b++)
        start[b + 1] += start[b];
    memcpy(fill, start, (size_t)nb * sizeof *fill);
    for (size_t i = 0; i < n; i++)
        ord[fill[bin[i]]++] = i;
    qsort(rad, n, sizeof *rad, cmp_dbl);
    const double rref = rad[n / 2], tol = NS_TOL100 / 100.0;
    size_t bad = 0;
    for (size_t i = 0; i < n; i++) {
        const double *ui = u + 4 * i;
        int iz = bin[i] / gp, ip = bin[i] % gp, hit = 0;
        for (int dz = -1; dz <= 1 && !hit; dz++) {
            int jz = iz + dz;
            if (jz < 0 || jz >= gz)
                continue;
            for (int dp = -1; dp <= 1 && !hit; dp++) {
                int b = jz * gp + (ip + dp + gp) % gp;
                for (size_t k = start[b]; k < start[b + 1]; k++) {
                    const double *uj = u + 4 * ord[k];
                    double dx = ui[0] - uj[0], dy = ui[1] - uj[1], dw = ui[2] - uj[2];
                    double chord = sqrt(dx * dx + dy * dy + dw * dw);
                    if (fabs(ui[3] - uj[3]) > rref * (NS_L * chord + tol)) {
                        hit = 1;
                        break;
                    }
                }
            }
        }
        bad += hit;
    }
    *frac = (double)bad / (double)n;
    rc = 0;
out:
    free(u);
    free(rad);
    free(start);
    free(ord);
    free(fill);
    free(bin);
    return rc;
}

int sh_fit_points(size_t n, const double *xyz, const double *nrm,
                  const sh_fit_opts *opt, sh_shape **out, sh_fit_diag *dg,
                  sh_status *st)
{
    sh_fit_opts o;
    sh_fit_diag dloc;
    sh_fit_diag *d = dg ? dg : &dloc;
    if (opt)
        o = *opt;
    else
        sh_fit_opts_default(&o);
    *out = NULL;
    memset(d, 0, sizeof *d);
    snprintf(d->input_kind, sizeof d->input_kind, "points");
    int Nlo = o.target_error > 0 ? 2 : o.N, Nhi = o.target_error > 0 ? o.nmax : o.N;
    if (Nlo < 1 || Nhi > SH_NMAX)
        return sh_status_set(st, SH_ERANGE, "degree %d outside 1..%d", Nhi, SH_NMAX);
    int method = o.method == SH_FIT_QUADRATURE ? SH_FIT_NORMAL : o.method;
    if (n < (size_t)SH_NCOEF(Nlo) && o.lambda == 0)
        return sh_status_set(st, SH_EINVAL, "%zu points are too few for "
                             "degree %d (needs at least (N+1)^2 = %d; lower "
                             "-N or use --tikhonov)", n, Nlo, SH_NCOEF(Nlo));
    double *th = malloc(n * sizeof *th), *ph = malloc(n * sizeof *ph);
    double *w = malloc(n * sizeof *w);
    int *bin = malloc(n * sizeof *bin);
    int gz = (int)sqrt((double)n / 8.0);
    if (gz < 2) gz = 2;
    int nb = gz * 2 * gz;
    int *cnt = calloc((size_t)nb, sizeof *cnt);
    double *rmin = malloc((size_t)nb * sizeof *rmin), *rmax = malloc((size_t)nb * sizeof *rmax);
    sh_shape *s = NULL;
    sh_mesh *pm = NULL;
    int ret = SH_OK;
    if (!th || !ph || !w || !bin || !cnt || !rmin || !rmax) {
        ret = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    double c[3] = {0, 0, 0};
    for (size_t i = 0; i < n; i++)
        for (int e = 0; e < 3; e++)
            c[e] += xyz[3 * i + e] / (double)n;
    /* star-shapedness about the points' mean first: a non-star cloud is
     * refused before a meaningless fit; again below about the centroid */
    for (int check = 0; check < 2; check++) {
        if (cloud_nonstar(n, xyz, nrm, c, &d->nonstar, &d->rays)) {
            ret = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        if (d->nonstar > o.max_nonstar) {
            ret = sh_status_set(st, SH_EINVAL, "not star-shaped about its "
                                "%s: %.1f%% of the %s (limit %.1f%%); radial "
                                "parameterisation refused",
                                check ? "centroid" : "mean point",
                                100 * d->nonstar,
                                nrm ? "normals face the centre"
                                    : "points see a second surface layer in "
                                      "nearby directions",
                                100 * o.max_nonstar);
            goto done;
        }
        if (check)
            break;
        for (int pass = 0; pass < 2; pass++) {
        /* directions, equal-area bins (bands in z = cos theta x phi) */
        memset(cnt, 0, (size_t)nb * sizeof *cnt);
        for (int b = 0; b < nb; b++) {
            rmin[b] = INFINITY;
            rmax[b] = 0;
        }
        for (size_t i = 0; i < n; i++) {
            double v[3] = {xyz[3 * i] - c[0], xyz[3 * i + 1] - c[1], xyz[3 * i + 2] - c[2]};
            double r = sqrt(dot3(v, v));
            if (r == 0) {
                v[2] = 1;
                r = 0;
            }
            dir_angles(v, &th[i], &ph[i]);
            int iz = (int)((cos(th[i]) + 1) / 2 * gz), ip = (int)(ph[i] / (2 * M_PI) * 2 * gz);
            iz = clampi(iz, 0, gz - 1);
            ip = clampi(ip, 0, 2 * gz - 1);
            bin[i] = iz * 2 * gz + ip;
            cnt[bin[i]]++;
            rmin[bin[i]] = fmin(rmin[bin[i]], r);
            rmax[bin[i]] = fmax(rmax[bin[i]], r);
        }
        for (size_t i = 0; i < n; i++)
            w[i] = 1.0 / cnt[bin[i]];
        for (int N = Nlo; N <= Nhi; N++) {
            sh_shape_free(s);
            s = sh_shape_alloc(N);
            if (!s) {
                ret = sh_status_set(st, SH_ENOMEM, "out of memory");
                goto done;
            }
            double t0 = now_s();
            if ((ret = sh_fit_lsq(N, n, th, ph, xyz, w, method, o.lambda,
                                  s->coef, NULL, st)))
                goto done;
            d->fit_seconds = now_s() - t0;
            if ((ret = finish_shape(s, st)))
                goto done;
            d->degree = N;
            d->r_eq = cbrt(3 * s->mass.volume / (4 * M_PI));
            d->residual_rel = residual(s, n, th, ph, xyz, w) / d->r_eq;
            if (o.target_error > 0 && d->residual_rel <= o.target_error)
                break;
            if (o.target_error > 0 && (size_t)SH_NCOEF(N + 1) > n && o.lambda == 0)
                break;
        }
        if (pass == 0)
            memcpy(c, s->mass.centroid, sizeof c);
        }
        memcpy(d->centre, c, sizeof c);
    }
    snprintf(d->method, sizeof d->method, "%s", sh_fit_method_name(method));
    d->lambda = o.lambda;
    d->nsamples = (int)n;
    d->volume_input = d->area_input = NAN;
    d->volume_error = d->area_error = NAN;
    d->volume_fit = s->mass.volume;
    d->area_fit = s->mass.area;
    if (!(pm = sh_mesh_alloc((int)n, (int)n))) {
        ret = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (size_t i = 0; i < n; i++) {
        int k = sh_mesh_add_vertex(pm, xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
        sh_mesh_add_tri(pm, k, k, k);
    }
    if ((ret = surface_distances(s, pm, o.diag_grid > 8 ? o.diag_grid : 96, 0, d, st)))
        goto done;
    *out = s;
    s = NULL;
    sh_status_clear(st);
done:
    free(th);
    free(ph);
    free(w);
    free(bin);
    free(cnt);
    free(rmin);
    free(rmax);
    sh_shape_free(s);
    sh_mesh_free(pm);
    return ret;
}

/* ---- HDF5 output with the fit group ----------------------------------------------*/

static int attr_d(hid_t g, const char *name, const double *v, int n)
{
    hsize_t dim = (hsize_t)n;
    hid_t sp = n == 1 ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &dim, NULL);
    hid_t a = H5Acreate2(g, name, H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT);
    herr_t e = a < 0 ? -1 : H5Awrite(a, H5T_NATIVE_DOUBLE, v);
    if (a >= 0) H5Aclose(a);
    H5Sclose(sp);
    return e < 0;
}

static int attr_i(hid_t g, const char *name, long long v)
{
    hid_t sp = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(g, name, H5T_STD_I64LE, sp, H5P_DEFAULT, H5P_DEFAULT);
    herr_t e = a < 0 ? -1 : H5Awrite(a, H5T_NATIVE_LLONG, &v);
    if (a >= 0) H5Aclose(a);
    H5Sclose(sp);
    return e < 0;
}

static int attr_s(hid_t g, const char *name, const char *s)
{
    hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, H5T_VARIABLE);
    H5Tset_cset(t, H5T_CSET_UTF8);
    hid_t sp = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(g, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
    herr_t e = a < 0 ? -1 : H5Awrite(a, t, &s);
    if (a >= 0) H5Aclose(a);
    H5Sclose(sp);
    H5Tclose(t);
    return e < 0;
}

static int write_fit_group(hid_t f, int i, const sh_fit_diag *d)
{
    char path[64];
    snprintf(path, sizeof path, "/shapes/%d/fit", i);
    hid_t g = H5Gcreate2(f, path, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (g < 0)
        return 1;
    int e = 0;
    e |= attr_s(g, "description", "diagnostics of the fit that made coef "
                "(docs/FORMATS.md section 4); lengths in the shape's "
                "length_unit, *_rel relative to r_eq, *_error relative");
    e |= attr_s(g, "input_kind", d->input_kind);
    e |= attr_s(g, "method", d->method);
    e |= attr_i(g, "degree", d->degree);
    e |= attr_i(g, "samples", d->nsamples);
    e |= attr_d(g, "tikhonov", &d->lambda, 1);
    e |= attr_d(g, "centre", d->centre, 3);
    e |= attr_d(g, "r_eq", &d->r_eq, 1);
    e |= attr_d(g, "rms", &d->rms, 1);
    e |= attr_d(g, "hausdorff", &d->hausdorff, 1);
    e |= attr_d(g, "rms_rel", &d->rms_rel, 1);
    e |= attr_d(g, "max_rel", &d->max_rel, 1);
    e |= attr_d(g, "residual_rel", &d->residual_rel, 1);
    e |= attr_d(g, "volume_input", &d->volume_input, 1);
    e |= attr_d(g, "volume_fit", &d->volume_fit, 1);
    e |= attr_d(g, "volume_error", &d->volume_error, 1);
    e |= attr_d(g, "area_input", &d->area_input, 1);
    e |= attr_d(g, "area_fit", &d->area_fit, 1);
    e |= attr_d(g, "area_error", &d->area_error, 1);
    e |= attr_d(g, "nonstar_fraction", &d->nonstar, 1);
    e |= attr_i(g, "rays", d->rays);
    e |= attr_d(g, "fit_seconds", &d->fit_seconds, 1);
    const sh_mesh_report *r = &d->mesh;
    e |= attr_i(g, "mesh_welded", r->welded);
    e |= attr_i(g, "mesh_degenerate", r->degenerate);
    e |= attr_i(g, "mesh_duplicates", r->duplicates);
    e |= attr_i(g, "mesh_nonmanifold_edges", r->nonmanifold_edges);
    e |= attr_i(g, "mesh_components", r->components);
    e |= attr_i(g, "mesh_removed_components", r->removed_components);
    e |= attr_d(g, "mesh_removed_area", &r->removed_area, 1);
    e |= attr_d(g, "mesh_removed_volume", &r->removed_volume, 1);
    e |= attr_i(g, "mesh_holes_filled", r->holes_filled);
    e |= attr_i(g, "mesh_hole_edges", r->hole_edges);
    e |= attr_i(g, "mesh_reoriented", r->reoriented);
    e |= attr_i(g, "mesh_inverted", r->inverted);
    e |= attr_i(g, "voxels", d->voxels);
    e |= attr_i(g, "specks", d->specks);
    e |= attr_i(g, "speck_voxels", d->speck_voxels);
    e |= attr_i(g, "voids", d->voids);
    e |= attr_i(g, "void_voxels", d->void_voxels);
    e |= attr_i(g, "touches_border", d->touches_border);
    e |= attr_i(g, "split_from", d->split_from);
    H5Gclose(g);
    return e;
}

int sh_fit_write_h5(const char *path, sh_shape *const *shapes,
                    const sh_fit_diag *diags, int n,
                    const sh_provenance *prov, sh_status *st)
{
    static unsigned counter;
    sh_init();
    if (!diags)
        return sh_h5_write_shapes(path, shapes, n, prov, st);
    size_t l = strlen(path) + 64;
    char *tmp = malloc(l);
    if (!tmp)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    snprintf(tmp, l, "%s.fit.%ld.%u", path, (long)getpid(), counter++);
    int rc = sh_h5_write_shapes(tmp, shapes, n, prov, st);
    if (rc) {
        unlink(tmp);
        free(tmp);
        return rc;
    }
    hid_t f = H5Fopen(tmp, H5F_ACC_RDWR, H5P_DEFAULT);
    int e = f < 0;
    for (int i = 0; i < n && !e; i++)
        if (diags[i].degree >= 0)
            e |= write_fit_group(f, i, &diags[i]);
    if (f >= 0 && H5Fclose(f) < 0)
        e = 1;
    if (e) {
        unlink(tmp);
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: cannot write the fit "
                             "diagnostics", path);
    }
    if (rename(tmp, path) != 0) {
        int er = errno;
        unlink(tmp);
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: cannot rename into place: %s",
                             path, strerror(er));
    }
    free(tmp);
    sh_status_clear(st);
    return SH_OK;
}
