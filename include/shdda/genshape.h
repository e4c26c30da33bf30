/* shdda/genshape.h -- random real-like grains: new star-shaped SH-bodies
 * whose spherical-harmonic descriptors follow those of a set of real grains
 * (beyond the paper, which cites such generators but does not build one).
 *
 * Descriptors.  A source grain is a radial expansion r(u) = sum rc_nm Y_nm(u)
 * (u on the unit sphere, the paper's real SH, shdda/basis.h; e.g. a VCCTL
 * anm file through sh_anm_radial_real).  Its amplitude spectrum is
 *     A_n = sqrt( sum_m rc_nm^2 * norm2(n, m) ),   n = 0..N,
 * norm2 = sh_basis_norm2 = integral of Y_nm^2, so sum_n A_n^2 is the
 * integral of r^2 over the sphere and A_n is rotation invariant (the
 * rotations act on each degree's orthonormalised coefficients by
 * orthogonal matrices).  A_0 = rc_00 sets the size (mean radius A_0 /
 * (2 sqrt(pi))), A_n / A_0 the roundness (n = 2..4) and roughness (larger
 * n) at each scale.
 *
 * Model.  l_n = ln A_n of the J source grains has per-degree mean mu_n and
 * deviations d_jn = l_jn - mu_n.  A new grain draws
 *     l = mu + sum_j w_j d_j,     w_j ~ N(0, 1 / (J - 1))  (w = 0 if J = 1),
 * a Gaussian with exactly the sources' mean and sample covariance (so the
 * correlations between degrees -- a rough grain is rough at every scale --
 * are kept), then random phases: each degree's orthonormalised coefficient
 * vector is A_n times a uniformly random unit vector of R^{2n+1}, n >= 2.
 * Degree 1 only moves the expansion centre (a translation, not a shape
 * property): generated grains have none, so they are star-shaped about a
 * point that is their centroid to second order.  That
 * distribution is invariant under rotations, so a random rotation adds
 * nothing further: the grains are isotropic.
 *
 * Star-shapedness.  The body is {c + t u : 0 <= t <= r(u)}, star-shaped
 * about the origin exactly when r > 0 everywhere.  A draw is accepted only
 * if the certified lower bound
 *     r_lo = min over the nodes q of a (8N+8) x (16N+16) grid of
 *            r(q) - |grad r(q)| s - H s^2 / 2,
 *     s = the largest arc from any point to its nearest grid node,
 *     H = sum_n n^2 A_n sqrt((2n+1)/(4 pi)), a bound on the second
 *         derivative of r along any unit-speed great circle (Bernstein's
 *         inequality per degree: a degree-n harmonic restricted to a great
 *         circle is a trigonometric polynomial of degree n),
 * (Taylor along the great circle from q to any point p) is a rigorous lower
 * bound of r; a draw is accepted only if it
 * satisfies r_lo >= r_min_rel * A_0 / (2 sqrt(pi)); otherwise the grain is
 * redrawn (up to max_tries).  The rejected fraction is reported, so the
 * (small) bias it puts on the statistics is visible.
 *
 * Randomness.  Grain k of seed s uses its own GSL mt19937 stream, seeded by
 * a hash of (s, k): the same (seed, k) gives the same grain whatever the
 * order or the number of threads that generate them.
 */
#ifndef SHDDA_GENSHAPE_H
#define SHDDA_GENSHAPE_H

#include <stdint.h>
#include "shdda/status.h"
#include "shdda/shape.h"
#include "shdda/io.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct sh_genshape_model {
    int N;              /* radial degree of the generated grains */
    int n_src;          /* J */
    double *mu;         /* N + 1: mean of ln A_n over the sources */
    double *dev;        /* J x (N + 1): ln A_jn - mu_n */
    double r_min_rel;   /* star-shapedness margin (default 0.05) */
    int max_tries;      /* redraws per grain (default 200) */
} sh_genshape_model;

/* Amplitude spectrum A[0..N] of real radial coefficients rc[(N+1)^2]. */
void sh_genshape_spectrum(int N, const double *rc, double *A);

/* Model from J >= 1 source grains (real radial coefficients rc[j] of
 * degree >= N each, degree n_j given in deg[j]; only n <= N is used).
 * SH_EINVAL if a source has A_n = 0 for some n <= N, n != 1 (ln
 * undefined) or
 * rc_00 <= 0.  *out freed with sh_genshape_model_free. */
int sh_genshape_model_build(int J, const double *const *rc, const int *deg,
                            int N, sh_genshape_model **out, sh_status *st);
/* Same from anm sets (sh_anm_read, truncated to >= N). */
int sh_genshape_model_from_anm(int J, const sh_anm *const *a, int N,
                               sh_genshape_model **out, sh_status *st);
void sh_genshape_model_free(sh_genshape_model *m);  /* NULL is safe */

/* Certified lower bound r_lo (see above) and the grid maximum of r
 * (r_max may be NULL) of a radial expansion; SH_ENOMEM only. */
int sh_genshape_radius_bounds(int N, const double *rc, double *r_lo,
                              double *r_max, sh_status *st);

/* Radial coefficients rc[(N+1)^2] of grain k of `seed`; *tries (may be
 * NULL) = draws used (1 = none rejected).  SH_ENOCONV if max_tries draws
 * all failed the star-shapedness test. */
int sh_genshape_radial(const sh_genshape_model *m, uint64_t seed, long k,
                       double *rc, int *tries, sh_status *st);

/* Grain k as a prepared shape of degree N + 1 (exact conversion of r(u) u,
 * as sh_anm_to_shape), named "gen-<seed>-<k>", source "genshape: like
 * <J> grains, seed <seed>, grain <k>". */
int sh_genshape_shape(const sh_genshape_model *m, uint64_t seed, long k,
                      sh_shape **out, int *tries, sh_status *st);

#ifdef __cplusplus
}
#endif
#endif
