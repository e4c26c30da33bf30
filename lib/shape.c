/* SH-body shapes: fast surface evaluation, second chart, tessellation and
 * pose (see shdda/shape.h).
 *
 * Fast evaluation.  x(theta, phi) = sum_m [C_m(theta) cos m phi +
 * S_m(theta) sin m phi] with C_m = sum_n c_{n,m} Y-part.  The coefficients
 * are packed per chart, m-major as the Legendre table (lib/legendre.h), 8
 * doubles per (n, m): (-1)^m * (cx, cy, cz, 0, sx, sy, sz, 0), where c are
 * the m >= 0 (cosine) and s the m < 0 (sine) coefficients.  One pass over
 * the pack gives the six theta-sums for value, d/dtheta and d2/dtheta2 as
 * 8-wide fused multiply-adds; phi derivatives come from the trig factors.
 * The batched path evaluates 8 points per pass in structure-of-arrays form
 * so that the Legendre recurrence itself is vectorised across points.
 */
#define _GNU_SOURCE
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "shdda/shape.h"
#include "shdda/mass.h"
#include "legendre.h"

/* Batch width: 8 points per pass with AVX-512 (32 vector registers hold
 * the 18 accumulators), 4 with AVX/AVX2, 2 otherwise (SSE2). */
#if defined(__AVX512F__)
#define LANES 8
#elif defined(__AVX__)
#define LANES 4
#else
#define LANES 2
#endif
#define PACKW 8

struct sh_eval_ws {
    int N;
    sh_leg_tab tab;
    double *P, *dP, *d2P;       /* LEG_PAD_COUNT, single point (padded) */
    double *P8, *dP8, *d2P8;    /* LEG_COUNT x LANES, batch */
};

static void *xaligned(size_t bytes)
{
    size_t b = (bytes + 63) / 64 * 64;
    return aligned_alloc(64, b ? b : 64);
}

sh_eval_ws *sh_eval_ws_alloc(int N)
{
    if (N < 0 || N > SH_NMAX)
        return NULL;
    sh_eval_ws *w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    w->N = N;
    size_t n = LEG_COUNT(N), npad = LEG_PAD_COUNT(N);
    w->P = xaligned(3 * npad * sizeof(double));
    w->P8 = xaligned(3 * n * LANES * sizeof(double));
    if (!w->P || !w->P8 || sh_leg_tab_init(&w->tab, N)) {
        sh_eval_ws_free(w);
        return NULL;
    }
    memset(w->P, 0, 3 * npad * sizeof(double)); /* pads stay zero */
    memset(w->P8, 0, 3 * n * LANES * sizeof(double));
    w->dP = w->P + npad;
    w->d2P = w->dP + npad;
    w->dP8 = w->P8 + n * LANES;
    w->d2P8 = w->dP8 + n * LANES;
    return w;
}

void sh_eval_ws_free(sh_eval_ws *w)
{
    if (!w)
        return;
    sh_leg_tab_free(&w->tab);
    free(w->P);
    free(w->P8);
    free(w);
}

/* ---- allocation ---------------------------------------------------------*/
sh_shape *sh_shape_alloc(int N)
{
    if (N < 0 || N > SH_NMAX)
        return NULL;
    sh_shape *s = calloc(1, sizeof *s);
    if (!s)
        return NULL;
    s->N = N;
    s->nc = SH_NCOEF(N);
    s->coef = calloc(3 * (size_t)s->nc, sizeof(double));
    s->coef2 = calloc(3 * (size_t)s->nc, sizeof(double));
    if (!s->coef || !s->coef2) {
        sh_shape_free(s);
        return NULL;
    }
    strcpy(s->length_unit, "1");
    return s;
}

void sh_shape_free(sh_shape *s)
{
    if (!s)
        return;
    free(s->coef);
    free(s->coef2);
    free(s->source);
    free(s->pack[0]);
    free(s->pack[1]);
    free(s);
}

sh_shape *sh_shape_copy(const sh_shape *s)
{
    if (!s)
        return NULL;
    sh_shape *c = sh_shape_alloc(s->N);
    if (!c)
        return NULL;
    memcpy(c->coef, s->coef, 3 * (size_t)s->nc * sizeof(double));
    memcpy(c->coef2, s->coef2, 3 * (size_t)s->nc * sizeof(double));
    c->mass = s->mass;
    memcpy(c->name, s->name, sizeof c->name);
    memcpy(c->length_unit, s->length_unit, sizeof c->length_unit);
    if (s->source && !(c->source = strdup(s->source)))
        goto fail;
    for (int ch = 0; ch < 2; ch++) {
        if (!s->pack[ch])
            continue;
        size_t bytes = LEG_COUNT(s->N) * PACKW * sizeof(double);
        if (!(c->pack[ch] = xaligned(bytes)))
            goto fail;
        memcpy(c->pack[ch], s->pack[ch], bytes);
    }
    c->prepared = s->prepared;
    return c;
fail:
    sh_shape_free(c);
    return NULL;
}

