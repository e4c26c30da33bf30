/* shdda/basis.h -- real spherical harmonics exactly as Fan et al. (2019) Eq. 2-4.
 *
 * SH convention (used by every shdda file and function):
 *   Y_n^m(theta, phi) = K_n^|m| P_n^|m|(cos theta) * { cos(m phi)    m >= 0
 *                                                   { sin(|m| phi) m <  0
 *   K_n^m = sqrt((2n+1)/(4 pi) * (n-m)!/(n+m)!)
 *   P_n^m(x) = (-1)^m (1-x^2)^(m/2) d^m/dx^m P_n(x)     (Condon-Shortley phase)
 * theta in [0, pi] is the polar angle from +z, phi in [0, 2 pi) the azimuth
 * from +x.  Note: no sqrt(2) for m != 0, so the functions are orthogonal
 * with  integral Y_n^m^2 dOmega = 1 (m == 0) or 1/2 (m != 0).
 *
 * Coefficient ordering: flat index k = n*n + n + m, n = 0..N, m = -n..n,
 * i.e. (0,0), (1,-1), (1,0), (1,1), (2,-2), ...  -- the column order of the
 * paper's C_SH matrix (Eq. 6).  A degree-N expansion has (N+1)^2 terms.
 *
 * Angles are in radians.  Nothing here allocates except the _alloc calls.
 */
#ifndef SHDDA_BASIS_H
#define SHDDA_BASIS_H

#ifdef __cplusplus
extern "C" {
#endif

#define SH_NMAX 100                         /* largest supported degree */
#define SH_NCOEF(N) (((N) + 1) * ((N) + 1)) /* terms of a degree-N expansion */
#define SH_IDX(n, m) ((n) * (n) + (n) + (m))/* flat index of (n, m) */

/* Norm  integral Y_n^m^2 dOmega  of the paper's real SH: 1 or 1/2. */
double sh_basis_norm2(int n, int m);

/* Workspace for the plain (slow, all-basis-function) evaluation below. */
typedef struct sh_basis_ws sh_basis_ws;
sh_basis_ws *sh_basis_ws_alloc(int N);      /* NULL on bad N or no memory */
void sh_basis_ws_free(sh_basis_ws *ws);     /* NULL is safe */

/* All (N+1)^2 basis functions at (theta, phi), and optionally their
 * derivatives d/dtheta, d/dphi, d2/dtheta2, d2/dtheta dphi, d2/dphi2.
 * Each output array has (N+1)^2 entries in the flat order; any derivative
 * pointer may be NULL.  Pole-safe: no division by sin(theta).
 * Returns SH_OK, or SH_ERANGE for N outside 0..ws's degree. */
int sh_basis_eval(int N, double theta, double phi, double *Y,
                  double *Yt, double *Yp, double *Ytt, double *Ytp,
                  double *Ypp, sh_basis_ws *ws);

/* Gauss-Legendre nodes in x = cos(theta) on [-1, 1]: x[0..n-1] ascending,
 * w[0..n-1] weights (sum 2).  Returns SH_OK or an error code. */
int sh_gauss_legendre(int n, double *x, double *w);

#ifdef __cplusplus
}
#endif
#endif
