/* Real spherical harmonics of the paper (Eq. 2-4), all basis functions at
 * once, with first and second derivatives (see shdda/basis.h).  This is the
 * plain path used by fitting, conversions and tests; the hot surface
 * evaluation is in lib/shape.c. */
#include <math.h>
#include <stdlib.h>
#include "shdda/basis.h"
#include "shdda/status.h"
#include "legendre.h"

struct sh_basis_ws {
    int N;
    sh_leg_tab tab;
    double *P, *dP, *d2P, *cs; /* cs: cos(m phi), sin(m phi) pairs */
};

double sh_basis_norm2(int n, int m)
{
    (void)n;
    return m == 0 ? 1.0 : 0.5;
}

sh_basis_ws *sh_basis_ws_alloc(int N)
{
    if (N < 0 || N > SH_NMAX)
        return NULL;
    sh_basis_ws *w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    w->N = N;
    size_t n = LEG_COUNT(N);
    w->P = malloc((3 * n + 2 * (size_t)(N + 1)) * sizeof(double));
    if (!w->P || sh_leg_tab_init(&w->tab, N)) {
        sh_basis_ws_free(w);
        return NULL;
    }
    w->dP = w->P + n;
    w->d2P = w->dP + n;
    w->cs = w->d2P + n;
    return w;
}

void sh_basis_ws_free(sh_basis_ws *w)
{
    if (!w)
        return;
    sh_leg_tab_free(&w->tab);
    free(w->P);
    free(w);
}

int sh_basis_eval(int N, double theta, double phi, double *Y, double *Yt,
                  double *Yp, double *Ytt, double *Ytp, double *Ypp,
                  sh_basis_ws *w)
{
    if (!w || N < 0 || N > w->N)
        return SH_ERANGE;
    const int NT = w->N;
    int need1 = Yt || Ytt || Ytp, need2 = Ytt != NULL;
    /* signed sin(theta): for theta outside [0, pi] this is the analytic
     * continuation, so iterations may step past a pole smoothly */
    sh_leg_eval(&w->tab, cos(theta), sin(theta), w->P,
                need1 ? w->dP : NULL, need2 ? w->d2P : NULL);
    double c1 = cos(phi), s1 = sin(phi);
    double cm = 1.0, sm = 0.0;
    for (int m = 0; m <= N; m++) {
        double sg = (m & 1) ? -1.0 : 1.0;
        for (int n = m; n <= N; n++) {
            int k = LEG_IDX(NT, n, m);
            double p = sg * w->P[k];
            double dp = need1 ? sg * w->dP[k] : 0.0;
            double d2p = need2 ? sg * w->d2P[k] : 0.0;
            int ip = SH_IDX(n, m), in = SH_IDX(n, -m);
            if (Y) {
                Y[ip] = p * cm;
                if (m) Y[in] = p * sm;
            }
            if (Yt) {
                Yt[ip] = dp * cm;
                if (m) Yt[in] = dp * sm;
            }
            if (Ytt) {
                Ytt[ip] = d2p * cm;
                if (m) Ytt[in] = d2p * sm;
            }
            if (Yp) {
                Yp[ip] = -m * p * sm;
                if (m) Yp[in] = m * p * cm;
            }
            if (Ytp) {
                Ytp[ip] = -m * dp * sm;
                if (m) Ytp[in] = m * dp * cm;
            }
            if (Ypp) {
                Ypp[ip] = -(double)m * m * p * cm;
                if (m) Ypp[in] = -(double)m * m * p * sm;
            }
        }
        double cn = cm * c1 - sm * s1;
        sm = sm * c1 + cm * s1;
        cm = cn;
        /* re-anchor every 16 steps to keep the recurrence error at eps */
        if (((m + 1) & 15) == 0) {
            cm = cos((m + 1) * phi);
            sm = sin((m + 1) * phi);
        }
    }
    return SH_OK;
}

/* Gauss-Legendre nodes by Newton's method on P_n (three-term recurrence),
 * weights 2 / ((1 - x^2) P_n'(x)^2).  GSL's glfixed tables lose ~1e-11 in
 * the weights for some n > 60, too much for "exact to rounding"
 * quadrature, so the nodes are computed here to full precision. */
int sh_gauss_legendre(int n, double *x, double *w)
{
    if (n < 1 || !x || !w)
        return SH_EUSAGE;
    for (int i = 0; i < (n + 1) / 2; i++) {
        /* i-th largest root; Tricomi's initial guess */
        double z = cos(M_PI * (i + 0.75) / (n + 0.5)), pp = 1.0;
        for (int it = 0; it < 100; it++) {
            double p0 = 1.0, p1 = z;
            for (int k = 2; k <= n; k++) {
                double p2 = ((2.0 * k - 1.0) * z * p1 - (k - 1.0) * p0) / k;
                p0 = p1;
                p1 = p2;
            }
            pp = n * (z * p1 - p0) / (z * z - 1.0);
            double dz = p1 / pp;
            z -= dz;
            if (fabs(dz) <= 1e-16 * fabs(z) + 1e-300) {
                /* one more step at the converged point for pp */
                p0 = 1.0; p1 = z;
                for (int k = 2; k <= n; k++) {
                    double p2 = ((2.0 * k - 1.0) * z * p1 - (k - 1.0) * p0) / k;
                    p0 = p1;
                    p1 = p2;
                }
                    pp = n * (z * p1 - p0) / (z * z - 1.0);
                break;
            }
        }
        double wt = 2.0 / ((1.0 - z * z) * pp * pp);
        x[n - 1 - i] = z;
        x[i] = -z;
        w[i] = w[n - 1 - i] = wt;
    }
    if (n & 1)
        x[n / 2] = 0.0;
    return SH_OK;
}