/* ---- packing ------------------------------------------------------------*/
static double *pack_coef(int N, const double *coef)
{
    int nc = SH_NCOEF(N);
    double *p = xaligned(LEG_COUNT(N) * PACKW * sizeof(double));
    if (!p)
        return NULL;
    for (int m = 0; m <= N; m++) {
        double sg = (m & 1) ? -1.0 : 1.0;
        for (int n = m; n <= N; n++) {
            double *q = p + PACKW * LEG_IDX(N, n, m);
            int ip = SH_IDX(n, m), in = SH_IDX(n, -m);
            for (int c = 0; c < 3; c++) {
                q[c] = sg * coef[c * nc + ip];
                q[4 + c] = m ? sg * coef[c * nc + in] : 0.0;
            }
            q[3] = q[7] = 0.0;
        }
    }
    return p;
}

/* ---- trig table helper: cos(m phi), sin(m phi) by rotation, re-anchored
 * every 16 orders (not past N: the value after the last order is unused,
 * and at N = 15 the re-anchoring sincos was 2 % of an evaluation) */
static inline void trig_next(int m, int N, double phi, double c1, double s1,
                             double *cm, double *sm)
{
    double cn = *cm * c1 - *sm * s1;
    double sn = *sm * c1 + *cm * s1;
    if (((m + 1) & 15) == 0 && m < N) {
        cn = cos((m + 1) * phi);
        sn = sin((m + 1) * phi);
    }
    *cm = cn;
    *sm = sn;
}

/* ---- single point -------------------------------------------------------*/
/* GCC vector extensions: portable (split into narrower registers or scalar
 * code where the target lacks them), 256-bit AVX2/AVX-512 on this machine.
 * A pack entry is two v4d: (cx, cy, cz, 0) and (sx, sy, sz, 0). */
typedef double v4d __attribute__((vector_size(32), aligned(32)));

#ifndef __AVX__
/* Without AVX, GCC lowers scalar-times-vector through the stack (store-
 * forwarding stalls): use plain arrays that it vectorises with SSE2. */
