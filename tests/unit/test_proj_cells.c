/* The point query's basin-check cell test (lib/proj_cells.c, one vector
 * pass) against a brute-force evaluation of the same bounds: the distance
 * of p to the tangent parallelogram x_k + a x_t + b x_p, |a| <= ht,
 * |b| <= hp, by a dense grid over (a, b), and the live decision from it. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "check.h"
#include "../../lib/proj_internal.h"

#define NC 997          /* cells per pass: not a multiple of any vector width */
#define NGR 400         /* brute-force grid intervals per side */

static unsigned long long rs = 0x9E3779B97F4A7C15ULL;
static double u01(void)
{
    rs ^= rs << 13;
    rs ^= rs >> 7;
    rs ^= rs << 17;
    return (rs >> 11) * (1.0 / 9007199254740992.0);
}
static double urange(double a, double b) { return a + (b - a) * u01(); }

static void test_against_brute_force(void)
{
    const double ht = M_PI / 130, hp = M_PI / 65;   /* the basin check's half-widths */
    const int S = NC;
    double *pk = calloc((size_t)(3 + BCF_NF) * S, sizeof(double));
    double *ref_bd = malloc(NC * sizeof(double)), *lb = malloc(NC * sizeof(double));
    long long *live = malloc(NC * sizeof(long long));
    CHECK(pk && ref_bd && lb && live, "alloc");
    if (!pk || !ref_bd || !lb || !live)
        return;
    int decided = 0, disagree = 0, ndeg = 0, interior = 0, nlive = 0;
    double maxlb = 0;
    for (int pass = 0; pass < 4; pass++) {
        double p[3] = {urange(-0.1, 0.1), urange(-0.1, 0.1), urange(-0.1, 0.1)};
        double be = urange(0.01, 0.12);
        double nbv[NC], hnv[NC];
        for (int m = 0; m < NC; m++) {
            double *X = pk, *C = pk + 3 * S;
            double u[3], v[3], x[3];
            for (int c = 0; c < 3; c++) {
                u[c] = urange(-0.05, 0.05);
                v[c] = urange(-0.05, 0.05);
            }
            if (m % 50 == 0) {          /* degenerate: x_p parallel to x_t */
                for (int c = 0; c < 3; c++)
                    v[c] = 0.5 * u[c];
                ndeg++;
            }
            double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                           u[0] * v[1] - u[1] * v[0]};
            double nl = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            for (int c = 0; c < 3; c++)
                n[c] = nl > 0 ? n[c] / nl : (c == 2);
            /* half the cells with p over the parallelogram (interior
             * minimum), half anywhere around it; distances of the order of
             * be, so that both decisions occur */
            double h = urange(-1.5, 1.5) * be, a0 = urange(-1, 1) * ht, b0 = urange(-1, 1) * hp;
            for (int c = 0; c < 3; c++)
                x[c] = m % 2 ? p[c] + urange(-1.5, 1.5) * be
                             : p[c] + h * n[c] - a0 * u[c] - b0 * v[c];
            double E = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
            double F = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
            double G = v[0] * v[0] + v[1] * v[1] + v[2] * v[2], det = E * G - F * F;
            double nlo = -urange(0, 0.002), nhi = urange(0, 0.002), rts = urange(0, 0.002),
                   r2s = urange(0, 0.003);
            for (int c = 0; c < 3; c++) {
                X[c * S + m] = x[c];
                C[(BCF_N + c) * S + m] = n[c];
                C[(BCF_XT + c) * S + m] = u[c];
                C[(BCF_XP + c) * S + m] = v[c];
            }
            C[BCF_NLO * S + m] = nlo;
            C[BCF_NHI * S + m] = nhi;
            C[BCF_RTS * S + m] = rts;
            C[BCF_R2S * S + m] = r2s;
            C[BCF_E * S + m] = E;
            C[BCF_F * S + m] = F;
            C[BCF_G * S + m] = G;
            C[BCF_IE * S + m] = E > 0 ? 1 / E : 0;
            C[BCF_IG * S + m] = G > 0 ? 1 / G : 0;
            C[BCF_IDET * S + m] = det > 1e-12 * E * G ? 1 / det : NAN;
            /* brute force: the parallelogram's distance on a dense grid */
            double w[3] = {x[0] - p[0], x[1] - p[1], x[2] - p[2]}, best = INFINITY;
            int ibest = 0, jbest = 0;
            for (int i = 0; i <= NGR; i++)
                for (int j = 0; j <= NGR; j++) {
                    double a = -ht + 2 * ht * i / NGR, b = -hp + 2 * hp * j / NGR, d2 = 0;
                    for (int c = 0; c < 3; c++) {
                        double y = w[c] + a * u[c] + b * v[c];
                        d2 += y * y;
                    }
                    if (d2 < best) {
                        best = d2;
                        ibest = i;
                        jbest = j;
                    }
                }
            interior += ibest > 0 && ibest < NGR && jbest > 0 && jbest < NGR;
            ref_bd[m] = sqrt(best);
            double hn = w[0] * n[0] + w[1] * n[1] + w[2] * n[2];
            double nb = hn + nlo > 0 ? hn + nlo : hn + nhi < 0 ? -(hn + nhi) : 0;
            nbv[m] = nb;
            hnv[m] = hn;
        }
        sh_proj_cells_test(NC, pk, S, p, be, ht, hp, live, lb);
        for (int m = 0; m < NC; m++) {
            const double *C = pk + 3 * S;
            double r2s = C[BCF_R2S * S + m], rts = C[BCF_RTS * S + m];
            /* The grid minimum is above the true one by at most |x_t| dA/2 +
             * |x_p| dB/2 (the distance is |x_t|- and |x_p|-Lipschitz in a
             * and b): 0.087 (ht + hp) / NGR = 1.6e-5 for |x_t|, |x_p| <=
             * 0.087; 3e-5 leaves room.  Above it the test may not be: its
             * minimum is exact but for the expanded form's rounding, ~1e-16
             * |w|^2, i.e. < 1e-9 in the distance even at bd ~ 0 */
            const double tol = 3e-5;
            double elb = ref_bd[m] - r2s;
            CHECK(lb[m] <= elb + 1e-9 && lb[m] >= elb - tol,
                  "pass %d cell %d: ball bound %.12g, brute force %.12g", pass, m, lb[m], elb);
            maxlb = fmax(maxlb, fabs(lb[m] - elb));
            /* the live decision from the brute-force distance, where no bound
             * is within the tolerance of be */
            double nb = nbv[m], tb = sqrt(fmax(ref_bd[m] * ref_bd[m] - hnv[m] * hnv[m], 0)) - rts;
            double lb1 = tb > 0 ? sqrt(nb * nb + tb * tb) : nb;
            int ref_live = nb < be && elb < be && lb1 < be;
            int amb = fabs(elb - be) <= tol || fabs(lb1 - be) <= 2 * tol;
            if (!amb) {
                decided++;
                nlive += ref_live;
                disagree += (live[m] != 0) != ref_live;
            }
        }
    }
    printf("# %d cells (%d degenerate, %d with an interior minimum): ball bound within %.2g of "
           "brute force, live decided on %d (%d live), %d disagreements\n",
           4 * NC, ndeg, interior, maxlb, decided, nlive, disagree);
    CHECK(nlive >= NC / 4 && decided - nlive >= NC / 4, "live %d of %d decided: both kinds",
          nlive, decided);
    CHECK(disagree == 0, "%d live decisions differ from brute force", disagree);
    CHECK(decided >= 3 * NC, "only %d of %d decisions away from the threshold", decided, 4 * NC);
    CHECK(interior >= NC && interior <= 3 * NC, "interior minima %d: both cases exercised", interior);
    free(pk);
    free(ref_bd);
    free(lb);
    free(live);
}

int main(void)
{
    RUN(test_against_brute_force);
    CHECK_EXIT();
}
