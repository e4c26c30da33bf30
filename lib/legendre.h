/* lib/legendre.h -- internal: normalised associated Legendre functions and
 * their theta-derivatives by the ladder form (no division by sin theta).
 *
 * Phat_n^m(theta) = sqrt((2n+1)/(4 pi) (n-m)!/(n+m)!) P_n^m(cos theta)
 * WITHOUT the Condon-Shortley phase (so Phat_m^m >= 0); the paper's real SH
 * is Y_n^m = (-1)^|m| Phat_n^|m| trig(m phi).
 *
 * Storage is m-major: entry (n, m), 0 <= m <= n <= N, at
 *   LEG_IDX(N, n, m) = m*(N+1) - m*(m-1)/2 + (n - m).
 * Column m (n = m..N) is contiguous, which is the order the fast surface
 * evaluation walks the packed coefficients in.
 */
#ifndef SHDDA_LEGENDRE_H
#define SHDDA_LEGENDRE_H

#define LEG_COUNT(N) (((N) + 1) * ((N) + 2) / 2)
#define LEG_IDX(N, n, m) ((m) * ((N) + 1) - (m) * ((m) - 1) / 2 + ((n) - (m)))

/* Recurrence tables for degree N (all length LEG_COUNT(N)):
 *   rec_a, rec_b: Phat_n^m = rec_a (x Phat_{n-1}^m - rec_b Phat_{n-2}^m)
 *   lad_lo = sqrt((n+m)(n-m+1))/2, lad_hi = sqrt((n+m+1)(n-m))/2  (m >= 1)
 *   lad_lo at m = 0 holds -sqrt(n(n+1)) (the m = 0 ladder), lad_hi unused.
 * diag[m] = sqrt((2m+1)/(2m)) (m >= 1), sub[m] = sqrt(2m+3). */
typedef struct sh_leg_tab {
    int N;
    double *rec_a, *rec_b, *lad_lo, *lad_hi, *diag, *sub;
    double *padA, *padB;    /* ladder weights in the padded layout below */
    /* recurrence weights for 4 columns at a time (m0 = 4g .. 4g+3, full
     * groups only): grec[(g (N+1) + i) 8 + j] = rec_a of (m0+j+i, m0+j),
     * + 4 the rec_b; zero where m0+j+i > N */
    double *grec;
} sh_leg_tab;

/* Padded layout (single-point hot path): column m at a fixed stride N+2,
 * after a leading pad of N+1 zeros, so that (n, m-1) and (n, m+1) sit at
 * constant offsets -(N+1) and +(N+1) from (n, m) and the ladder is one
 * vectorised loop over the whole array.  Pads must hold zeros. */
#define LEG_PAD_COUNT(N) (((N) + 1) * ((N) + 2) + 2 * ((N) + 1))
#define LEG_PIDX(N, n, m) (((N) + 1) + (m) * ((N) + 2) + ((n) - (m)))

int sh_leg_tab_init(sh_leg_tab *t, int N);
void sh_leg_tab_free(sh_leg_tab *t);

/* P[LEG_COUNT], optionally dP (d/dtheta) and d2P (d2/dtheta2); x = cos t,
 * s = sin t (signed: theta outside [0, pi] continues analytically). */
void sh_leg_eval(const sh_leg_tab *t, double x, double s, double *P,
                 double *dP, double *d2P);

/* Same in the padded layout; P, dP, d2P have LEG_PAD_COUNT(N) entries
 * whose pads are zero on entry (they stay zero). */
void sh_leg_eval_padded(const sh_leg_tab *t, double x, double s,
                        double *restrict P, double *restrict dP,
                        double *restrict d2P);

#endif
