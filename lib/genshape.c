/* Random real-like grains (shdda/genshape.h): a Gaussian model of the
 * sources' log amplitude spectra, random phases per degree and a certified
 * star-shapedness test. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <gsl/gsl_rng.h>
#include <gsl/gsl_randist.h>
#include "shdda/genshape.h"
#include "shdda/basis.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

void sh_genshape_spectrum(int N, const double *rc, double *A)
{
    for (int n = 0; n <= N; n++) {
        double p = 0;
        for (int m = -n; m <= n; m++)
            p += rc[SH_IDX(n, m)] * rc[SH_IDX(n, m)] * sh_basis_norm2(n, m);
        A[n] = sqrt(p);
    }
}

void sh_genshape_model_free(sh_genshape_model *m)
{
    if (!m)
        return;
    free(m->mu);
    free(m->dev);
    free(m);
}

int sh_genshape_model_build(int J, const double *const *rc, const int *deg,
                            int N, sh_genshape_model **out, sh_status *st)
{
    if (!out)
        return sh_status_set(st, SH_EUSAGE, "sh_genshape_model_build: NULL");
    *out = NULL;
    if (J < 1 || !rc || !deg)
        return sh_status_set(st, SH_EUSAGE, "no source grains");
    if (N < 1 || N > SH_NMAX - 1)
        return sh_status_set(st, SH_EINVAL, "degree %d outside 1..%d", N,
                             SH_NMAX - 1);
    sh_genshape_model *m = calloc(1, sizeof *m);
    double *A = malloc(sizeof(double) * (size_t)(N + 1));
    if (!m || !A || !(m->mu = calloc((size_t)N + 1, sizeof(double))) ||
        !(m->dev = malloc(sizeof(double) * (size_t)J * (N + 1)))) {
        free(A);
        sh_genshape_model_free(m);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    m->N = N;
    m->n_src = J;
    m->r_min_rel = 0.05;
    m->max_tries = 200;
    for (int j = 0; j < J; j++) {
        if (deg[j] < N) {
            free(A);
            sh_genshape_model_free(m);
            return sh_status_set(st, SH_EINVAL, "source grain %d: degree %d "
                                 "below the requested %d", j + 1, deg[j], N);
        }
        sh_genshape_spectrum(N, rc[j], A);
        if (!(rc[j][0] > 0) || !isfinite(rc[j][0])) {
            free(A);
            sh_genshape_model_free(m);
            return sh_status_set(st, SH_EINVAL, "source grain %d: mean radius "
                                 "coefficient %g is not positive", j + 1,
                                 rc[j][0]);
        }
        for (int n = 0; n <= N; n++) {
            if (n == 1 && A[n] == 0)
                A[n] = 1; /* degree 1 is not generated (a translation) */
            if (!(A[n] > 0) || !isfinite(A[n])) {
                int rcode = sh_status_set(st, SH_EINVAL, "source grain %d: "
                                          "degree %d has amplitude %g (need "
                                          "> 0)", j + 1, n, A[n]);
                free(A);
                sh_genshape_model_free(m);
                return rcode;
            }
            m->dev[(size_t)j * (N + 1) + n] = log(A[n]);
            m->mu[n] += log(A[n]) / J;
        }
    }
    for (int j = 0; j < J; j++)
        for (int n = 0; n <= N; n++)
            m->dev[(size_t)j * (N + 1) + n] -= m->mu[n];
    free(A);
    *out = m;
    return SH_OK;
}

