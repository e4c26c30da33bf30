/* Normalised associated Legendre functions with ladder derivatives
 * (see lib/legendre.h).  The three-term recurrence in n for fixed m on fully
 * normalised functions is stable to very high degree; sin^m theta factors
 * underflow gracefully to 0 near the poles, never to NaN. */
#include <math.h>
#include <stdlib.h>
#include "legendre.h"

void sh_leg_tab_free(sh_leg_tab *t)
{
    if (!t)
        return;
    free(t->rec_a);
    free(t->grec);
    t->grec = NULL;
    t->rec_a = t->rec_b = t->lad_lo = t->lad_hi = t->diag = t->sub = NULL;
}

int sh_leg_tab_init(sh_leg_tab *t, int N)
{
    size_t n = LEG_COUNT(N);
    t->N = N;
    /* one block: 4 tables of n, 2 of N+1 */
    size_t np = LEG_PAD_COUNT(N);
    t->rec_a = malloc((4 * n + 2 * (size_t)(N + 1) + 2 * np) * sizeof(double));
    t->grec = malloc(((size_t)(N + 1) / 4 * (N + 1) * 8 + 1) * sizeof(double));
    if (!t->rec_a || !t->grec) {
        free(t->rec_a);
        free(t->grec);
        t->rec_a = t->grec = NULL;
        return -1;
    }
    t->padA = t->rec_a + 4 * n + 2 * (size_t)(N + 1);
    t->padB = t->padA + np;
    for (size_t i = 0; i < 2 * np; i++)
        t->padA[i] = 0.0;
    t->rec_b = t->rec_a + n;
    t->lad_lo = t->rec_b + n;
    t->lad_hi = t->lad_lo + n;
    t->diag = t->lad_hi + n;
    t->sub = t->diag + (N + 1);
    for (int m = 0; m <= N; m++) {
        t->diag[m] = m ? sqrt((2.0 * m + 1.0) / (2.0 * m)) : 0.0;
        t->sub[m] = sqrt(2.0 * m + 3.0);
        for (int l = m; l <= N; l++) {
            int k = LEG_IDX(N, l, m);
            double dl = l, dm = m;
            if (l > m) {
                t->rec_a[k] = sqrt((4.0 * dl * dl - 1.0) / (dl * dl - dm * dm));
                t->rec_b[k] = sqrt(((dl - 1) * (dl - 1) - dm * dm) /
                                   (4.0 * (dl - 1) * (dl - 1) - 1.0));
            } else {
                t->rec_a[k] = t->rec_b[k] = 0.0;
            }
            int kp = LEG_PIDX(N, l, m);
            if (m == 0) {
                t->lad_lo[k] = -sqrt(dl * (dl + 1.0));
                t->lad_hi[k] = 0.0;
                t->padA[kp] = 0.0;
                t->padB[kp] = t->lad_lo[k];
            } else {
                t->lad_lo[k] = 0.5 * sqrt((dl + dm) * (dl - dm + 1.0));
                t->lad_hi[k] = 0.5 * sqrt((dl + dm + 1.0) * (dl - dm));
                t->padA[kp] = t->lad_lo[k];
                t->padB[kp] = -t->lad_hi[k];
            }
        }
    }
    for (int g = 0; g < (N + 1) / 4; g++)
        for (int i = 0; i <= N; i++)
            for (int j = 0; j < 4; j++) {
                int m = 4 * g + j, l = m + i;
                double *q = t->grec + ((size_t)g * (N + 1) + i) * 8;
                q[j] = i >= 1 && l <= N ? t->rec_a[LEG_IDX(N, l, m)] : 0.0;
                q[4 + j] = i >= 1 && l <= N ? t->rec_b[LEG_IDX(N, l, m)] : 0.0;
            }
    return 0;
}

/* ladder: dF^m = lo F^{m-1} - hi F^{m+1} (m >= 1), dF^0 = lo0 F^1.
 * Walked column by column: with i = n - m, entry (n, m-1) is i+1 in column
 * m-1 and (n, m+1) is i-1 in column m+1, so each column is one
 * vectorisable loop. */