static inline __attribute__((always_inline)) void
eval_one(const double *restrict pack, int N, const sh_eval_ws *w,
         double theta, double phi, int order, sh_surf_point *out)
{
    const double *P = w->P, *dP = w->dP, *d2P = w->d2P;
    double st, ct, sp, cp;
    sincos(theta, &st, &ct);
    sincos(phi, &sp, &cp);
    sh_leg_eval_padded(&w->tab, ct, st, w->P,
                       order >= 1 ? w->dP : NULL, order >= 2 ? w->d2P : NULL);
    double x[3] = {0}, xt[3] = {0}, xp[3] = {0}, xtt[3] = {0}, xtp[3] = {0},
           xpp[3] = {0};
    double cm = 1.0, sm = 0.0;
    int k = 0;
    for (int m = 0; m <= N; m++) {
        double a0[PACKW] = {0}, a1[PACKW] = {0}, a2[PACKW] = {0};
        for (int n = m, j = LEG_PIDX(w->N, m, m); n <= N; n++, k++, j++) {
            const double *q = pack + PACKW * k;
            double p = P[j];
            for (int i = 0; i < PACKW; i++)
                a0[i] += p * q[i];
            if (order >= 1) {
                double d = dP[j];
                for (int i = 0; i < PACKW; i++)
                    a1[i] += d * q[i];
            }
            if (order >= 2) {
                double d = d2P[j];
                for (int i = 0; i < PACKW; i++)
                    a2[i] += d * q[i];
            }
        }
        double dm = m;
        for (int c = 0; c < 3; c++) {
            double v = a0[c] * cm + a0[4 + c] * sm;
            x[c] += v;
            if (order >= 1) {
                xt[c] += a1[c] * cm + a1[4 + c] * sm;
                xp[c] += dm * (a0[4 + c] * cm - a0[c] * sm);
            }
            if (order >= 2) {
                xtt[c] += a2[c] * cm + a2[4 + c] * sm;
                xtp[c] += dm * (a1[4 + c] * cm - a1[c] * sm);
                xpp[c] -= dm * dm * v;
            }
        }
        trig_next(m, N, phi, cp, sp, &cm, &sm);
    }
    for (int c = 0; c < 3; c++) {
        out->x[c] = x[c];
        out->xt[c] = xt[c];
        out->xp[c] = xp[c];
        out->xtt[c] = xtt[c];
        out->xtp[c] = xtp[c];
        out->xpp[c] = xpp[c];
    }
}
#else
static inline __attribute__((always_inline)) void
eval_one(const double *restrict pack, int N, const sh_eval_ws *w,
         double theta, double phi, int order, sh_surf_point *out)
{
    const double *P = w->P, *dP = w->dP, *d2P = w->d2P;
    double st, ct, sp, cp;
    sincos(theta, &st, &ct);
    sincos(phi, &sp, &cp);
    sh_leg_eval_padded(&w->tab, ct, st, w->P,
                       order >= 1 ? w->dP : NULL, order >= 2 ? w->d2P : NULL);
    const v4d *q = (const v4d *)pack;
    const v4d z = {0, 0, 0, 0};
    v4d x = z, xt = z, xp = z, xtt = z, xtp = z, xpp = z;
    double cm = 1.0, sm = 0.0;
    int k = 0;
    for (int m = 0; m <= N; m++) {
        /* two accumulator sets (even/odd n) halve the FMA dependency chain */
        v4d c0 = z, s0 = z, c1 = z, s1 = z, c2 = z, s2 = z;
        v4d e0 = z, f0 = z, e1 = z, f1 = z, e2 = z, f2 = z;
        int n = m, j = LEG_PIDX(w->N, m, m);
#ifdef __AVX__
        for (; n + 1 <= N; n += 2, k += 2, j += 2) {
            v4d qc = q[2 * k], qs = q[2 * k + 1], rc = q[2 * k + 2], rs = q[2 * k + 3];
            double p = P[j], pn = P[j + 1];
            c0 += p * qc; s0 += p * qs; e0 += pn * rc; f0 += pn * rs;
            if (order >= 1) {
                double d = dP[j], dn = dP[j + 1];
                c1 += d * qc; s1 += d * qs; e1 += dn * rc; f1 += dn * rs;
            }
            if (order >= 2) {
                double d = d2P[j], dn = d2P[j + 1];
                c2 += d * qc; s2 += d * qs; e2 += dn * rc; f2 += dn * rs;
            }
        }
#endif
        /* (without AVX only 16 vector registers: one accumulator set) */
        for (; n <= N; n++, k++, j++) {
            v4d qc = q[2 * k], qs = q[2 * k + 1];
            c0 += P[j] * qc; s0 += P[j] * qs;
            if (order >= 1) { c1 += dP[j] * qc; s1 += dP[j] * qs; }
            if (order >= 2) { c2 += d2P[j] * qc; s2 += d2P[j] * qs; }
        }
        c0 += e0; s0 += f0;
        double dm = m;
        x += cm * c0 + sm * s0;
        if (order >= 1) {
            c1 += e1; s1 += f1;
            xt += cm * c1 + sm * s1;
            xp += dm * (cm * s0 - sm * c0);
        }
        if (order >= 2) {
            c2 += e2; s2 += f2;
            xtt += cm * c2 + sm * s2;
            xtp += dm * (cm * s1 - sm * c1);
            xpp -= (dm * dm) * (cm * c0 + sm * s0);
        }
        trig_next(m, N, phi, cp, sp, &cm, &sm);
    }
    for (int c = 0; c < 3; c++) {
        out->x[c] = x[c];
        out->xt[c] = xt[c];
        out->xp[c] = xp[c];
        out->xtt[c] = xtt[c];
        out->xtp[c] = xtp[c];
        out->xpp[c] = xpp[c];
    }
}

#endif /* __AVX__ */

/* a workspace below the shape's degree cannot hold its Legendre values:
 * NaN output instead of reading past them */
static void eval_nan(size_t n, sh_surf_point *out)
{
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++)
            out[i].x[c] = out[i].xt[c] = out[i].xp[c] = out[i].xtt[c] = out[i].xtp[c] = out[i].xpp[c] = NAN;
}

