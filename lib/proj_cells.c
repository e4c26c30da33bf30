/* The point query's basin check: its cell test as one vector pass
 * (lib/proj_internal.h, docs/CONTACT.md).  Its own file because the pass is
 * compare-and-selects, which GCC if-converts for AVX2 only without trapping
 * math (-fno-trapping-math, this file alone: see the Makefile). */
#include <math.h>
#include "proj_internal.h"

static inline double clampd(double x, double h)
{
    double y = x < -h ? -h : x;
    return y > h ? h : y;
}

/* x(d) - p = w + J d + e(d): its normal part n.w + n.e lies in [n.w + nlo,
 * n.w + nhi] (one-sided where the patch curves away from p), its
 * tangential part is at least the distance of the parallelogram's
 * projection less rts.  With bd the distance of the tangent parallelogram
 * (its interior minimum or the least of its four edges' minima, squared
 * from the expanded quadratic form: rounding ~1e-16 |w|^2, so not used by
 * the rigorous global mode): the ball bound bd - r2s and sqrt(nb^2 + tb^2),
 * tb = sqrt(bd^2 - hn^2) - rts (where tb > 0), each >= be, compared as
 * squares (be > nb >= 0 where it matters). */
void sh_proj_cells_test(int n, const double *pk, int stride, const double p[3], double be,
                        double ht, double hp, long long *live, double *lb)
{
    const double *X = pk, *C = pk + 3 * (long)stride;
    const long S = stride;
    const double p0 = p[0], p1 = p[1], p2 = p[2];
#pragma omp simd
    for (int m = 0; m < n; m++) {
        double wx = X[m] - p0, wy = X[S + m] - p1, wz = X[2 * S + m] - p2;
        double hn = wx * C[BCF_N * S + m] + wy * C[(BCF_N + 1) * S + m] + wz * C[(BCF_N + 2) * S + m];
        double u1 = hn + C[BCF_NLO * S + m], u2 = -(hn + C[BCF_NHI * S + m]);
        double nb = u1 > u2 ? u1 : u2;     /* at most one is > 0 (nlo <= nhi) */
        nb = nb > 0 ? nb : 0;
        double ux = C[BCF_XT * S + m], uy = C[(BCF_XT + 1) * S + m], uz = C[(BCF_XT + 2) * S + m];
        double vx = C[BCF_XP * S + m], vy = C[(BCF_XP + 1) * S + m], vz = C[(BCF_XP + 2) * S + m];
        double E = C[BCF_E * S + m], F = C[BCF_F * S + m], G = C[BCF_G * S + m];
        double gu = wx * ux + wy * uy + wz * uz, gv = wx * vx + wy * vy + wz * vz;
        double ww = wx * wx + wy * wy + wz * wz;
        double id = C[BCF_IDET * S + m];
        double ai = -(G * gu - F * gv) * id, bi = -(E * gv - F * gu) * id;
        double yx = wx + ai * ux + bi * vx, yy = wy + ai * uy + bi * vy, yz = wz + ai * uz + bi * vz;
        double qi = yx * yx + yy * yy + yz * yz;
#define Q2(a, b) (ww + 2 * ((a) * gu + (b) * gv) + (a) * (a) * E + 2 * (a) * (b) * F + (b) * (b) * G)
        double iE = C[BCF_IE * S + m], iG = C[BCF_IG * S + m];
        double b0 = clampd(-(gv - ht * F) * iG, hp), b1 = clampd(-(gv + ht * F) * iG, hp);
        double a2 = clampd(-(gu - hp * F) * iE, ht), a3 = clampd(-(gu + hp * F) * iE, ht);
        double q0 = Q2(-ht, b0), q1 = Q2(ht, b1), q2 = Q2(a2, -hp), q3 = Q2(a3, hp);
#undef Q2
        double qe = q0 < q1 ? q0 : q1;
        qe = q2 < qe ? q2 : qe;
        qe = q3 < qe ? q3 : qe;
        double bd2 = ((fabs(ai) <= ht) & (fabs(bi) <= hp)) ? qi : qe;
        bd2 = bd2 > 0 ? bd2 : 0;
        double r2s = C[BCF_R2S * S + m], lim0 = be + r2s;
        double c2 = be * be - nb * nb, lim1 = C[BCF_RTS * S + m] + sqrt(c2 > 0 ? c2 : 0);
        double tt = bd2 - hn * hn;
        tt = tt > 0 ? tt : 0;
        live[m] = (nb < be) & (bd2 < lim0 * lim0) & (tt < lim1 * lim1);
        lb[m] = sqrt(bd2) - r2s;
    }
}