int sh_genshape_model_from_anm(int J, const sh_anm *const *a, int N,
                               sh_genshape_model **out, sh_status *st)
{
    if (J < 1 || !a)
        return sh_status_set(st, SH_EUSAGE, "no source grains");
    double **rc = calloc((size_t)J, sizeof *rc);
    int *deg = malloc(sizeof(int) * (size_t)J);
    int rc_ = SH_OK;
    if (!rc || !deg) {
        rc_ = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (int j = 0; j < J; j++) {
        rc[j] = malloc(sizeof(double) * SH_NCOEF((size_t)a[j]->N));
        if (!rc[j]) {
            rc_ = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        sh_anm_radial_real(a[j], rc[j]);
        deg[j] = a[j]->N;
    }
    rc_ = sh_genshape_model_build(J, (const double *const *)rc, deg, N, out,
                                  st);
done:
    if (rc)
        for (int j = 0; j < J; j++)
            free(rc[j]);
    free(rc);
    free(deg);
    return rc_;
}

int sh_genshape_radius_bounds(int N, const double *rc, double *r_lo,
                              double *r_max, sh_status *st)
{
    int nt = 8 * N + 8, np = 16 * N + 16;
    size_t nc = SH_NCOEF((size_t)N);
    double *Y = malloc(sizeof(double) * nc * 2);
    double *ab = malloc(sizeof(double) * 4 * (size_t)(N + 1));
    double *cs = malloc(sizeof(double) * 2 * (size_t)np * (N + 1));
    sh_basis_ws *ws = sh_basis_ws_alloc(N);
    double *A = malloc(sizeof(double) * (size_t)(N + 1));
    if (!Y || !ws || !A || !ab || !cs) {
        free(Y);
        free(A);
        free(ab);
        free(cs);
        sh_basis_ws_free(ws);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    sh_genshape_spectrum(N, rc, A);
    /* H bounds the second derivative of r along any unit-speed great circle
     * (Bernstein per degree: n^2 max|r_n|, max|r_n| <= A_n sqrt((2n+1)/4pi)) */
    double H = 0;
    for (int n = 1; n <= N; n++)
        H += (double)n * n * A[n] * sqrt((2 * n + 1) / (4 * M_PI));
    /* every point p is within arc s of a grid node q (a meridian arc
     * pi/(2 nt) and a parallel arc <= pi/np); along the great circle from
     * q, r(p) >= r(q) - |grad r(q)| s - H s^2 / 2 */
    double s = M_PI / (2 * nt) + M_PI / np;
    for (int j = 0; j < np; j++)
        for (int m = 0; m <= N; m++) {
            double ph = 2 * M_PI * j / np;
            cs[2 * ((size_t)j * (N + 1) + m)] = cos(m * ph);
            cs[2 * ((size_t)j * (N + 1) + m) + 1] = sin(m * ph);
        }
    double lo = INFINITY, rmax = -INFINITY;
    double *Yt = Y + nc;
    for (int i = 0; i < nt; i++) {
        double th = (i + 0.5) * M_PI / nt, sth = sin(th);
        /* at phi = 0, Y_n^m (m >= 0) is the theta factor K P of both
         * Y_n^m = K P cos(m phi) and Y_n^-m = K P sin(m phi) (basis.h) */
        sh_basis_eval(N, th, 0, Y, Yt, NULL, NULL, NULL, NULL, ws);
        for (int m = 0; m <= N; m++) {
            double a = 0, b = 0, at = 0, bt = 0;
            for (int n = m; n <= N; n++) {
                size_t kp = SH_IDX(n, m), km = SH_IDX(n, -m);
                a += rc[kp] * Y[kp];
                at += rc[kp] * Yt[kp];
                if (m > 0) {
                    b += rc[km] * Y[kp];
                    bt += rc[km] * Yt[kp];
                }
            }
            ab[4 * m] = a;
            ab[4 * m + 1] = b;
            ab[4 * m + 2] = at;
            ab[4 * m + 3] = bt;
        }
        for (int j = 0; j < np; j++) {
            const double *c = cs + 2 * (size_t)j * (N + 1);
            double r = 0, rt = 0, rp = 0;
            for (int m = 0; m <= N; m++) {
                double cm = c[2 * m], sm = c[2 * m + 1];
                r += ab[4 * m] * cm + ab[4 * m + 1] * sm;
                rt += ab[4 * m + 2] * cm + ab[4 * m + 3] * sm;
                rp += m * (ab[4 * m + 1] * cm - ab[4 * m] * sm);
            }
            double g = sqrt(rt * rt + rp * rp / (sth * sth));
            lo = fmin(lo, r - g * s - H * s * s / 2);
            rmax = fmax(rmax, r);
        }
    }
    *r_lo = lo;
    if (r_max)
        *r_max = rmax;
    free(Y);
    free(A);
    free(ab);
    free(cs);
    sh_basis_ws_free(ws);
    return SH_OK;
}

/* splitmix64: a well-mixed per-grain seed from (seed, k) */
static uint64_t mix64(uint64_t x)
{
    x += 0x9E3779B97F4A7C15ULL;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
    return x ^ (x >> 31);
}

int sh_genshape_radial(const sh_genshape_model *m, uint64_t seed, long k,
                       double *rc, int *tries, sh_status *st)
{
    if (!m || !rc)
        return sh_status_set(st, SH_EUSAGE, "sh_genshape_radial: NULL");
    int N = m->N, J = m->n_src;
    gsl_rng *r = gsl_rng_alloc(gsl_rng_mt19937);
    double *l = malloc(sizeof(double) * (size_t)(N + 1));
    double *v = malloc(sizeof(double) * (size_t)(2 * N + 1));
    if (!r || !l || !v) {
        gsl_rng_free(r);
        free(l);
        free(v);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    uint64_t s = mix64(mix64(seed) ^ (uint64_t)k);
    /* gsl's mt19937 takes an unsigned long seed; 0 means its default */
    gsl_rng_set(r, (unsigned long)(s ? s : 1));
    int rcode = SH_ENOCONV;
    int t;
    for (t = 1; t <= m->max_tries; t++) {
        for (int n = 0; n <= N; n++)
            l[n] = m->mu[n];
        if (J > 1) {
            double sd = 1.0 / sqrt((double)(J - 1));
            for (int j = 0; j < J; j++) {
                double w = gsl_ran_gaussian(r, sd);
                for (int n = 0; n <= N; n++)
                    l[n] += w * m->dev[(size_t)j * (N + 1) + n];
            }
        }
        rc[0] = exp(l[0]);
        /* degree 1 moves the expansion centre (a translation, not a shape
         * property): generated grains have none, so their star centre is
         * (to second order) their centroid */
        for (int mm = -1; mm <= 1 && N >= 1; mm++)
            rc[SH_IDX(1, mm)] = 0;
        for (int n = 2; n <= N; n++) {
            double nn = 0;
            do {
                nn = 0;
                for (int q = 0; q < 2 * n + 1; q++) {
                    v[q] = gsl_ran_gaussian(r, 1.0);
                    nn += v[q] * v[q];
                }
            } while (!(nn > 0));
            double A = exp(l[n]) / sqrt(nn);
            for (int mm = -n; mm <= n; mm++)
                rc[SH_IDX(n, mm)] = A * v[mm + n] / sqrt(sh_basis_norm2(n, mm));
        }
        double rlo;
        if (sh_genshape_radius_bounds(N, rc, &rlo, NULL, st)) {
            rcode = SH_ENOMEM;
            break;
        }
        if (rlo >= m->r_min_rel * rc[0] / (2 * sqrt(M_PI))) {
            rcode = SH_OK;
            break;
        }
    }
    if (tries)
        *tries = t > m->max_tries ? m->max_tries : t;
    gsl_rng_free(r);
    free(l);
    free(v);
    if (rcode == SH_ENOCONV)
        return sh_status_set(st, SH_ENOCONV, "generated grain %ld: no "
                             "star-shaped draw in %d tries (the sources' "
                             "spectra are too rough for a radial model)", k,
                             m->max_tries);
    return rcode;
}

int sh_genshape_shape(const sh_genshape_model *m, uint64_t seed, long k,
                      sh_shape **out, int *tries, sh_status *st)
{
    if (!out)
        return sh_status_set(st, SH_EUSAGE, "sh_genshape_shape: NULL");
    *out = NULL;
    if (!m)
        return sh_status_set(st, SH_EUSAGE, "sh_genshape_shape: NULL");
    int N = m->N;
    size_t nc = SH_NCOEF((size_t)N);
    double *rc = malloc(sizeof(double) * nc);
    sh_anm *a = sh_anm_alloc(N);
    int rcode;
    if (!rc || !a) {
        rcode = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    if ((rcode = sh_genshape_radial(m, seed, k, rc, tries, st)))
        goto done;
    /* complex a_nm with the reality symmetry, inverse of
     * sh_anm_radial_real */
    for (int n = 0; n <= N; n++) {
        a->re[SH_IDX(n, 0)] = rc[SH_IDX(n, 0)];
        a->im[SH_IDX(n, 0)] = 0;
        for (int mm = 1; mm <= n; mm++) {
            size_t kp = SH_IDX(n, mm), km = SH_IDX(n, -mm);
            double sg = (mm & 1) ? -1.0 : 1.0;
            a->re[kp] = rc[kp] / 2;
            a->im[kp] = -rc[km] / 2;
            a->re[km] = sg * a->re[kp];
            a->im[km] = -sg * a->im[kp];
        }
    }
    sh_shape *s = NULL;
    if ((rcode = sh_anm_to_shape(a, &s, st)))
        goto done;
    snprintf(s->name, sizeof s->name, "gen-%llu-%ld",
             (unsigned long long)seed, k);
    free(s->source);
    char buf[160];
    snprintf(buf, sizeof buf, "genshape: like %d grains, seed %llu, grain %ld",
             m->n_src, (unsigned long long)seed, k);
    s->source = malloc(strlen(buf) + 1);
    if (s->source)
        strcpy(s->source, buf);
    if ((rcode = sh_shape_prepare(s, st))) {
        sh_shape_free(s);
        goto done;
    }
    *out = s;
done:
    free(rc);
    sh_anm_free(a);
    return rcode;
}