void sh_shape_eval(const sh_shape *s, int chart, double theta, double phi,
                   int order, sh_surf_point *out, sh_eval_ws *w)
{
    if (w->N < s->N) {
        eval_nan(1, out);
        return;
    }
    const double *pack = s->pack[chart ? 1 : 0];
    switch (order) {
    case 0: eval_one(pack, s->N, w, theta, phi, 0, out); break;
    case 1: eval_one(pack, s->N, w, theta, phi, 1, out); break;
    default: eval_one(pack, s->N, w, theta, phi, 2, out); break;
    }
}

/* ---- batch of LANES points ----------------------------------------------*/
static void leg_eval8(const sh_leg_tab *t, const double *x, const double *s,
                      double *restrict P, double *restrict dP,
                      double *restrict d2P, int order)
{
    const int N = t->N;
    double pmm[LANES];
    for (int l = 0; l < LANES; l++)
        pmm[l] = 0.28209479177387814347;
    for (int m = 0; m <= N; m++) {
        if (m) {
            double dg = t->diag[m];
#pragma omp simd
            for (int l = 0; l < LANES; l++)
                pmm[l] *= dg * s[l];
        }
        int k0 = LEG_IDX(N, m, m);
        double *p1 = P + LANES * k0;
#pragma omp simd
        for (int l = 0; l < LANES; l++)
            p1[l] = pmm[l];
        for (int n = m + 1; n <= N; n++) {
            int k = k0 + (n - m);
            double a = t->rec_a[k], b = t->rec_b[k];
            double *pk = P + LANES * k;
            const double *pa = pk - LANES;
            const double *pb = (n - m >= 2) ? pk - 2 * LANES : NULL;
            if (pb) {
#pragma omp simd
                for (int l = 0; l < LANES; l++)
                    pk[l] = a * (x[l] * pa[l] - b * pb[l]);
            } else {
#pragma omp simd
                for (int l = 0; l < LANES; l++)
                    pk[l] = a * x[l] * pa[l];
            }
        }
    }
    for (int d = 1; d <= order && d <= 2; d++) {
        const double *F = d == 1 ? P : dP;
        double *G = d == 1 ? dP : d2P;
        for (int m = 0; m <= N; m++) {
            for (int n = m; n <= N; n++) {
                int k = LEG_IDX(N, n, m);
                double lo = t->lad_lo[k], hi = t->lad_hi[k];
                double *g = G + LANES * k;
                const double *up = (m + 1 <= n) ? F + LANES * LEG_IDX(N, n, m + 1) : NULL;
                if (m == 0) {
                    if (up) {
#pragma omp simd
                        for (int l = 0; l < LANES; l++)
                            g[l] = lo * up[l];
                    } else {
                        for (int l = 0; l < LANES; l++)
                            g[l] = 0.0;
                    }
                } else {
                    const double *dn = F + LANES * LEG_IDX(N, n, m - 1);
                    if (up) {
#pragma omp simd
                        for (int l = 0; l < LANES; l++)
                            g[l] = lo * dn[l] - hi * up[l];
                    } else {
#pragma omp simd
                        for (int l = 0; l < LANES; l++)
                            g[l] = lo * dn[l];
                    }
                }
            }
        }
    }
}

typedef double vL __attribute__((vector_size(8 * LANES), aligned(8 * LANES)));

