/* lib/mass.c -- volume, centroid, inertia, area of SH-bodies.
 *
 * Exact method (sh_mass_exact)
 * ----------------------------
 * Divergence theorem on the parametric surface x(theta, phi):
 *     integral_V f dV = integral F.(x_t x x_p) dtheta dphi,  div F = f,
 * (x_t x x_p is outward for the paper's parameterisation).  In theta we use
 * Gauss-Legendre in c = cos(theta): dtheta = dc / sin(theta), and x_p carries
 * a factor sin(theta), so F.(x_t x x_p)/sin(theta) is a polynomial in c; in
 * phi the trapezoid rule on M equispaced nodes.  The fields used are
 *     S   : F = x/3                 Sx : F = (x^2/2, 0, 0)   (Sy, Sz alike)
 *     Sxx : F = (x^3/3, 0, 0)       (Syy, Szz alike)
 *     Syz : F = (0, y^2 z/2, 0)     Szx : F = (0, 0, z^2 x/2)
 *     Sxy : F = (x^2 y/2, 0, 0)
 * The worst integrand (cubic field times the normal) has degree <= 5N in c
 * and trigonometric degree <= 5N in phi, so K >= ceil((5N+1)/2) Gauss nodes
 * and M >= 5N+1 phi nodes integrate all ten moments to rounding.
 *
 * The surface area integrand |x_t x x_p| / sin(theta) is smooth but not
 * polynomial; it is integrated on the (finer) grid
 *     K_area = max(2 (5N+1), 100),  M_area = 2 K_area
 * which also satisfies the exactness condition above, so one pass over that
 * grid gives everything.  Measured area error on this grid against an
 * 800 x 1600 grid: 1e-10 .. 8e-9 relative on VCCTL grains at N = 15..28,
 * 4e-7 on the roughest (Ottawa 20001 at N = 30); K = 5N+1 would give
 * ~4e-7 everywhere.  Gauss nodes come from sh_gauss_legendre (GSL's
 * computed glfixed nodes are only good to ~1e-11 at these sizes) and are
 * cached per thread.  Cost at N = 15: about 1 ms per shape.
 *
 * Surface evaluation does not need a prepared shape: for each theta node the
 * normalised associated Legendre functions (and d/dtheta by the pole-safe
 * ladder relation) are contracted with the coefficients into Fourier
 * coefficients in phi, which are then synthesised on the phi nodes with
 * a cos/sin table (vectorised over phi).  Cost O(K N^2 + K M N).
 *
 * bbox, r_min and r_max are taken over the paper's 65 x 65 grid
 * (theta_i = (i+1/2) pi/65, phi_j = 2 pi j/65) plus the two poles, so they
 * are approximations (the true extreme may lie between grid points; the
 * error is O(h^2) of the grid spacing times the surface curvature).
 *
 * Paper method (sh_mass_simplex): tetrahedra (origin, triangle) of the closed
 * triangle mesh, closed-form moments of each tetrahedron, signed sums.
 *
 * The library never prints; errors go through sh_status_set.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <lapacke.h>

#include "shdda/mass.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define TRI(n, m) ((n) * ((n) + 1) / 2 + (m))   /* (n, m >= 0) packed */

/* ---- Legendre functions in the paper's normalisation --------------------
 * P[TRI(n,m)] = K_n^m P_n^m(cos theta) (Condon-Shortley), m = 0..n <= L,
 * dP = d/dtheta of the same.  Recurrence coefficients precomputed. */
typedef struct leg_tab {
    int L;
    double *mm;     /* [L+1]  P_mm = mm[m] * s * P_{m-1,m-1} */
    double *m1;     /* [L+1]  P_{m+1,m} = m1[m] * c * P_mm */
    double *a, *b;  /* [TRI]  P_nm = a (c P_{n-1,m} - b P_{n-2,m}) */
    double *lu, *ld;/* [TRI]  ladder: dP_nm = lu P_{n,m+1} - ld P_{n,m-1} */
} leg_tab;

static void leg_tab_free(leg_tab *t)
{
    free(t->mm);
    free(t->m1);
    free(t->a);
    free(t->b);
    free(t->lu);
    free(t->ld);
}