static void ladder(const sh_leg_tab *t, const double *restrict F,
                   double *restrict dF)
{
    const int N = t->N;
    const double *lo = t->lad_lo, *hi = t->lad_hi;
    /* m = 0 */
    dF[0] = 0.0;
    {
        const int k1 = LEG_IDX(N, 1, 1);
        for (int i = 1; i <= N; i++)
            dF[i] = lo[i] * F[k1 + i - 1];
    }
    for (int m = 1; m <= N; m++) {
        const int km = LEG_IDX(N, m, m), kd = LEG_IDX(N, m - 1, m - 1);
        const int ku = m < N ? LEG_IDX(N, m + 1, m + 1) : 0;
        dF[km] = lo[km] * F[kd + 1];
        for (int i = 1; i <= N - m; i++)
            dF[km + i] = lo[km + i] * F[kd + i + 1] - hi[km + i] * F[ku + i - 1];
    }
}

void sh_leg_eval_padded(const sh_leg_tab *t, double x, double s,
                        double *restrict P, double *restrict dP,
                        double *restrict d2P)
{
    const int N = t->N, off = N + 1, len = (N + 1) * (N + 2);
    double pmm = 0.28209479177387814347; /* 1/sqrt(4 pi) */
    /* full groups of 4 columns: the four recurrences in l side by side (the
     * same operations per lane as the scalar loop below, so the same
     * values).  A lane past its column's end computes 0 (zero weights) and
     * stores it into the column's trailing pad, which holds m + 1 >= 1 zeros
     * (lane j runs at most j steps past its end) */
    const int ng = (N + 1) / 4;
    double pm[4];
    for (int g = 0; g < ng; g++) {
        const int m0 = 4 * g;
        for (int j = 0; j < 4; j++) {
            int m = m0 + j;
            if (m)
                pmm *= t->diag[m] * s;
            pm[j] = pmm;
        }
        double *c0 = P + LEG_PIDX(N, m0, m0), *c1 = c0 + (N + 2), *c2 = c1 + (N + 2),
               *c3 = c2 + (N + 2);
        typedef double v4 __attribute__((vector_size(32)));
        v4 p1 = {pm[0], pm[1], pm[2], pm[3]}, p0 = {0, 0, 0, 0};
        c0[0] = pm[0];
        c1[0] = pm[1];
        c2[0] = pm[2];
        c3[0] = pm[3];
        const double *q = t->grec + (size_t)g * (N + 1) * 8;
        for (int i = 1; i <= N - m0; i++) {
            v4 a, b;
            __builtin_memcpy(&a, q + 8 * i, sizeof a);
            __builtin_memcpy(&b, q + 8 * i + 4, sizeof b);
            v4 p = a * (x * p1 - b * p0);
            c0[i] = p[0];
            c1[i] = p[1];
            c2[i] = p[2];
            c3[i] = p[3];
            p0 = p1;
            p1 = p;
        }
    }
    for (int m = 4 * ng; m <= N; m++) {
        if (m)
            pmm *= t->diag[m] * s;
        int k0 = LEG_IDX(N, m, m), kp = LEG_PIDX(N, m, m);
        P[kp] = pmm;
        double p1 = pmm, p0 = 0.0;
        for (int l = m + 1; l <= N; l++) {
            int k = k0 + (l - m);
            double p = t->rec_a[k] * (x * p1 - t->rec_b[k] * p0);
            P[kp + (l - m)] = p;
            p0 = p1;
            p1 = p;
        }
    }
    if (!dP)
        return;
    const double *A = t->padA + off, *B = t->padB + off;
    double *F = P + off, *G = dP + off;
#pragma omp simd
    for (int i = 0; i < len; i++)
        G[i] = A[i] * F[i - off] + B[i] * F[i + off];
    if (!d2P)
        return;
    double *H = d2P + off;
#pragma omp simd
    for (int i = 0; i < len; i++)
        H[i] = A[i] * G[i - off] + B[i] * G[i + off];
}

void sh_leg_eval(const sh_leg_tab *t, double x, double s, double *P,
                 double *dP, double *d2P)
{
    const int N = t->N;
    double pmm = 0.28209479177387814347; /* 1/sqrt(4 pi) */
    for (int m = 0; m <= N; m++) {
        if (m)
            pmm *= t->diag[m] * s;
        int k0 = LEG_IDX(N, m, m);
        P[k0] = pmm;
        double p1 = pmm, p0 = 0.0;
        for (int l = m + 1; l <= N; l++) {
            int k = k0 + (l - m);
            double p = t->rec_a[k] * (x * p1 - t->rec_b[k] * p0);
            P[k] = p;
            p0 = p1;
            p1 = p;
        }
    }
    if (dP) {
        ladder(t, P, dP);
        if (d2P)
            ladder(t, dP, d2P);
    }
}