static inline __attribute__((always_inline)) void
eval_block(const double *restrict pack, int N, sh_eval_ws *w,
           const double *theta, const double *phi, int cnt, int order,
           sh_surf_point *out)
{
    vL xs, ss, c1, s1, cm, sm;
    for (int l = 0; l < LANES; l++) {
        double t = l < cnt ? theta[l] : 1.0, p = l < cnt ? phi[l] : 0.0;
        double a, b;
        sincos(t, &a, &b);
        ss[l] = a;
        xs[l] = b;
        sincos(p, &a, &b);
        s1[l] = a;
        c1[l] = b;
        cm[l] = 1.0;
        sm[l] = 0.0;
    }
    double xa[LANES], sa[LANES];
    memcpy(xa, &xs, sizeof xa);
    memcpy(sa, &ss, sizeof sa);
    leg_eval8(&w->tab, xa, sa, w->P8, w->dP8, w->d2P8, order);
    const vL *P = (const vL *)w->P8, *dP = (const vL *)w->dP8,
              *d2P = (const vL *)w->d2P8;
    const vL z = {0};
    /* X[d][c]: d = x, xt, xp, xtt, xtp, xpp; c = coordinate */
    vL X0[3] = {z, z, z}, X1[3] = {z, z, z}, X2[3] = {z, z, z},
        X3[3] = {z, z, z}, X4[3] = {z, z, z}, X5[3] = {z, z, z};
    int k = 0;
    for (int m = 0; m <= N; m++) {
        vL a0[6] = {z, z, z, z, z, z}, a1[6] = {z, z, z, z, z, z},
            a2[6] = {z, z, z, z, z, z};
        /* the Legendre values are laid out for the workspace's degree */
        for (int n = m, kp = LEG_IDX(w->N, m, m); n <= N; n++, k++, kp++) {
            const double *q = pack + PACKW * k;
            vL p = P[kp];
            a0[0] += q[0] * p; a0[1] += q[1] * p; a0[2] += q[2] * p;
            a0[3] += q[4] * p; a0[4] += q[5] * p; a0[5] += q[6] * p;
            if (order >= 1) {
                vL d = dP[kp];
                a1[0] += q[0] * d; a1[1] += q[1] * d; a1[2] += q[2] * d;
                a1[3] += q[4] * d; a1[4] += q[5] * d; a1[5] += q[6] * d;
            }
            if (order >= 2) {
                vL d = d2P[kp];
                a2[0] += q[0] * d; a2[1] += q[1] * d; a2[2] += q[2] * d;
                a2[3] += q[4] * d; a2[4] += q[5] * d; a2[5] += q[6] * d;
            }
        }
        double dm = m, dm2 = (double)m * m;
        for (int c = 0; c < 3; c++) {
            vL v = a0[c] * cm + a0[3 + c] * sm;
            X0[c] += v;
            if (order >= 1) {
                X1[c] += a1[c] * cm + a1[3 + c] * sm;
                X2[c] += dm * (a0[3 + c] * cm - a0[c] * sm);
            }
            if (order >= 2) {
                X3[c] += a2[c] * cm + a2[3 + c] * sm;
                X4[c] += dm * (a1[3 + c] * cm - a1[c] * sm);
                X5[c] -= dm2 * v;
            }
        }
        if (((m + 1) & 15) == 0 && m < N) {
            for (int l = 0; l < LANES; l++) {
                double p = l < cnt ? phi[l] : 0.0, a, b;
                sincos((m + 1) * p, &a, &b);
                sm[l] = a;
                cm[l] = b;
            }
        } else {
            vL cn = cm * c1 - sm * s1;
            sm = sm * c1 + cm * s1;
            cm = cn;
        }
    }
    for (int l = 0; l < cnt; l++) {
        for (int c = 0; c < 3; c++) {
            out[l].x[c] = X0[c][l];
            out[l].xt[c] = X1[c][l];
            out[l].xp[c] = X2[c][l];
            out[l].xtt[c] = X3[c][l];
            out[l].xtp[c] = X4[c][l];
            out[l].xpp[c] = X5[c][l];
        }
    }
}

void sh_shape_eval_batch(const sh_shape *s, int chart, size_t n,
                         const double *theta, const double *phi, int order,
                         sh_surf_point *out, sh_eval_ws *w)
{
    if (w->N < s->N) {
        eval_nan(n, out);
        return;
    }
    const double *pack = s->pack[chart ? 1 : 0];
    for (size_t i = 0; i < n; i += LANES) {
        int cnt = (n - i) < LANES ? (int)(n - i) : LANES;
        switch (order) {
        case 0: eval_block(pack, s->N, w, theta + i, phi + i, cnt, 0, out + i); break;
        case 1: eval_block(pack, s->N, w, theta + i, phi + i, cnt, 1, out + i); break;
        default: eval_block(pack, s->N, w, theta + i, phi + i, cnt, 2, out + i); break;
        }
    }
}

/* ---- slow reference evaluation from any coefficient matrix ---------------*/
void sh_coef_eval(int N, const double *coef, double theta, double phi,
                  int order, sh_surf_point *out, sh_basis_ws *ws)
{
    int nc = SH_NCOEF(N);
    /* the workspace holds the basis arrays after the Legendre tables; use
     * a stack buffer for N <= 30 and the heap beyond */
    double sbuf[6 * SH_NCOEF(30)];
    double *buf = N <= 30 ? sbuf : malloc(6 * (size_t)nc * sizeof(double));
    memset(out, 0, sizeof *out);
    if (!buf)
        return;
    double *Y = buf, *Yt = Y + nc, *Yp = Yt + nc, *Ytt = Yp + nc,
           *Ytp = Ytt + nc, *Ypp = Ytp + nc;
    sh_basis_eval(N, theta, phi, Y, order >= 1 ? Yt : NULL,
                  order >= 1 ? Yp : NULL, order >= 2 ? Ytt : NULL,
                  order >= 2 ? Ytp : NULL, order >= 2 ? Ypp : NULL, ws);
    for (int c = 0; c < 3; c++) {
        const double *cc = coef + (size_t)c * nc;
        double v[6] = {0};
        for (int k = 0; k < nc; k++) {
            v[0] += cc[k] * Y[k];
            if (order >= 1) {
                v[1] += cc[k] * Yt[k];
                v[2] += cc[k] * Yp[k];
            }
            if (order >= 2) {
                v[3] += cc[k] * Ytt[k];
                v[4] += cc[k] * Ytp[k];
                v[5] += cc[k] * Ypp[k];
            }
        }
        out->x[c] = v[0];
        out->xt[c] = v[1];
        out->xp[c] = v[2];
        out->xtt[c] = v[3];
        out->xtp[c] = v[4];
        out->xpp[c] = v[5];
    }
    if (buf != sbuf)
        free(buf);
}