static int leg_tab_init(leg_tab *t, int L)
{
    size_t nt = (size_t)TRI(L + 1, 0);
    memset(t, 0, sizeof *t);
    t->L = L;
    t->mm = malloc((size_t)(L + 1) * sizeof(double));
    t->m1 = malloc((size_t)(L + 1) * sizeof(double));
    t->a = malloc(nt * sizeof(double));
    t->b = malloc(nt * sizeof(double));
    t->lu = malloc(nt * sizeof(double));
    t->ld = malloc(nt * sizeof(double));
    if (!t->mm || !t->m1 || !t->a || !t->b || !t->lu || !t->ld) {
        leg_tab_free(t);
        return -1;
    }
    t->mm[0] = 0.0;
    for (int m = 1; m <= L; m++)
        t->mm[m] = -sqrt((2.0 * m + 1.0) / (2.0 * m));
    for (int m = 0; m <= L; m++)
        t->m1[m] = sqrt(2.0 * m + 3.0);
    for (int n = 0; n <= L; n++) {
        for (int m = 0; m <= n; m++) {
            double dn = n, dm = m;
            size_t k = (size_t)TRI(n, m);
            if (n >= m + 2) {
                t->a[k] = sqrt((4.0 * dn * dn - 1.0) / (dn * dn - dm * dm));
                t->b[k] = sqrt(((dn - 1.0) * (dn - 1.0) - dm * dm) /
                               (4.0 * (dn - 1.0) * (dn - 1.0) - 1.0));
            } else {
                t->a[k] = t->b[k] = 0.0;
            }
            /* d/dtheta P^m = 1/2 [sqrt((n+m+1)(n-m)) P^{m+1}
             *                     - sqrt((n+m)(n-m+1)) P^{m-1}]  (m >= 1)
             * d/dtheta P^0 = sqrt(n(n+1)) P^1 */
            if (m == 0) {
                t->lu[k] = sqrt(dn * (dn + 1.0));
                t->ld[k] = 0.0;
            } else {
                t->lu[k] = 0.5 * sqrt((dn + dm + 1.0) * (dn - dm));
                t->ld[k] = 0.5 * sqrt((dn + dm) * (dn - dm + 1.0));
            }
        }
    }
    return 0;
}

/* Values (and d/dtheta if dP != NULL) at cos theta = c, sin theta = s >= 0. */
static void leg_eval(const leg_tab *t, double c, double s, double *P,
                     double *dP)
{
    int L = t->L;
    double pmm = 0.5 / sqrt(M_PI);   /* P_00 = 1/(2 sqrt(pi)) */
    for (int m = 0; m <= L; m++) {
        if (m > 0)
            pmm *= t->mm[m] * s;
        P[TRI(m, m)] = pmm;
        if (m + 1 <= L) {
            double p1 = t->m1[m] * c * pmm, p2 = pmm;
            P[TRI(m + 1, m)] = p1;
            for (int n = m + 2; n <= L; n++) {
                size_t k = (size_t)TRI(n, m);
                double p = t->a[k] * (c * p1 - t->b[k] * p2);
                P[k] = p;
                p2 = p1;
                p1 = p;
            }
        }
    }
    if (!dP)
        return;
    for (int n = 0; n <= L; n++) {
        const double *Pn = P + TRI(n, 0);
        double *dPn = dP + TRI(n, 0);
        for (int m = 0; m <= n; m++) {
            size_t k = (size_t)TRI(n, m);
            double up = (m < n) ? Pn[m + 1] : 0.0;
            double dn = (m > 0) ? Pn[m - 1] : 0.0;
            dPn[m] = t->lu[k] * up - t->ld[k] * dn;
        }
    }
}

/* ---- surface synthesis on a theta ring ---------------------------------*/
typedef struct ring_ctx {
    int N, nc, L;           /* L = N (degree of the coefficients) */
    const double *coef;
    leg_tab tab;
    double *P, *dP;         /* [TRI(L+1,0)] */
    double *C6;             /* [6 TRI(L+1,0)]: per (n, m >= 0) the coefs
                               of Y_n^m (x, y, z) then Y_n^-m (x, y, z) */
    double *F;              /* Fourier coefs: [12][L+1]:
                               Ac(3) Bc(3) At(3) Bt(3) per m */
} ring_ctx;

static void ring_free(ring_ctx *r)
{
    leg_tab_free(&r->tab);
    free(r->P);
    free(r->dP);
    free(r->F);
    free(r->C6);
}

