/* shdda/mass.h -- volume, centroid, inertia of SH-bodies.
 *
 * Exact method (default): divergence theorem on the parametric surface,
 *   integral f dV = closed-surface integral of F.n dA,
 * with Gauss-Legendre nodes in cos(theta) and the trapezoid rule in phi.
 * The integrands are trigonometric polynomials in phi of degree <= 5N and,
 * after dividing x_phi by sin(theta), polynomials in cos(theta) of degree
 * <= 5N, so (K, M) = (ceil((5N+1)/2), 5N+1) nodes integrate all ten moments
 * to rounding.  Surface area is not polynomial; it is integrated on a finer
 * grid (see sh_mass_exact) and converges spectrally.
 *
 * Paper method (for reproduction, paper Sec. 3.1 and its ref. [53]):
 * simplex integration over the closed triangle mesh of sh_shape_mesh.
 * Error O(h^2): about 3e-3 relative on volume at 65 x 65.
 *
 * All results are for unit density in the shape's body frame and length
 * unit (see sh_mass in shdda/shape.h).
 */
#ifndef SHDDA_MASS_H
#define SHDDA_MASS_H
#include "shdda/shape.h"
#ifdef __cplusplus
extern "C" {
#endif

/* Exact mass properties of shape s (coef must be filled; s need not be
 * prepared).  Fills every field of *m.  SH_EINVAL if the volume is not
 * positive or a value is not finite.
 * One pass over K = max(2 (5N+1), 100) Gauss nodes x M = 2K phi nodes gives
 * the moments (exact) and the area (spectrally converged: about 1e-8
 * relative on the VCCTL grains, 4e-7 on the roughest).  bbox, r_min and
 * r_max are sampled on the 65 x 65 grid of sh_shape_grid plus the two poles
 * (approximate).  On error *m is left unchanged. */
int sh_mass_exact(const sh_shape *s, sh_mass *m, sh_status *st);

/* Paper's simplex integration over the nt x np mesh (sh_shape_mesh).
 * Fills volume, centroid, inertia, principal, axes, moments, area (of the
 * mesh), and bbox, r_min, r_max, esd, sphericity from the mesh.  An
 * unprepared shape gets the same mesh layout from an internal evaluator. */
int sh_mass_simplex(const sh_shape *s, int nt, int np, sh_mass *m,
                    sh_status *st);

/* From the ten moments (order of sh_mass.moments) derive volume, centroid,
 * inertia about the centroid and principal axes (LAPACK dsyev); also copies
 * the moments.  Other fields of *m are not touched. */
int sh_mass_from_moments(const double moments[10], sh_mass *m, sh_status *st);

#ifdef __cplusplus
}
#endif
#endif