/* ---- geometry helpers ---------------------------------------------------*/
static void cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}
static double dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

double sh_surf_normal(const sh_surf_point *p, double n[3])
{
    double c[3];
    cross3(p->xt, p->xp, c);
    double l = sqrt(dot3(c, c));
    if (l > 0 && isfinite(l)) {
        n[0] = c[0] / l;
        n[1] = c[1] / l;
        n[2] = c[2] / l;
    } else {
        n[0] = n[1] = n[2] = 0.0;
        l = 0.0;
    }
    return l;
}

void sh_surf_fundamental(const sh_surf_point *p, double *E, double *F,
                         double *G, double *L, double *M, double *N)
{
    double n[3];
    sh_surf_normal(p, n);
    *E = dot3(p->xt, p->xt);
    *F = dot3(p->xt, p->xp);
    *G = dot3(p->xp, p->xp);
    *L = dot3(p->xtt, n);
    *M = dot3(p->xtp, n);
    *N = dot3(p->xpp, n);
}

/* chart 1 direction u' relates to chart 0 direction u by u = Q u',
 * Q = [[0,0,1],[0,1,0],[-1,0,0]] */
static void dir_of(double t, double p, double u[3])
{
    double st = sin(t);
    u[0] = st * cos(p);
    u[1] = st * sin(p);
    u[2] = cos(t);
}
static void angles_of(const double u[3], double *t, double *p)
{
    *t = atan2(sqrt(u[0] * u[0] + u[1] * u[1]), u[2]);
    double a = atan2(u[1], u[0]);
    if (a < 0)
        a += 2.0 * M_PI;
    if (a >= 2.0 * M_PI)
        a = 0.0;
    *p = a;
}

void sh_chart_map(int from, double theta, double phi, double *theta_out,
                  double *phi_out)
{
    double u[3], v[3];
    dir_of(theta, phi, u);
    if (from == 0) { /* u' = Q^T u */
        v[0] = -u[2];
        v[1] = u[1];
        v[2] = u[0];
    } else {         /* u = Q u' */
        v[0] = u[2];
        v[1] = u[1];
        v[2] = -u[0];
    }
    angles_of(v, theta_out, phi_out);
}

/* Coefficients of chart 1 by exact quadrature projection: x_1 is a
 * degree-N band-limited function of u', so K = N+2 Gauss-Legendre nodes in
 * cos(theta') and M = 2N+2 trapezoid nodes in phi' integrate x_1 * Y_k
 * (degree 2N) exactly. */
static int make_chart2(sh_shape *s)
{
    const int N = s->N, nc = s->nc, K = N + 2, M = 2 * N + 2;
    double *gx = malloc(2 * (size_t)K * sizeof(double)), *gw = gx + K;
    double *Y = malloc((size_t)nc * sizeof(double));
    sh_basis_ws *bw = sh_basis_ws_alloc(N);
    sh_eval_ws *ew = sh_eval_ws_alloc(N);
    int rc = -1;
    if (!gx || !Y || !bw || !ew || sh_gauss_legendre(K, gx, gw))
        goto done;
    memset(s->coef2, 0, 3 * (size_t)nc * sizeof(double));
    for (int i = 0; i < K; i++) {
        double t = acos(gx[i]);
        for (int j = 0; j < M; j++) {
            double p = 2.0 * M_PI * j / M, t0, p0;
            sh_chart_map(1, t, p, &t0, &p0);
            sh_surf_point sp;
            sh_shape_eval(s, 0, t0, p0, 0, &sp, ew);
            sh_basis_eval(N, t, p, Y, NULL, NULL, NULL, NULL, NULL, bw);
            double w = gw[i] * 2.0 * M_PI / M;
            for (int k = 0; k < nc; k++) {
                double f = w * Y[k];
                s->coef2[k] += f * sp.x[0];
                s->coef2[nc + k] += f * sp.x[1];
                s->coef2[2 * nc + k] += f * sp.x[2];
            }
        }
    }
    for (int n = 0; n <= N; n++)
        for (int m = -n; m <= n; m++) {
            int k = SH_IDX(n, m);
            double inv = 1.0 / sh_basis_norm2(n, m);
            for (int c = 0; c < 3; c++)
                s->coef2[c * nc + k] *= inv;
        }
    rc = 0;
done:
    free(gx);
    free(Y);
    sh_basis_ws_free(bw);
    sh_eval_ws_free(ew);
    return rc;
}