static int ring_init(ring_ctx *r, int N, const double *coef)
{
    memset(r, 0, sizeof *r);
    r->N = N;
    r->nc = SH_NCOEF(N);
    r->L = N;
    r->coef = coef;
    if (leg_tab_init(&r->tab, N) != 0)
        return -1;
    size_t nt = (size_t)TRI(N + 1, 0);
    r->P = malloc(nt * sizeof(double));
    r->dP = malloc(nt * sizeof(double));
    r->F = calloc((size_t)12 * (size_t)(N + 1), sizeof(double));
    r->C6 = calloc(6 * nt, sizeof(double));
    if (!r->P || !r->dP || !r->F || !r->C6) {
        ring_free(r);
        return -1;
    }
    for (int n = 0; n <= N; n++)
        for (int m = 0; m <= n; m++)
            for (int q = 0; q < 3; q++) {
                const double *cq = coef + (size_t)q * (size_t)r->nc;
                double *c6 = r->C6 + 6 * (size_t)TRI(n, m);
                c6[q] = cq[SH_IDX(n, m)];
                c6[3 + q] = m > 0 ? cq[SH_IDX(n, -m)] : 0.0;
            }
    return 0;
}

/* Fourier coefficients in phi of x and (if deriv) x_theta on the ring
 * theta = acos(c), stored per order m as 12 numbers F[12 m + k]:
 *   x_q(phi)       = sum_m F[12m + q] cos(m phi) + F[12m + 3 + q] sin(m phi)
 *   x_theta_q(phi) = sum_m F[12m + 6 + q] cos(m phi) + F[12m + 9 + q] sin(..)
 */
static void ring_fourier(ring_ctx *r, double c, double s, int deriv)
{
    int L = r->L;
    double *restrict F = r->F;
    leg_eval(&r->tab, c, s, r->P, deriv ? r->dP : NULL);
    memset(F, 0, (size_t)12 * (size_t)(L + 1) * sizeof(double));
    for (int n = 0; n <= L; n++) {
        size_t k0 = (size_t)TRI(n, 0);
        const double *Pn = r->P + k0, *dPn = r->dP + k0;
        const double *c6 = r->C6 + 6 * k0;
        for (int m = 0; m <= n; m++, c6 += 6) {
            double *Fm = F + 12 * (size_t)m, p = Pn[m];
            for (int u = 0; u < 6; u++)
                Fm[u] += c6[u] * p;
            if (deriv) {
                double d = dPn[m];
                for (int u = 0; u < 6; u++)
                    Fm[6 + u] += c6[u] * d;
            }
        }
    }
}

#define VLEN 8                       /* phi block (one AVX-512 vector) */
#define PAD(M) (((M) + VLEN - 1) / VLEN * VLEN)

/* cos/sin table for M equispaced phi nodes, m = 0..L: tab[m*Mp + j],
 * Mp = PAD(M), entries j >= M zero. */
static int trig_table(int L, int M, double **cs, double **sn)
{
    size_t Mp = (size_t)PAD(M);
    *cs = calloc((size_t)(L + 1) * Mp, sizeof(double));
    *sn = calloc((size_t)(L + 1) * Mp, sizeof(double));
    if (!*cs || !*sn) {
        free(*cs);
        free(*sn);
        *cs = *sn = NULL;
        return -1;
    }
    for (int j = 0; j < M; j++)
        (*cs)[j] = 1.0;                 /* m = 0 (sn row 0 stays 0) */
    if (L == 0)
        return 0;
    /* row m = 1 holds cos/sin(2 pi k / M), k = 0..M-1; row m reads it at
     * k = m j mod M */
    double *c1 = *cs + Mp, *s1 = *sn + Mp;
    for (int k = 0; k < M; k++) {
        double a = 2.0 * M_PI * (double)k / (double)M;
        c1[k] = cos(a);
        s1[k] = sin(a);
    }
    for (int m = 2; m <= L; m++) {
        for (int j = 0; j < M; j++) {
            size_t k = (size_t)(((long)m * j) % M);
            (*cs)[(size_t)m * Mp + j] = c1[k];
            (*sn)[(size_t)m * Mp + j] = s1[k];
        }
    }
    return 0;
}

/* Positions only on M phi nodes: out[q*Mp + j], q = 0..2. */
static void ring_synth3(const ring_ctx *r, int M, const double *cs,
                        const double *sn, double *restrict out)
{
    int L = r->L;
    size_t Mp = (size_t)PAD(M);
    const double *F = r->F;
    memset(out, 0, 3 * Mp * sizeof(double));
    for (int m = 0; m <= L; m++) {
        const double *restrict cm = cs + (size_t)m * Mp;
        const double *restrict sm = sn + (size_t)m * Mp;
        for (int q = 0; q < 3; q++) {
            double a = F[12 * (size_t)m + q], b = F[12 * (size_t)m + 3 + q];
            double *restrict o = out + (size_t)q * Mp;
#pragma omp simd
            for (size_t j = 0; j < Mp; j++)
                o[j] += a * cm[j] + b * sm[j];
        }
    }
}