int sh_shape_prepare(sh_shape *s, sh_status *st)
{
    sh_init();
    if (!s || !s->coef)
        return sh_status_set(st, SH_EUSAGE, "no shape");
    for (int i = 0; i < 3 * s->nc; i++)
        if (!isfinite(s->coef[i])) {
            int c = i / s->nc, k = i % s->nc, n = (int)floor(sqrt((double)k));
            return sh_status_set(st, SH_EINVAL,
                                 "coefficient %c(n=%d, m=%d) is not finite (%g)",
                                 "xyz"[c], n, k - n * n - n, s->coef[i]);
        }
    free(s->pack[0]);
    free(s->pack[1]);
    s->pack[1] = NULL;
    s->prepared = 0;
    if (!(s->pack[0] = pack_coef(s->N, s->coef)))
        return sh_status_set(st, SH_ENOMEM, "out of memory packing degree %d", s->N);
    if (make_chart2(s) || !(s->pack[1] = pack_coef(s->N, s->coef2)))
        return sh_status_set(st, SH_ENOMEM, "out of memory for the second chart");
    int rc = sh_mass_exact(s, &s->mass, st);
    if (rc)
        return rc;
    s->prepared = 1;
    return SH_OK;
}

/* ---- tessellation -------------------------------------------------------*/
int sh_shape_grid(const sh_shape *s, int nt, int np, double *xyz,
                  sh_eval_ws *w)
{
    if (nt < 2 || np < 3)
        return SH_EUSAGE;
    double th[LANES], ph[LANES];
    sh_surf_point sp[LANES];
    size_t total = (size_t)nt * np, i = 0;
    while (i < total) {
        int cnt = 0;
        for (; cnt < LANES && i + cnt < total; cnt++) {
            size_t q = i + cnt;
            th[cnt] = (q / np + 0.5) * M_PI / nt;
            ph[cnt] = 2.0 * M_PI * (double)(q % np) / np;
        }
        sh_shape_eval_batch(s, 0, cnt, th, ph, 0, sp, w);
        for (int l = 0; l < cnt; l++)
            memcpy(xyz + 3 * (i + l), sp[l].x, 3 * sizeof(double));
        i += cnt;
    }
    return SH_OK;
}

int sh_shape_mesh(const sh_shape *s, int nt, int np, double *xyz, int *tri,
                  sh_eval_ws *w)
{
    int rc = sh_shape_grid(s, nt, np, xyz, w);
    if (rc)
        return rc;
    sh_surf_point sp;
    int vn = nt * np, vs = nt * np + 1, t = 0;
    sh_shape_eval(s, 0, 0.0, 0.0, 0, &sp, w);
    memcpy(xyz + 3 * (size_t)vn, sp.x, 3 * sizeof(double));
    sh_shape_eval(s, 0, M_PI, 0.0, 0, &sp, w);
    memcpy(xyz + 3 * (size_t)vs, sp.x, 3 * sizeof(double));
#define V(i, j) ((i) * np + ((j) % np))
    for (int j = 0; j < np; j++) {
        tri[3 * t] = vn; tri[3 * t + 1] = V(0, j); tri[3 * t + 2] = V(0, j + 1); t++;
    }
    for (int i = 0; i + 1 < nt; i++)
        for (int j = 0; j < np; j++) {
            tri[3 * t] = V(i, j); tri[3 * t + 1] = V(i + 1, j); tri[3 * t + 2] = V(i, j + 1); t++;
            tri[3 * t] = V(i, j + 1); tri[3 * t + 1] = V(i + 1, j); tri[3 * t + 2] = V(i + 1, j + 1); t++;
        }
    for (int j = 0; j < np; j++) {
        tri[3 * t] = vs; tri[3 * t + 1] = V(nt - 1, j + 1); tri[3 * t + 2] = V(nt - 1, j); t++;
    }
#undef V
    return SH_OK;
}

/* ---- pose ---------------------------------------------------------------*/
void sh_pose_identity(sh_pose *p)
{
    memset(p, 0, sizeof *p);
    p->q[0] = 1.0;
    p->scale = 1.0;
}

void sh_quat_to_mat(const double q[4], double R[9])
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double n = w * w + x * x + y * y + z * z, s = n > 0 ? 2.0 / n : 0.0;
    R[0] = 1 - s * (y * y + z * z); R[1] = s * (x * y - w * z); R[2] = s * (x * z + w * y);
    R[3] = s * (x * y + w * z); R[4] = 1 - s * (x * x + z * z); R[5] = s * (y * z - w * x);
    R[6] = s * (x * z - w * y); R[7] = s * (y * z + w * x); R[8] = 1 - s * (x * x + y * y);
}

void sh_euler_to_mat(double rx, double ry, double rz, double R[9])
{
    double cx = cos(rx), sx = sin(rx), cy = cos(ry), sy = sin(ry), cz = cos(rz), sz = sin(rz);
    R[0] = cy * cz; R[1] = sx * sy * cz - cx * sz; R[2] = cx * sy * cz + sx * sz;
    R[3] = cy * sz; R[4] = sx * sy * sz + cx * cz; R[5] = cx * sy * sz - sx * cz;
    R[6] = -sy;     R[7] = sx * cy;                R[8] = cx * cy;
}

void sh_mat_to_quat(const double R[9], double q[4])
{
    double tr = R[0] + R[4] + R[8];
    if (tr > 0) {
        double s = 2.0 * sqrt(1.0 + tr);
        q[0] = 0.25 * s;
        q[1] = (R[7] - R[5]) / s;
        q[2] = (R[2] - R[6]) / s;
        q[3] = (R[3] - R[1]) / s;
    } else if (R[0] > R[4] && R[0] > R[8]) {
        double s = 2.0 * sqrt(1.0 + R[0] - R[4] - R[8]);
        q[0] = (R[7] - R[5]) / s;
        q[1] = 0.25 * s;
        q[2] = (R[1] + R[3]) / s;
        q[3] = (R[2] + R[6]) / s;
    } else if (R[4] > R[8]) {
        double s = 2.0 * sqrt(1.0 + R[4] - R[0] - R[8]);
        q[0] = (R[2] - R[6]) / s;
        q[1] = (R[1] + R[3]) / s;
        q[2] = 0.25 * s;
        q[3] = (R[5] + R[7]) / s;
    } else {
        double s = 2.0 * sqrt(1.0 + R[8] - R[0] - R[4]);
        q[0] = (R[3] - R[1]) / s;
        q[1] = (R[2] + R[6]) / s;
        q[2] = (R[5] + R[7]) / s;
        q[3] = 0.25 * s;
    }
    if (q[0] < 0)
        for (int i = 0; i < 4; i++)
            q[i] = -q[i];
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int i = 0; i < 4; i++)
        q[i] /= n;
}

void sh_pose_apply(const sh_pose *p, const sh_shape *s, const double xb[3],
                   double xw[3])
{
    double R[9], d[3];
    sh_quat_to_mat(p->q, R);
    for (int i = 0; i < 3; i++)
        d[i] = xb[i] - s->mass.centroid[i];
    for (int i = 0; i < 3; i++)
        xw[i] = p->pos[i] + p->scale * (R[3 * i] * d[0] + R[3 * i + 1] * d[1] + R[3 * i + 2] * d[2]);
}

void sh_pose_world_coef(const sh_pose *p, const sh_shape *s, double *cw)
{
    const double Y00 = 0.28209479177387814347; /* 1/(2 sqrt(pi)) */
    double R[9];
    int nc = s->nc;
    sh_quat_to_mat(p->q, R);
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < nc; k++)
            cw[i * nc + k] = p->scale * (R[3 * i] * s->coef[k] + R[3 * i + 1] * s->coef[nc + k] +
                                         R[3 * i + 2] * s->coef[2 * nc + k]);
    for (int i = 0; i < 3; i++) {
        double rc = R[3 * i] * s->mass.centroid[0] + R[3 * i + 1] * s->mass.centroid[1] +
                    R[3 * i + 2] * s->mass.centroid[2];
        cw[i * nc] += (p->pos[i] - p->scale * rc) / Y00;
    }
}