/* Positions and both first derivatives: out[q*Mp + j], q = 0..2 x,
 * 3..5 x_theta, 6..8 x_phi.  Register-blocked over VLEN phi nodes with
 * the order m innermost (GCC vector extension; portable to any target). */
typedef double vd __attribute__((vector_size(VLEN * sizeof(double))));

/* (a macro, not a function: passing/returning vd by value would trip
 * -Wpsabi on targets without 512-bit vectors) */
#define VLOAD(v, p) memcpy(&(v), (p), sizeof(v))

static void ring_synth9(const ring_ctx *r, int M, const double *cs,
                        const double *sn, double *restrict out)
{
    int L = r->L;
    size_t Mp = (size_t)PAD(M);
    const double *F = r->F;
    for (size_t j0 = 0; j0 < Mp; j0 += VLEN) {
        vd x0 = {0}, x1 = {0}, x2 = {0}, t0 = {0}, t1 = {0}, t2 = {0},
           p0 = {0}, p1 = {0}, p2 = {0};
        for (int m = 0; m <= L; m++) {
            const double *Fm = F + 12 * (size_t)m;
            vd c, s;
            VLOAD(c, cs + (size_t)m * Mp + j0);
            VLOAD(s, sn + (size_t)m * Mp + j0);
            double dm = (double)m;
            x0 += Fm[0] * c + Fm[3] * s;
            x1 += Fm[1] * c + Fm[4] * s;
            x2 += Fm[2] * c + Fm[5] * s;
            t0 += Fm[6] * c + Fm[9] * s;
            t1 += Fm[7] * c + Fm[10] * s;
            t2 += Fm[8] * c + Fm[11] * s;
            /* d/dphi (a cos + b sin) = m b cos - m a sin */
            p0 += (dm * Fm[3]) * c - (dm * Fm[0]) * s;
            p1 += (dm * Fm[4]) * c - (dm * Fm[1]) * s;
            p2 += (dm * Fm[5]) * c - (dm * Fm[2]) * s;
        }
        memcpy(out + 0 * Mp + j0, &x0, sizeof x0);
        memcpy(out + 1 * Mp + j0, &x1, sizeof x1);
        memcpy(out + 2 * Mp + j0, &x2, sizeof x2);
        memcpy(out + 3 * Mp + j0, &t0, sizeof t0);
        memcpy(out + 4 * Mp + j0, &t1, sizeof t1);
        memcpy(out + 5 * Mp + j0, &t2, sizeof t2);
        memcpy(out + 6 * Mp + j0, &p0, sizeof p0);
        memcpy(out + 7 * Mp + j0, &p1, sizeof p1);
        memcpy(out + 8 * Mp + j0, &p2, sizeof p2);
    }
}

/* ---- moments -> mass ---------------------------------------------------*/
static int all_finite(const double *v, int n)
{
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

int sh_mass_from_moments(const double moments[10], sh_mass *m, sh_status *st)
{
    static const char *names[10] = {"S", "Sx", "Sy", "Sz", "Sxx", "Syy",
                                    "Szz", "Syz", "Szx", "Sxy"};
    if (!moments || !m)
        return sh_status_set(st, SH_EUSAGE,
                             "sh_mass_from_moments: NULL argument");
    for (int i = 0; i < 10; i++)
        if (!isfinite(moments[i]))
            return sh_status_set(st, SH_EINVAL, "moment %s is %g (not finite)",
                                 names[i], moments[i]);
    double V = moments[0];
    if (!(V > 0.0))
        return sh_status_set(st, SH_EINVAL,
                             "volume %g is not positive (inside-out surface?)",
                             V);
    double mom[10];
    memcpy(mom, moments, sizeof mom);
    double c[3] = {mom[1] / V, mom[2] / V, mom[3] / V};
    /* second moments about the centroid */
    double xx = mom[4] - V * c[0] * c[0];
    double yy = mom[5] - V * c[1] * c[1];
    double zz = mom[6] - V * c[2] * c[2];
    double yz = mom[7] - V * c[1] * c[2];
    double zx = mom[8] - V * c[2] * c[0];
    double xy = mom[9] - V * c[0] * c[1];
    double In[9] = {yy + zz, -xy, -zx,
                   -xy, zz + xx, -yz,
                   -zx, -yz, xx + yy};
    double A[9], w[3];
    memcpy(A, In, sizeof A);
    lapack_int info = LAPACKE_dsyev(LAPACK_ROW_MAJOR, 'V', 'U', 3, A, 3, w);
    if (info != 0)
        return sh_status_set(st, SH_ENOCONV,
                             "principal axes: LAPACK dsyev info %d",
                             (int)info);
    /* right-handed: column 2 = column 0 x column 1 sign */
    double det = A[0] * (A[4] * A[8] - A[5] * A[7])
               - A[1] * (A[3] * A[8] - A[5] * A[6])
               + A[2] * (A[3] * A[7] - A[4] * A[6]);
    if (det < 0.0) {
        A[2] = -A[2];
        A[5] = -A[5];
        A[8] = -A[8];
    }
    memcpy(m->moments, mom, sizeof mom);
    m->volume = V;
    memcpy(m->centroid, c, sizeof c);
    memcpy(m->inertia, In, sizeof In);
    memcpy(m->principal, w, sizeof w);
    memcpy(m->axes, A, sizeof A);
    return SH_OK;
}

static void finish_derived(sh_mass *m)
{
    m->esd = cbrt(6.0 * m->volume / M_PI);
    m->sphericity = (m->area > 0.0)
        ? cbrt(M_PI) * pow(6.0 * m->volume, 2.0 / 3.0) / m->area : 0.0;
}

/* Accumulate bbox / r range for one point. */
static void bbox_add(sh_mass *m, const double c[3], double x, double y,
                     double z, int first)
{
    double dx = x - c[0], dy = y - c[1], dz = z - c[2];
    double r = sqrt(dx * dx + dy * dy + dz * dz);
    if (first) {
        m->bbox[0] = m->bbox[1] = x;
        m->bbox[2] = m->bbox[3] = y;
        m->bbox[4] = m->bbox[5] = z;
        m->r_min = m->r_max = r;
        return;
    }
    if (x < m->bbox[0]) m->bbox[0] = x;
    if (x > m->bbox[1]) m->bbox[1] = x;
    if (y < m->bbox[2]) m->bbox[2] = y;
    if (y > m->bbox[3]) m->bbox[3] = y;
    if (z < m->bbox[4]) m->bbox[4] = z;
    if (z > m->bbox[5]) m->bbox[5] = z;
    if (r < m->r_min) m->r_min = r;
    if (r > m->r_max) m->r_max = r;
}

static int check_shape(const sh_shape *s, sh_status *st, const char *who)
{
    if (!s || !s->coef)
        return sh_status_set(st, SH_EUSAGE, "%s: NULL shape or coefficients",
                             who);
    if (s->N < 0 || s->N > SH_NMAX + 1)
        return sh_status_set(st, SH_ERANGE, "%s: degree %d outside 0..%d",
                             who, s->N, SH_NMAX + 1);
    if (s->nc != SH_NCOEF(s->N))
        return sh_status_set(st, SH_EINVAL,
                             "%s: nc %d does not match degree %d ((N+1)^2 = %d)",
                             who, s->nc, s->N, SH_NCOEF(s->N));
    for (int q = 0; q < 3; q++)
        for (int k = 0; k < s->nc; k++)
            if (!isfinite(s->coef[(size_t)q * s->nc + k]))
                return sh_status_set(st, SH_EINVAL,
                                     "%s: coefficient %c[%d] is %g (not finite)",
                                     who, "xyz"[q], k,
                                     s->coef[(size_t)q * s->nc + k]);
    return SH_OK;
}

#define BBOX_NT 65
#define BBOX_NP 65

/* bbox and r range over the 65 x 65 grid plus poles (body frame).
 * (Needs ring_fourier's F sized for at least 12 entries: L >= 0.) */
static int bbox_grid(ring_ctx *r, sh_mass *m)
{
    double *cs = NULL, *sn = NULL;
    double *out = malloc((size_t)3 * PAD(BBOX_NP) * sizeof(double));
    if (!out || trig_table(r->L, BBOX_NP, &cs, &sn) != 0) {
        free(out);
        return -1;
    }
    int first = 1;
    for (int i = 0; i < BBOX_NT; i++) {
        double th = (i + 0.5) * M_PI / BBOX_NT;
        ring_fourier(r, cos(th), sin(th), 0);
        ring_synth3(r, BBOX_NP, cs, sn, out);
        for (int j = 0; j < BBOX_NP; j++) {
            bbox_add(m, m->centroid, out[j], out[PAD(BBOX_NP) + j],
                     out[2 * PAD(BBOX_NP) + j], first);
            first = 0;
        }
    }
    for (int pole = 0; pole < 2; pole++) {   /* theta = 0, pi */
        ring_fourier(r, pole ? -1.0 : 1.0, 0.0, 0);
        /* at a pole only m = 0 survives: x = F[q][0] */
        bbox_add(m, m->centroid, r->F[0], r->F[1], r->F[2], 0);
    }
    free(out);
    free(cs);
    free(sn);
    return 0;
}

/* Gauss-Legendre nodes, with a per-thread cache of the last size used
 * (computing them costs about 0.3 ms at K = 152, a fifth of the whole call).
 * (GSL's glfixed nodes for n outside its precomputed tables are only good
 * to ~1e-11 relative on the volume; sh_gauss_legendre's Newton nodes are
 * accurate to rounding.) */
#define GL_CACHE_MAX 1024
static __thread int gl_cache_n = 0;
static __thread double gl_cache_x[GL_CACHE_MAX], gl_cache_w[GL_CACHE_MAX];

static int gauss_nodes(int K, double *x, double *w)
{
    if (K <= GL_CACHE_MAX) {
        if (gl_cache_n != K) {
            gl_cache_n = 0;
            int rc = sh_gauss_legendre(K, gl_cache_x, gl_cache_w);
            if (rc != SH_OK)
                return rc;
            gl_cache_n = K;
        }
        memcpy(x, gl_cache_x, (size_t)K * sizeof(double));
        memcpy(w, gl_cache_w, (size_t)K * sizeof(double));
        return SH_OK;
    }
    return sh_gauss_legendre(K, x, w);
}

int sh_mass_exact(const sh_shape *s, sh_mass *m, sh_status *st)
{
    int rc;
    if (!m)
        return sh_status_set(st, SH_EUSAGE, "sh_mass_exact: NULL output");
    if ((rc = check_shape(s, st, "sh_mass_exact")) != SH_OK)
        return rc;
    sh_init();

    int N = s->N;
    int Kex = (5 * N + 2) / 2;          /* ceil((5N+1)/2) */
    int Mex = 5 * N + 1;
    int K = 2 * (5 * N + 1);
    if (K < 100)
        K = 100;
    int M = 2 * K;
    if (K < Kex) K = Kex;               /* (always true; kept explicit) */
    if (M < Mex) M = Mex;

    ring_ctx r;
    double *cs = NULL, *sn = NULL, *out = NULL;
    double *glx = NULL, *glw = NULL;
    if (ring_init(&r, N, s->coef) != 0)
        return sh_status_set(st, SH_ENOMEM, "sh_mass_exact: out of memory");
    size_t Mp = (size_t)PAD(M);
    out = malloc((size_t)9 * Mp * sizeof(double));
    glx = malloc((size_t)K * sizeof(double));
    glw = malloc((size_t)K * sizeof(double));
    if (!out || !glx || !glw || trig_table(N, M, &cs, &sn) != 0) {
        rc = sh_status_set(st, SH_ENOMEM, "sh_mass_exact: out of memory");
        goto done;
    }
    if ((rc = gauss_nodes(K, glx, glw)) != SH_OK) {
        rc = sh_status_set(st, rc, "sh_mass_exact: Gauss-Legendre nodes (%d) "
                           "failed", K);
        goto done;
    }

    double acc[11] = {0};   /* ten moments + area */
    for (int i = 0; i < K; i++) {
        double c = glx[i], w = glw[i];
        double sth = sqrt((1.0 - c) * (1.0 + c));
        ring_fourier(&r, c, sth, 1);
        ring_synth9(&r, M, cs, sn, out);
        const double *X = out, *Y = out + Mp, *Z = out + 2 * Mp;
        const double *Xt = out + 3 * Mp, *Yt = out + 4 * Mp, *Zt = out + 5 * Mp;
        const double *Xp = out + 6 * Mp, *Yp = out + 7 * Mp, *Zp = out + 8 * Mp;
        double a0 = 0, a1 = 0, a2 = 0, a3 = 0, a4 = 0, a5 = 0, a6 = 0,
               a7 = 0, a8 = 0, a9 = 0, a10 = 0;
#pragma omp simd reduction(+ : a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10)
        for (int j = 0; j < M; j++) {
            double x = X[j], y = Y[j], z = Z[j];
            double nx = Yt[j] * Zp[j] - Zt[j] * Yp[j];
            double ny = Zt[j] * Xp[j] - Xt[j] * Zp[j];
            double nz = Xt[j] * Yp[j] - Yt[j] * Xp[j];
            double x2 = x * x, y2 = y * y, z2 = z * z;
            a0 += x * nx + y * ny + z * nz;
            a1 += x2 * nx;
            a2 += y2 * ny;
            a3 += z2 * nz;
            a4 += x2 * x * nx;
            a5 += y2 * y * ny;
            a6 += z2 * z * nz;
            a7 += y2 * z * ny;
            a8 += z2 * x * nz;
            a9 += x2 * y * nx;
            a10 += sqrt(nx * nx + ny * ny + nz * nz);
        }
        double W = w / sth * (2.0 * M_PI / M);
        acc[0] += W * a0 / 3.0;
        acc[1] += W * a1 / 2.0;
        acc[2] += W * a2 / 2.0;
        acc[3] += W * a3 / 2.0;
        acc[4] += W * a4 / 3.0;
        acc[5] += W * a5 / 3.0;
        acc[6] += W * a6 / 3.0;
        acc[7] += W * a7 / 2.0;
        acc[8] += W * a8 / 2.0;
        acc[9] += W * a9 / 2.0;
        acc[10] += W * a10;
    }
    if (!all_finite(acc, 11)) {
        rc = sh_status_set(st, SH_EINVAL,
                           "sh_mass_exact: non-finite integral (volume %g, "
                           "area %g)", acc[0], acc[10]);
        goto done;
    }
    sh_mass mm;
    memset(&mm, 0, sizeof mm);
    if ((rc = sh_mass_from_moments(acc, &mm, st)) != SH_OK)
        goto done;
    mm.area = acc[10];
    if (bbox_grid(&r, &mm) != 0) {
        rc = sh_status_set(st, SH_ENOMEM, "sh_mass_exact: out of memory");
        goto done;
    }
    finish_derived(&mm);
    *m = mm;
    rc = SH_OK;
done:
    ring_free(&r);
    free(out);
    free(cs);
    free(sn);
    free(glx);
    free(glw);
    return rc;
}

/* ---- simplex integration (paper) ---------------------------------------*/

/* The documented sh_shape_mesh layout, built without a prepared shape. */
static int own_mesh(const sh_shape *s, int nt, int np, double *xyz, int *tri)
{
    ring_ctx r;
    double *cs = NULL, *sn = NULL;
    double *out = malloc((size_t)3 * (size_t)PAD(np) * sizeof(double));
    if (!out || ring_init(&r, s->N, s->coef) != 0) {
        free(out);
        return -1;
    }
    if (trig_table(s->N, np, &cs, &sn) != 0) {
        free(out);
        ring_free(&r);
        return -1;
    }
    for (int i = 0; i < nt; i++) {
        double th = (i + 0.5) * M_PI / nt;
        ring_fourier(&r, cos(th), sin(th), 0);
        ring_synth3(&r, np, cs, sn, out);
        for (int j = 0; j < np; j++)
            for (int q = 0; q < 3; q++)
                xyz[3 * ((size_t)i * np + j) + q] =
                    out[(size_t)q * PAD(np) + j];
    }
    for (int pole = 0; pole < 2; pole++) {
        ring_fourier(&r, pole ? -1.0 : 1.0, 0.0, 0);
        for (int q = 0; q < 3; q++)
            xyz[3 * ((size_t)nt * np + pole) + q] = r.F[q];
    }
    int north = nt * np, south = nt * np + 1;
    size_t t = 0;
#define V_(i, j) ((i) * np + ((j) % np))
    for (int j = 0; j < np; j++) {
        tri[3 * t] = north; tri[3 * t + 1] = V_(0, j);
        tri[3 * t + 2] = V_(0, j + 1); t++;
    }
    for (int i = 0; i + 1 < nt; i++)
        for (int j = 0; j < np; j++) {
            /* same diagonal as sh_shape_mesh: (i+1, j) -- (i, j+1) */
            int a = V_(i, j), b = V_(i + 1, j), c = V_(i + 1, j + 1),
                d = V_(i, j + 1);
            tri[3 * t] = a; tri[3 * t + 1] = b; tri[3 * t + 2] = d; t++;
            tri[3 * t] = d; tri[3 * t + 1] = b; tri[3 * t + 2] = c; t++;
        }
    for (int j = 0; j < np; j++) {
        tri[3 * t] = south; tri[3 * t + 1] = V_(nt - 1, j + 1);
        tri[3 * t + 2] = V_(nt - 1, j); t++;
    }
#undef V_
    free(out);
    free(cs);
    free(sn);
    ring_free(&r);
    return 0;
}

int sh_mass_simplex(const sh_shape *s, int nt, int np, sh_mass *m,
                    sh_status *st)
{
    int rc;
    if (!m)
        return sh_status_set(st, SH_EUSAGE, "sh_mass_simplex: NULL output");
    if ((rc = check_shape(s, st, "sh_mass_simplex")) != SH_OK)
        return rc;
    if (nt < 2 || np < 3)
        return sh_status_set(st, SH_EUSAGE,
                             "sh_mass_simplex: mesh %d x %d too small "
                             "(need nt >= 2, np >= 3)", nt, np);
    size_t nv = (size_t)SH_MESH_NVERT(nt, np);
    size_t ntri = (size_t)SH_MESH_NTRI(nt, np);
    double *xyz = malloc(3 * nv * sizeof(double));
    int *tri = malloc(3 * ntri * sizeof(int));
    if (!xyz || !tri) {
        rc = sh_status_set(st, SH_ENOMEM, "sh_mass_simplex: out of memory");
        goto done;
    }
    if (s->prepared && s->pack[0]) {
        sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
        if (!ws) {
            rc = sh_status_set(st, SH_ENOMEM, "sh_mass_simplex: out of memory");
            goto done;
        }
        rc = sh_shape_mesh(s, nt, np, xyz, tri, ws);
        sh_eval_ws_free(ws);
        if (rc != SH_OK) {
            rc = sh_status_set(st, rc, "sh_mass_simplex: sh_shape_mesh %d x %d "
                               "failed", nt, np);
            goto done;
        }
    } else if (own_mesh(s, nt, np, xyz, tri) != 0) {
        rc = sh_status_set(st, SH_ENOMEM, "sh_mass_simplex: out of memory");
        goto done;
    }

    /* Tetrahedron (0, a, b, c), D = a.(b x c) = 6 V:
     *   int 1      = D/6
     *   int x_i    = D/24 (a_i + b_i + c_i)
     *   int x_i x_j = D/120 (sum_k p_ki p_kj + s_i s_j),  s = a + b + c */
    double acc[11] = {0};
    for (size_t t = 0; t < ntri; t++) {
        const double *a = xyz + 3 * (size_t)tri[3 * t];
        const double *b = xyz + 3 * (size_t)tri[3 * t + 1];
        const double *c = xyz + 3 * (size_t)tri[3 * t + 2];
        double bc[3] = {b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2],
                        b[0] * c[1] - b[1] * c[0]};
        double D = a[0] * bc[0] + a[1] * bc[1] + a[2] * bc[2];
        double sx = a[0] + b[0] + c[0], sy = a[1] + b[1] + c[1],
               sz = a[2] + b[2] + c[2];
        acc[0] += D / 6.0;
        acc[1] += D / 24.0 * sx;
        acc[2] += D / 24.0 * sy;
        acc[3] += D / 24.0 * sz;
        double f = D / 120.0;
        acc[4] += f * (a[0] * a[0] + b[0] * b[0] + c[0] * c[0] + sx * sx);
        acc[5] += f * (a[1] * a[1] + b[1] * b[1] + c[1] * c[1] + sy * sy);
        acc[6] += f * (a[2] * a[2] + b[2] * b[2] + c[2] * c[2] + sz * sz);
        acc[7] += f * (a[1] * a[2] + b[1] * b[2] + c[1] * c[2] + sy * sz);
        acc[8] += f * (a[2] * a[0] + b[2] * b[0] + c[2] * c[0] + sz * sx);
        acc[9] += f * (a[0] * a[1] + b[0] * b[1] + c[0] * c[1] + sx * sy);
        double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        double v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        double nx = u[1] * v[2] - u[2] * v[1], ny = u[2] * v[0] - u[0] * v[2],
               nz = u[0] * v[1] - u[1] * v[0];
        acc[10] += 0.5 * sqrt(nx * nx + ny * ny + nz * nz);
    }
    sh_mass mm;
    memset(&mm, 0, sizeof mm);
    if ((rc = sh_mass_from_moments(acc, &mm, st)) != SH_OK)
        goto done;
    mm.area = acc[10];
    for (size_t v = 0; v < nv; v++)
        bbox_add(&mm, mm.centroid, xyz[3 * v], xyz[3 * v + 1], xyz[3 * v + 2],
                 v == 0);
    finish_derived(&mm);
    *m = mm;
    rc = SH_OK;
done:
    free(xyz);
    free(tri);
    return rc;
}
