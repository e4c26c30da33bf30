/* Grain size bounds, the packing overlap tests and packing (random
 * sequential addition, lattice with random orientations, explicit
 * positions).
 *
 * Grain pairs are decided by pair_clear (below; shdda/scene.h and
 * docs/FORMATS.md 3.6): inner balls, support-function separating planes,
 * sampled inner radial tables, then the exact SH test sh_pair_closest of
 * shdda/pair.h.  The hull cover described next serves the walls and the
 * region, and sh_hull_disjoint (kept in the API).
 *
 * Rigorous surface bounds.  For a degree-N shape x(u) = sum_k c_k Y_k(u)
 * (u on the unit sphere) and the paper's real SH (each Y_n^m is the real or
 * imaginary part of the complex orthonormal Yc_n^|m|), the addition theorem
 * and Bochner's formula on the unit sphere give, for every u,
 *     sum_m |Hess Y_n^m(u)|_F^2 <= lambda (lambda - 1) (2n+1) / (4 pi),
 *     sum_m |grad Y_n^m(u)|^2   <= lambda (2n+1) / (4 pi),
 *     sum_m Y_n^m(u)^2          <= (2n+1) / (4 pi),     lambda = n (n+1),
 * so by Cauchy-Schwarz  |d^2 x / ds^2| <= H = |(H_x, H_y, H_z)|,
 * H_d = sum_n ||c_{d,n}|| sqrt(lambda (lambda-1) (2n+1) / (4 pi)), along any
 * unit-speed great circle, and similarly G bounds |dx/ds|.  A parameter cell
 * [t0,t1] x [p0,p1] with centre u_c lies within arc length
 *     s = (t1 - t0)/2 + max(sin t) (p1 - p0)/2
 * of u_c, hence its surface piece lies in the ball of centre x(u_c) and
 * radius  h = s |J(u_c)| + s^2 H / 2,  |J| the operator norm of the surface
 * Jacobian at the centre (computed exactly from x_theta, x_phi / sin theta).
 *
 * Overlap test (sh_hull_disjoint).  Per shape: (1) a cover of the surface by
 * such balls at levels 0..L (8 x 16 parameter cells at level 0, each level
 * halves both steps); (2) an outer radial hull: for direction cells (theta,
 * phi of the direction from the centroid), R_hi(K) = max over the balls of
 * a finer cover whose cone of directions meets K of (|x_c - c| + h).  Every
 * body point p lies on a ray from the centroid that leaves the body through
 * a surface point y with |y - c| >= |p - c|, and y's ball meets K, so the
 * body lies inside the hull {c + t u : t <= R_hi(K(u))}.  (Cells no ball
 * reached get the global maximum.)  Two bodies are disjoint if no point of
 * either surface lies in the other body (if A and B intersect, either
 * A is inside B -- then dA is in B -- or a path in A from a common point to
 * a point outside B crosses dB).  The test proves "every ball of A's cover,
 * grown by the gap, misses B's hull" and the same with A and B swapped,
 * refining balls that cannot be decided down to level L; an undecided leaf
 * means "not proven" (0).  It never answers 1 for an overlapping pair; its
 * resolution (how close two grains may come and still be accepted) is about
 * h(leaf) + the hull's excess, roughly 1-3 % of the grain radius at the
 * default level.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <omp.h>
#include <gsl/gsl_rng.h>
#include <gsl/gsl_randist.h>
#include "shdda/scene.h"
#include "shdda/pair.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* ---- coefficient bounds ----------------------------------------------------*/

/* Global bounds along any unit-speed great circle (Bernstein's inequality
 * per degree: the restriction of a degree-n harmonic to a great circle is a
 * trigonometric polynomial of degree n, so |d^k/ds^k| <= n^k max|.|, and
 * max |x_{d,n}| <= ||c_{d,n}|| sqrt((2n+1)/(4 pi))): G bounds the first,
 * H the second, T the third derivative of x along the circle, R bounds
 * |x - c|. */
static void coef_bounds(const sh_shape *s, const double c[3], double *G,
                        double *H, double *T, double *R)
{
    double g2 = 0, h2 = 0, t2 = 0, r2 = 0;
    for (int d = 0; d < 3; d++) {
        double gd = 0, hd = 0, td = 0, rd = 0;
        const double *cf = s->coef + (size_t)d * s->nc;
        for (int n = 0; n <= s->N; n++) {
            double nrm = 0;
            for (int m = -n; m <= n; m++)
                nrm += cf[SH_IDX(n, m)] * cf[SH_IDX(n, m)];
            nrm = sqrt(nrm) * sqrt((2 * n + 1) / (4 * M_PI));
            gd += n * nrm;
            hd += (double)n * n * nrm;
            td += (double)n * n * n * nrm;
            if (n > 0)
                rd += nrm;
        }
        rd += fabs(cf[0] * 0.5 / sqrt(M_PI) - c[d]);
        g2 += gd * gd;
        h2 += hd * hd;
        t2 += td * td;
        r2 += rd * rd;
    }
    *G = sqrt(g2);
    *H = sqrt(h2);
    *T = sqrt(t2);
    *R = sqrt(r2);
}

/* Frobenius bound of the covariant Hessian (a vector-valued quadratic form
 * on unit tangent vectors) at a surface point: the second derivative of x
 * along any unit-speed geodesic through the point is at most this.
 * Christoffel symbols of the unit sphere give
 * H_tp = x_tp - cot(t) x_p, H_pp = x_pp + sin t cos t x_t. */
static double hess_norm(const sh_surf_point *p, double theta)
{
    double st = sin(theta), ct = cos(theta);
    if (st < 1e-300)
        st = 1e-300;
    double f = 0;
    for (int d = 0; d < 3; d++) {
        double htt = p->xtt[d];
        double htp = (p->xtp[d] - ct / st * p->xp[d]) / st;
        double hpp = (p->xpp[d] + st * ct * p->xt[d]) / (st * st);
        f += htt * htt + 2 * htp * htp + hpp * hpp;
    }
    return sqrt(f);
}

/* operator norm of the unit-tangent Jacobian at a surface point */
static double jac_norm(const sh_surf_point *p, double theta)
{
    double st = sin(theta);
    if (st < 1e-300)
        st = 1e-300;
    double E = 0, F = 0, Gm = 0;
    for (int d = 0; d < 3; d++) {
        double a = p->xt[d], b = p->xp[d] / st;
        E += a * a;
        F += a * b;
        Gm += b * b;
    }
    double hm = (E - Gm) / 2;
    return sqrt((E + Gm) / 2 + sqrt(hm * hm + F * F));
}

/* arc-length radius of a parameter cell about its centre */
static double cell_arc(double t0, double t1, double dp)
{
    double smax = (t1 < M_PI / 2) ? sin(t1) : (t0 > M_PI / 2 ? sin(t0) : 1.0);
    return (t1 - t0) / 2 + smax * dp / 2;
}

/* ---- radius bound (best-first branch and bound) -----------------------------*/

typedef struct rb_cell {
    double t0, t1, p0, p1;
    double bound;           /* upper bound of g = |x - c|^2 / 2 on the cell */
} rb_cell;

/* evaluate a cell: sampled g at the centre, bound over the cell */
static double rb_eval(const sh_shape *s, const double c[3], double K3,
                      rb_cell *k, sh_eval_ws *ws)
{
    double tm = (k->t0 + k->t1) / 2, pm = (k->p0 + k->p1) / 2;
    sh_surf_point p;
    sh_shape_eval(s, 0, tm, pm, 2, &p, ws);
    double v[3] = {p.x[0] - c[0], p.x[1] - c[1], p.x[2] - c[2]};
    double r2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2], g = r2 / 2;
    double stt = sin(tm), a = 0, b = 0;
    for (int d = 0; d < 3; d++) {
        a += v[d] * p.xt[d];
        b += v[d] * p.xp[d] / stt;
    }
    double J = jac_norm(&p, tm), Hc = hess_norm(&p, tm);
    double sa = cell_arc(k->t0, k->t1, k->p1 - k->p0);
    k->bound = g + sa * sqrt(a * a + b * b) + sa * sa / 2 * (J * J + sqrt(r2) * Hc) +
               sa * sa * sa / 6 * K3;
    k->bound *= 1 + 1e-12;
    return g;
}

static void heap_push(rb_cell *h, size_t *n, rb_cell x)
{
    size_t i = (*n)++;
    while (i > 0) {
        size_t p = (i - 1) / 2;
        if (h[p].bound >= x.bound)
            break;
        h[i] = h[p];
        i = p;
    }
    h[i] = x;
}

static rb_cell heap_pop(rb_cell *h, size_t *n)
{
    rb_cell top = h[0], x = h[--(*n)];
    size_t i = 0;
    for (;;) {
        size_t l = 2 * i + 1, r = l + 1, m = i;
        double mb = x.bound;
        if (l < *n && h[l].bound > mb) {
            m = l;
            mb = h[l].bound;
        }
        if (r < *n && h[r].bound > mb)
            m = r;
        if (m == i)
            break;
        h[i] = h[m];
        i = m;
    }
    if (*n > 0)
        h[i] = x;
    return top;
}

int sh_shape_radius_bound(const sh_shape *s, double *r_bound,
                          double *r_sample, sh_status *st)
{
    if (!s || !s->prepared || !r_bound)
        return sh_status_set(st, SH_EUSAGE,
                             "sh_shape_radius_bound: shape not prepared");
    const double *c = s->mass.centroid;
    double G, H, T, R;
    coef_bounds(s, c, &G, &H, &T, &R);
    double K3 = 3 * G * H + R * T; /* |g'''| along a unit-speed circle */
    sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
    const int nt0 = 32, np0 = 64;
    const long budget = 60000;      /* cell evaluations */
    size_t cap = (size_t)nt0 * np0 + 4 * (size_t)budget + 8, n = 0;
    rb_cell *hp = malloc(cap * sizeof *hp);
    if (!ws || !hp) {
        sh_eval_ws_free(ws);
        free(hp);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    double gbest = 0;
    for (int i = 0; i < nt0; i++)
        for (int j = 0; j < np0; j++) {
            rb_cell k = {M_PI * i / nt0, M_PI * (i + 1) / nt0,
                         2 * M_PI * j / np0, 2 * M_PI * (j + 1) / np0, 0};
            gbest = fmax(gbest, rb_eval(s, c, K3, &k, ws));
            heap_push(hp, &n, k);
        }
    /* refine the cell with the largest bound until the bound is within
     * 2e-6 (relative, on g; 1e-6 on r) of the best sample, or the budget is
     * spent (then the bound is simply less tight) */
    for (long it = 0; it < budget && n > 0; it++) {
        if (hp[0].bound <= gbest * (1 + 2e-6))
            break;
        rb_cell k = heap_pop(hp, &n);
        double tm = (k.t0 + k.t1) / 2, pm = (k.p0 + k.p1) / 2;
        for (int q = 0; q < 4; q++) {
            rb_cell ch = k;
            if (q & 1)
                ch.t0 = tm;
            else
                ch.t1 = tm;
            if (q & 2)
                ch.p0 = pm;
            else
                ch.p1 = pm;
            gbest = fmax(gbest, rb_eval(s, c, K3, &ch, ws));
            heap_push(hp, &n, ch);
        }
    }
    double gb = n > 0 ? fmax(hp[0].bound, gbest) : gbest;
    free(hp);
    sh_eval_ws_free(ws);
    *r_bound = sqrt(2 * gb);
    if (r_sample)
        *r_sample = sqrt(2 * gbest);
    if (!isfinite(*r_bound) || !(*r_bound > 0))
        return sh_status_set(st, SH_EINVAL, "shape '%s': radius bound %g not "
                             "positive", s->name, *r_bound);
    return SH_OK;
}

int sh_shape_unit_sphere_scale(const sh_shape *s, double *scale,
                               sh_status *st)
{
    double rb, rs;
    int rc = sh_shape_radius_bound(s, &rb, &rs, st);
    if (rc)
        return rc;
    *scale = 1.0 / rs;
    return SH_OK;
}

/* ---- hull ------------------------------------------------------------------*/

#define HULL_MAXL 8
#define HULL_MAXMIP 16

struct sh_hull {
    double c[3];            /* centroid (body frame) */
    int L;                  /* cover levels 0..L */
    int nt0, np0;           /* level-0 cover cells */
    double *cov[HULL_MAXL + 1]; /* per level: 4 doubles per cell (x - c, h) */
    int nmip;
    int mt[HULL_MAXMIP], mp[HULL_MAXMIP];
    double *mip[HULL_MAXMIP];   /* direction tables, level 0 finest */
    double *rin_tab;        /* mt[0] x mp[0]: min sampled |x - c| of the
                               surface points whose direction falls in the
                               cell (the first ray crossing, approximately
                               from below); -1 if none */
    double r_outer, r_inner;
    double r_inner_lo;      /* rigorous: min over the leaf balls of
                               |x_c - c| - h (0 if that is negative) */
};

double sh_hull_r_outer(const sh_hull *h) { return h->r_outer; }
double sh_hull_r_inner(const sh_hull *h) { return h->r_inner; }

void sh_hull_free(sh_hull *h)
{
    if (!h)
        return;
    for (int l = 0; l <= HULL_MAXL; l++)
        free(h->cov[l]);
    for (int m = 0; m < HULL_MAXMIP; m++)
        free(h->mip[m]);
    free(h->rin_tab);
    free(h);
}

static void dir_of_vec(const double y[3], double d, double *th, double *ph)
{
    double z = y[2] / d;
    if (z > 1)
        z = 1;
    if (z < -1)
        z = -1;
    *th = acos(z);
    double p = atan2(y[1], y[0]);
    if (p < 0)
        p += 2 * M_PI;
    if (p >= 2 * M_PI)
        p = 0;
    *ph = p;
}

/* Visit the direction cells of table level m whose ranges meet the cone of
 * half-angle alpha about (th, ph).  mode 0: return their max; mode 1: raise
 * them to val.  Returns -1 (mode 0) if the cell count at this level exceeds
 * maxcells (the caller then tries a coarser level). */
static double cone_cells(sh_hull *h, int m, double th, double ph,
                         double alpha, int mode, double val, int maxcells)
{
    const double eps = 1e-9;
    int nt = h->mt[m], np = h->mp[m];
    double dth = M_PI / nt, dph = 2 * M_PI / np;
    double *tab = h->mip[m];
    double ta = th - alpha - eps, tb = th + alpha + eps;
    int full = ta <= 0 || tb >= M_PI;
    double beta = 0;
    if (!full) {
        double sa = sin(alpha + eps), sth = sin(th);
        if (sa >= sth)
            full = 1;
        else
            beta = asin(sa / sth) + eps;
        if (beta >= M_PI)
            full = 1;
    }
    int ia = (int)floor(ta / dth), ib = (int)floor(tb / dth);
    if (ia < 0)
        ia = 0;
    if (ib > nt - 1)
        ib = nt - 1;
    int ja, jn;
    if (full) {
        ja = 0;
        jn = np;
    } else {
        ja = (int)floor((ph - beta) / dph);
        int jb = (int)floor((ph + beta) / dph);
        jn = jb - ja + 1;
        if (jn > np)
            jn = np;
    }
    if (mode == 0 && (long)(ib - ia + 1) * jn > maxcells)
        return -1;
    double mx = 0;
    for (int i = ia; i <= ib; i++)
        for (int k = 0; k < jn; k++) {
            int j = ((ja + k) % np + np) % np;
            double *cell = tab + (size_t)i * np + j;
            if (mode == 0) {
                if (*cell > mx)
                    mx = *cell;
            } else if (*cell < val) {
                *cell = val;
            }
        }
    return mx;
}

/* max of R_hi over the directions within alpha of (th, ph) */
static double hull_cone_max(const sh_hull *h, double th, double ph,
                            double alpha)
{
    for (int m = 0; m < h->nmip; m++) {
        if (M_PI / h->mt[m] < alpha && m + 1 < h->nmip)
            continue;
        double v = cone_cells((sh_hull *)h, m, th, ph, alpha, 0, 0,
                              m + 1 < h->nmip ? 12 : 1 << 30);
        if (v >= 0)
            return v;
    }
    return h->r_outer;
}

/* fill level l of the cover (nt x np cells) and optionally feed the
 * direction table; returns the min centre distance (for r_inner) */
static void cover_level(const sh_shape *s, const double c[3], double T,
                        int nt, int np, double *out, sh_hull *tab_h,
                        double *rmin, double *rlo, sh_eval_ws *ws)
{
    double dt = M_PI / nt, dp = 2 * M_PI / np;
    double *th = malloc(sizeof(double) * np), *ph = malloc(sizeof(double) * np);
    sh_surf_point *pt = malloc(sizeof *pt * np);
    for (int i = 0; i < nt; i++) {
        double t0 = i * dt, t1 = (i + 1) * dt, tm = (t0 + t1) / 2;
        double sarc = cell_arc(t0, t1, dp);
        for (int j = 0; j < np; j++) {
            th[j] = tm;
            ph[j] = (j + 0.5) * dp;
        }
        sh_shape_eval_batch(s, 0, (size_t)np, th, ph, 2, pt, ws);
        for (int j = 0; j < np; j++) {
            double y[3] = {pt[j].x[0] - c[0], pt[j].x[1] - c[1],
                           pt[j].x[2] - c[2]};
            double hh = sarc * jac_norm(&pt[j], tm) +
                        sarc * sarc / 2 * hess_norm(&pt[j], tm) +
                        sarc * sarc * sarc / 6 * T;
            /* rounding safety: relative 1e-12 of the size */
            double d = sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
            hh += 1e-12 * (d + hh);
            if (out) {
                double *o = out + 4 * ((size_t)i * np + j);
                o[0] = y[0];
                o[1] = y[1];
                o[2] = y[2];
                o[3] = hh;
            }
            if (d < *rmin)
                *rmin = d;
            if (rlo && d - hh < *rlo)
                *rlo = d - hh;
            if (tab_h) {
                double a0, b0;
                dir_of_vec(y, d > 0 ? d : 1, &a0, &b0);
                int ii = (int)(a0 / (M_PI / tab_h->mt[0])),
                    jj = (int)(b0 / (2 * M_PI / tab_h->mp[0]));
                if (ii >= tab_h->mt[0])
                    ii = tab_h->mt[0] - 1;
                if (jj >= tab_h->mp[0])
                    jj = tab_h->mp[0] - 1;
                double *cell = tab_h->rin_tab + (size_t)ii * tab_h->mp[0] + jj;
                if (*cell < 0 || d < *cell)
                    *cell = d;
                if (d <= hh) {
                    /* all directions */
                    size_t nc = (size_t)tab_h->mt[0] * tab_h->mp[0];
                    for (size_t k = 0; k < nc; k++)
                        if (tab_h->mip[0][k] < d + hh)
                            tab_h->mip[0][k] = d + hh;
                } else {
                    double a, b;
                    dir_of_vec(y, d, &a, &b);
                    cone_cells(tab_h, 0, a, b, asin(hh / d), 1, d + hh, 0);
                }
            }
        }
    }
    free(th);
    free(ph);
    free(pt);
}

sh_hull *sh_hull_build(const sh_shape *s, int level, sh_status *st)
{
    if (!s || !s->prepared) {
        sh_status_set(st, SH_EUSAGE, "sh_hull_build: shape not prepared");
        return NULL;
    }
    if (level <= 0)
        level = 4;
    if (level > HULL_MAXL - 1)
        level = HULL_MAXL - 1;
    sh_hull *h = calloc(1, sizeof *h);
    sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
    if (!h || !ws)
        goto nomem;
    memcpy(h->c, s->mass.centroid, sizeof h->c);
    double G, H, T, R;
    coef_bounds(s, h->c, &G, &H, &T, &R);
    h->L = level;
    h->nt0 = 8;
    h->np0 = 16;
    /* direction table: 2^(L+2) x 2^(L+3), mips down to 1 x 2 */
    int tn = 1 << (level + 2);
    h->nmip = 0;
    for (int m = 0; m < HULL_MAXMIP && (tn >> m) >= 1; m++) {
        h->mt[m] = tn >> m;
        h->mp[m] = 2 * (tn >> m);
        h->mip[m] = malloc(sizeof(double) * (size_t)h->mt[m] * h->mp[m]);
        if (!h->mip[m])
            goto nomem;
        h->nmip = m + 1;
    }
    size_t n0 = (size_t)h->mt[0] * h->mp[0];
    h->rin_tab = malloc(sizeof(double) * n0);
    if (!h->rin_tab)
        goto nomem;
    for (size_t k = 0; k < n0; k++)
        h->mip[0][k] = h->rin_tab[k] = -1;
    double rmin = INFINITY, rlo = INFINITY;
    for (int l = 0; l <= level; l++) {
        int nt = h->nt0 << l, np = h->np0 << l;
        h->cov[l] = malloc(sizeof(double) * 4 * (size_t)nt * np);
        if (!h->cov[l])
            goto nomem;
        cover_level(s, h->c, T, nt, np, h->cov[l], NULL, &rmin, NULL, ws);
    }
    /* the direction table from a cover twice finer than the leaves */
    cover_level(s, h->c, T, h->nt0 << (level + 1), h->np0 << (level + 1),
                NULL, h, &rmin, &rlo, ws);
    double mx = 0;
    for (size_t k = 0; k < n0; k++)
        if (h->mip[0][k] > mx)
            mx = h->mip[0][k];
    for (size_t k = 0; k < n0; k++)
        if (h->mip[0][k] < 0)
            h->mip[0][k] = mx; /* no ball reached it: conservative */
    for (int m = 1; m < h->nmip; m++)
        for (int i = 0; i < h->mt[m]; i++)
            for (int j = 0; j < h->mp[m]; j++) {
                const double *f = h->mip[m - 1];
                int pp = h->mp[m - 1];
                double v = f[(size_t)(2 * i) * pp + 2 * j];
                v = fmax(v, f[(size_t)(2 * i) * pp + 2 * j + 1]);
                v = fmax(v, f[(size_t)(2 * i + 1) * pp + 2 * j]);
                v = fmax(v, f[(size_t)(2 * i + 1) * pp + 2 * j + 1]);
                h->mip[m][(size_t)i * h->mp[m] + j] = v;
            }
    h->r_outer = mx;
    h->r_inner = rmin;
    h->r_inner_lo = rlo > 0 ? rlo : 0;
    for (size_t k = 0; k < n0; k++)
        if (h->rin_tab[k] < 0)
            h->rin_tab[k] = h->r_inner_lo;
    sh_eval_ws_free(ws);
    return h;
nomem:
    sh_eval_ws_free(ws);
    sh_hull_free(h);
    sh_status_set(st, SH_ENOMEM, "out of memory building the overlap hull");
    return NULL;
}

/* every ball of A's cover (transformed by y = M x + t, radius k h + g) is
 * outside B's hull: 1 proven, 0 not */
static int cover_clear(const sh_hull *ha, const double M[9], const double t[3],
                       double k, double g, const sh_hull *hb)
{
    typedef struct { int l, i, j; } item;
    item stk[4 * 64 + 8 * 16 * 4 + 64];
    int n = 0;
    int nt0 = ha->nt0, np0 = ha->np0;
    /* level 0 handled in a loop, deeper levels on a small stack */
    for (int i0 = 0; i0 < nt0; i0++)
        for (int j0 = 0; j0 < np0; j0++) {
            stk[n++] = (item){0, i0, j0};
            while (n > 0) {
                item it = stk[--n];
                int np = np0 << it.l;
                const double *cc =
                    ha->cov[it.l] + 4 * ((size_t)it.i * np + it.j);
                double y[3];
                for (int r = 0; r < 3; r++)
                    y[r] = M[3 * r] * cc[0] + M[3 * r + 1] * cc[1] +
                           M[3 * r + 2] * cc[2] + t[r];
                double d = sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
                double hh = k * cc[3] + g;
                if (d - hh > hb->r_outer)
                    continue;
                if (d > hh) {
                    double th, ph;
                    dir_of_vec(y, d, &th, &ph);
                    double mx = hull_cone_max(hb, th, ph, asin(hh / d));
                    if (d - hh > mx)
                        continue;
                }
                if (it.l >= ha->L)
                    return 0;
                for (int q = 0; q < 4; q++)
                    stk[n++] = (item){it.l + 1, 2 * it.i + (q & 1),
                                      2 * it.j + (q >> 1)};
            }
        }
    return 1;
}

static void mat_t_mul(const double A[9], const double B[9], double C[9])
{
    /* C = A^T B */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = A[i] * B[j] + A[3 + i] * B[3 + j] +
                           A[6 + i] * B[6 + j];
}

/* y = M x + t with x in A's centroid frame and y in B's (B units) */
static void rel_transform(const sh_pose *pa, const sh_pose *pb, double M[9],
                          double t[3])
{
    double Ra[9], Rb[9];
    sh_quat_to_mat(pa->q, Ra);
    sh_quat_to_mat(pb->q, Rb);
    mat_t_mul(Rb, Ra, M);
    double k = pa->scale / pb->scale;
    for (int i = 0; i < 9; i++)
        M[i] *= k;
    double dpos[3] = {pa->pos[0] - pb->pos[0], pa->pos[1] - pb->pos[1],
                      pa->pos[2] - pb->pos[2]};
    for (int i = 0; i < 3; i++)
        t[i] = (Rb[i] * dpos[0] + Rb[3 + i] * dpos[1] + Rb[6 + i] * dpos[2]) /
               pb->scale;
}

int sh_hull_disjoint(const sh_hull *ha, const sh_pose *pa, const sh_hull *hb,
                     const sh_pose *pb, double gap)
{
    double dx = pa->pos[0] - pb->pos[0], dy = pa->pos[1] - pb->pos[1],
           dz = pa->pos[2] - pb->pos[2];
    double dist = sqrt(dx * dx + dy * dy + dz * dz);
    if (gap < 0)
        gap = 0;
    if (dist > pa->scale * ha->r_outer + pb->scale * hb->r_outer + gap)
        return 1;
    if (dist < pa->scale * ha->r_inner + pb->scale * hb->r_inner)
        return 0;
    double M[9], t[3];
    rel_transform(pa, pb, M, t);
    if (!cover_clear(ha, M, t, pa->scale / pb->scale, gap / pb->scale, hb))
        return 0;
    rel_transform(pb, pa, M, t);
    return cover_clear(hb, M, t, pb->scale / pa->scale, gap / pa->scale, ha);
}

/* ---- body vs half-space / cylinder / polygon ---------------------------------*/

typedef struct posed {
    const sh_hull *h;
    double R[9];
    double pos[3];
    double s;
} posed;

static void posed_set(posed *p, const sh_hull *h, const sh_pose *ps)
{
    p->h = h;
    sh_quat_to_mat(ps->q, p->R);
    memcpy(p->pos, ps->pos, sizeof p->pos);
    p->s = ps->scale;
}

static void posed_world(const posed *p, const double *x, double w[3])
{
    for (int r = 0; r < 3; r++)
        w[r] = p->pos[r] + p->s * (p->R[3 * r] * x[0] + p->R[3 * r + 1] * x[1] +
                                   p->R[3 * r + 2] * x[2]);
}

/* generic hierarchical cover test: fn(world centre, world radius, ctx)
 * returns 1 clear, 0 undecided, -1 certainly violated */
typedef int (*ball_fn)(const double w[3], double r, const void *ctx);

static int cover_test(const posed *p, ball_fn fn, const void *ctx)
{
    const sh_hull *h = p->h;
    typedef struct { int l, i, j; } item;
    item stk[4 * 64 + 64];
    for (int i0 = 0; i0 < h->nt0; i0++)
        for (int j0 = 0; j0 < h->np0; j0++) {
            int n = 0;
            stk[n++] = (item){0, i0, j0};
            while (n > 0) {
                item it = stk[--n];
                int np = h->np0 << it.l;
                const double *cc = h->cov[it.l] + 4 * ((size_t)it.i * np + it.j);
                double w[3];
                posed_world(p, cc, w);
                int r = fn(w, p->s * cc[3], ctx);
                if (r > 0)
                    continue;
                if (r < 0 && it.l >= h->L)
                    return 0;
                if (it.l >= h->L)
                    return 0;
                for (int q = 0; q < 4; q++)
                    stk[n++] = (item){it.l + 1, 2 * it.i + (q & 1),
                                      2 * it.j + (q >> 1)};
            }
        }
    return 1;
}

typedef struct plane_ctx { double p0[3], n[3], gap; } plane_ctx;

static int plane_fn(const double w[3], double r, const void *ctx)
{
    const plane_ctx *c = ctx;
    double d = (w[0] - c->p0[0]) * c->n[0] + (w[1] - c->p0[1]) * c->n[1] +
               (w[2] - c->p0[2]) * c->n[2];
    return d - r >= c->gap ? 1 : 0;
}

/* whole body on the positive side of the plane, clearance >= gap */
static int body_above_plane(const posed *p, const double p0[3],
                            const double n[3], double gap)
{
    double d = (p->pos[0] - p0[0]) * n[0] + (p->pos[1] - p0[1]) * n[1] +
               (p->pos[2] - p0[2]) * n[2];
    if (d - p->s * p->h->r_outer >= gap)
        return 1;
    if (d < gap)
        return 0;   /* centroid itself too close or behind */
    plane_ctx c;
    memcpy(c.p0, p0, sizeof c.p0);
    memcpy(c.n, n, sizeof c.n);
    c.gap = gap;
    return cover_test(p, plane_fn, &c);
}

typedef struct cyl_ctx { double cx, cy, R, gap; } cyl_ctx;

static int cyl_fn(const double w[3], double r, const void *ctx)
{
    const cyl_ctx *c = ctx;
    double dx = w[0] - c->cx, dy = w[1] - c->cy;
    return sqrt(dx * dx + dy * dy) + r + c->gap <= c->R ? 1 : 0;
}

typedef struct poly_ctx { const sh_scene_wall *w; double gap; } poly_ctx;

/* distance from x to a convex planar polygon */
static double poly_dist(const sh_scene_wall *w, const double x[3])
{
    const double *n = w->normal;
    double off = (x[0] - w->point[0]) * n[0] + (x[1] - w->point[1]) * n[1] +
                 (x[2] - w->point[2]) * n[2];
    double q[3] = {x[0] - off * n[0], x[1] - off * n[1], x[2] - off * n[2]};
    int inside = 1;
    for (int k = 0; k < w->nvert && inside; k++) {
        const double *a = w->vert + 3 * k, *b = w->vert + 3 * ((k + 1) % w->nvert);
        double e[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        double v[3] = {q[0] - a[0], q[1] - a[1], q[2] - a[2]};
        double cr[3] = {e[1] * v[2] - e[2] * v[1], e[2] * v[0] - e[0] * v[2],
                        e[0] * v[1] - e[1] * v[0]};
        if (cr[0] * n[0] + cr[1] * n[1] + cr[2] * n[2] < 0)
            inside = 0;
    }
    if (inside)
        return fabs(off);
    double best = INFINITY;
    for (int k = 0; k < w->nvert; k++) {
        const double *a = w->vert + 3 * k, *b = w->vert + 3 * ((k + 1) % w->nvert);
        double e[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        double v[3] = {x[0] - a[0], x[1] - a[1], x[2] - a[2]};
        double ee = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
        double tt = ee > 0 ? (v[0] * e[0] + v[1] * e[1] + v[2] * e[2]) / ee : 0;
        if (tt < 0)
            tt = 0;
        if (tt > 1)
            tt = 1;
        double dd[3] = {v[0] - tt * e[0], v[1] - tt * e[1], v[2] - tt * e[2]};
        double dist = sqrt(dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2]);
        if (dist < best)
            best = dist;
    }
    return best;
}

static int poly_fn(const double x[3], double r, const void *ctx)
{
    const poly_ctx *c = ctx;
    return poly_dist(c->w, x) - r >= c->gap ? 1 : 0;
}

/* centroid projects into the polygon */
static int in_front(const sh_scene_wall *w, const double x[3], double *off)
{
    const double *n = w->normal;
    *off = (x[0] - w->point[0]) * n[0] + (x[1] - w->point[1]) * n[1] +
           (x[2] - w->point[2]) * n[2];
    double q[3] = {x[0] - *off * n[0], x[1] - *off * n[1], x[2] - *off * n[2]};
    for (int k = 0; k < w->nvert; k++) {
        const double *a = w->vert + 3 * k, *b = w->vert + 3 * ((k + 1) % w->nvert);
        double e[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        double v[3] = {q[0] - a[0], q[1] - a[1], q[2] - a[2]};
        double cr[3] = {e[1] * v[2] - e[2] * v[1], e[2] * v[0] - e[0] * v[2],
                        e[0] * v[1] - e[1] * v[0]};
        if (cr[0] * n[0] + cr[1] * n[1] + cr[2] * n[2] < 0)
            return 0;
    }
    return 1;
}

/* Body vs the scene's walls.  0 ok, else 1 + index of the offending wall
 * (*why: 0 overlaps/too close, 1 behind/outside) */
static int body_vs_walls(const sh_scene *sc, const posed *p, double gap,
                         int *why)
{
    for (int i = 0; i < sc->n_walls; i++) {
        const sh_scene_wall *w = &sc->walls[i];
        if (w->kind == SH_SCENE_WALL_PLANE) {
            if (!body_above_plane(p, w->point, w->normal, gap)) {
                *why = 0;
                return 1 + i;
            }
            continue;
        }
        /* polygon: quick reject by bounding sphere */
        if (poly_dist(w, p->pos) - p->s * p->h->r_outer >= gap)
            goto front;
        {
            poly_ctx c = {w, gap};
            if (!cover_test(p, poly_fn, &c)) {
                *why = 0;
                return 1 + i;
            }
        }
front: {
            double off;
            if (in_front(w, p->pos, &off) && off < 0) {
                *why = 1;
                return 1 + i;
            }
        }
    }
    /* box and hourglass groups: centroid inside every plane of the group */
    for (int g = 0; g < sc->n_groups; g++) {
        const sh_wall_group *gr = &sc->groups[g];
        if (strcmp(gr->kind, "box") != 0 && strcmp(gr->kind, "hourglass") != 0)
            continue;
        for (int i = gr->first; i < gr->first + gr->count; i++) {
            const sh_scene_wall *w = &sc->walls[i];
            double off = (p->pos[0] - w->point[0]) * w->normal[0] +
                         (p->pos[1] - w->point[1]) * w->normal[1] +
                         (p->pos[2] - w->point[2]) * w->normal[2];
            if (off < 0) {
                *why = 1;
                return 1 + i;
            }
        }
    }
    return 0;
}

/* body inside the region with clearance gap */
static int body_in_region(const sh_region *r, const posed *p, double gap)
{
    if (r->kind == SH_REGION_NONE)
        return 1;
    double rr = p->s * p->h->r_outer;
    if (r->kind == SH_REGION_BOX) {
        int inside = 1;
        for (int d = 0; d < 3; d++)
            if (p->pos[d] - rr < r->lo[d] + gap ||
                p->pos[d] + rr > r->hi[d] - gap)
                inside = 0;
        if (inside)
            return 1;
        for (int d = 0; d < 3; d++)
            for (int sd = 0; sd < 2; sd++) {
                double p0[3] = {0, 0, 0}, n[3] = {0, 0, 0};
                p0[d] = sd ? r->hi[d] : r->lo[d];
                n[d] = sd ? -1 : 1;
                if (!body_above_plane(p, p0, n, gap))
                    return 0;
            }
        return 1;
    }
    /* cylinder, axis +z */
    double z0 = r->centre[2], z1 = r->centre[2] + r->height;
    double p0[3] = {0, 0, z0}, n0[3] = {0, 0, 1}, p1[3] = {0, 0, z1},
           n1[3] = {0, 0, -1};
    if (!body_above_plane(p, p0, n0, gap) || !body_above_plane(p, p1, n1, gap))
        return 0;
    double dx = p->pos[0] - r->centre[0], dy = p->pos[1] - r->centre[1];
    double rho = sqrt(dx * dx + dy * dy);
    if (rho + rr + gap <= r->radius)
        return 1;
    if (rho + gap > r->radius)
        return 0;
    cyl_ctx c = {r->centre[0], r->centre[1], r->radius, gap};
    return cover_test(p, cyl_fn, &c);
}

/* ---- spatial grid over bodies ---------------------------------------------------*/

typedef struct grid {
    double lo[3], cell;
    int n[3];
    int *head;      /* per cell: first body, -1 */
    int *next;      /* per body */
    int cap;
} grid;

static int grid_init(grid *g, const double lo[3], const double hi[3],
                     double cell, int nbodies)
{
    memset(g, 0, sizeof *g);
    g->cell = cell;
    long tot = 1;
    for (int d = 0; d < 3; d++) {
        g->lo[d] = lo[d];
        double ext = hi[d] - lo[d];
        int nn = (int)ceil(ext / cell);
        if (nn < 1)
            nn = 1;
        while ((double)tot * nn > 8e6 && nn > 1) {
            cell *= 1.25;
            g->cell = cell;
            nn = (int)ceil(ext / cell);
        }
        g->n[d] = nn;
        tot *= nn;
    }
    /* recompute with the final cell */
    tot = 1;
    for (int d = 0; d < 3; d++) {
        g->n[d] = (int)ceil((hi[d] - lo[d]) / g->cell);
        if (g->n[d] < 1)
            g->n[d] = 1;
        tot *= g->n[d];
    }
    g->head = malloc(sizeof(int) * (size_t)tot);
    g->cap = nbodies > 16 ? nbodies : 16;
    g->next = malloc(sizeof(int) * (size_t)g->cap);
    if (!g->head || !g->next)
        return -1;
    for (long k = 0; k < tot; k++)
        g->head[k] = -1;
    return 0;
}

static void grid_free(grid *g)
{
    free(g->head);
    free(g->next);
}

static int grid_coord(const grid *g, int d, double x)
{
    int i = (int)floor((x - g->lo[d]) / g->cell);
    if (i < 0)
        i = 0;
    if (i >= g->n[d])
        i = g->n[d] - 1;
    return i;
}

static int grid_add(grid *g, int id, const double x[3])
{
    if (id >= g->cap) {
        int nc = g->cap * 2;
        while (nc <= id)
            nc *= 2;
        int *nn = realloc(g->next, sizeof(int) * (size_t)nc);
        if (!nn)
            return -1;
        g->next = nn;
        g->cap = nc;
    }
    int i = grid_coord(g, 0, x[0]), j = grid_coord(g, 1, x[1]),
        k = grid_coord(g, 2, x[2]);
    size_t c = ((size_t)k * g->n[1] + j) * g->n[0] + i;
    g->next[id] = g->head[c];
    g->head[c] = id;
    return 0;
}

/* ---- packing context --------------------------------------------------------------*/

typedef struct pctx {
    sh_scene *sc;
    sh_hull **hull;     /* per scene shape (NULL until needed) */
    sh_pair_shape **ps; /* per scene shape, with hull (exact pair test) */
    sh_pair_ws *pw;     /* workspace of the exact test (degree max_N) */
    int max_N;
    double *Rm;         /* 9 per body: rotation matrix of its pose */
    int cap_R;
    grid g;
    double rmax_world;  /* largest bounding radius of any body (m) */
    double gap;
    long exact_tests;   /* sh_pair_closest calls */
    long cheap_accept, cheap_reject, exact_overlap;
} pctx;

static void pctx_free(pctx *c)
{
    if (c->hull)
        for (int i = 0; i < c->sc->n_shapes; i++)
            sh_hull_free(c->hull[i]);
    if (c->ps)
        for (int i = 0; i < c->sc->n_shapes; i++)
            sh_pair_shape_free(c->ps[i]);
    free(c->hull);
    free(c->ps);
    sh_pair_ws_free(c->pw);
    free(c->Rm);
    grid_free(&c->g);
}

/* rotation matrix of body i, kept in c->Rm */
static int pctx_set_R(pctx *c, int i)
{
    if (i >= c->cap_R) {
        int nc = c->cap_R > 0 ? 2 * c->cap_R : 1024;
        while (nc <= i)
            nc *= 2;
        double *nr = realloc(c->Rm, sizeof(double) * 9 * (size_t)nc);
        if (!nr)
            return -1;
        c->Rm = nr;
        c->cap_R = nc;
    }
    sh_quat_to_mat(c->sc->bodies[i].pose.q, c->Rm + 9 * (size_t)i);
    return 0;
}

static int ensure_hulls(pctx *c, const int *need, int n, int level,
                        int nthreads, sh_status *st)
{
    int err = 0;
    sh_status first;
    sh_status_clear(&first);
    (void)nthreads;
#pragma omp parallel for schedule(dynamic, 1) num_threads(nthreads > 0 ? nthreads : omp_get_max_threads()) if (n > 1)
    for (int k = 0; k < n; k++) {
        int i = need[k];
        if (c->hull[i])
            continue;
        sh_status s1;
        sh_hull *h = sh_hull_build(c->sc->shapes[i], level, &s1);
        sh_pair_shape *ps = h ? sh_pair_shape_alloc(c->sc->shapes[i], &s1)
                              : NULL;
        if (!h || !ps) {
#pragma omp critical
            {
                if (!err) {
                    err = 1;
                    first = s1;
                }
            }
        }
        c->hull[i] = h;
        c->ps[i] = ps;
    }
    if (err)
        return sh_status_set(st, first.code ? first.code : SH_ENOMEM, "%s",
                             first.msg);
    int mx = 0;
    for (int i = 0; i < c->sc->n_shapes; i++)
        if (c->hull[i] && c->sc->shapes[i]->N > mx)
            mx = c->sc->shapes[i]->N;
    if (mx > c->max_N || !c->pw) {
        sh_pair_ws_free(c->pw);
        c->max_N = mx;
        if (!(c->pw = sh_pair_ws_alloc(mx)))
            return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    return SH_OK;
}

/* sampled inner radial function of a hull in body-frame direction v
 * (unit) */
static double rin_dir(const sh_hull *h, const double v[3])
{
    double th, ph;
    dir_of_vec(v, 1.0, &th, &ph);
    int i = (int)(th / (M_PI / h->mt[0])), j = (int)(ph / (2 * M_PI / h->mp[0]));
    if (i >= h->mt[0])
        i = h->mt[0] - 1;
    if (j >= h->mp[0])
        j = h->mp[0] - 1;
    return h->rin_tab[(size_t)i * h->mp[0] + j];
}

/* Bodies a and b (shapes sa, sb, poses, rotation matrices), centres d2
 * apart squared, already inside each other's bounding spheres.  1: proven
 * disjoint with clearance >= gap; 0: overlap, too close or not proven.
 * (1) separating plane normal to the centre line from the support
 * functions (sh_pair_support, upper bounds): accept; (2) the centre-line
 * segments inside the bodies (sampled inner radial tables) meet: reject;
 * (3) the exact SH surface test sh_pair_closest: accept iff no surface
 * points are within gap (+ 1e-9 size) of each other and neither body can
 * contain the other. */
static int pair_clear(pctx *c, int sa, const sh_pose *pa, const double *Ra,
                      int sb, const sh_pose *pb, const double *Rb, double d2)
{
    const sh_hull *ha = c->hull[sa], *hb = c->hull[sb];
    double d = sqrt(d2);
    if (!(d > 0))
        return 0;
    double u[3] = {(pb->pos[0] - pa->pos[0]) / d, (pb->pos[1] - pa->pos[1]) / d,
                   (pb->pos[2] - pa->pos[2]) / d};
    double ua[3], ub[3];
    for (int k = 0; k < 3; k++) {
        ua[k] = Ra[k] * u[0] + Ra[3 + k] * u[1] + Ra[6 + k] * u[2];
        ub[k] = -(Rb[k] * u[0] + Rb[3 + k] * u[1] + Rb[6 + k] * u[2]);
    }
    double hA = pa->scale * sh_pair_support(c->ps[sa], ua),
           hB = pb->scale * sh_pair_support(c->ps[sb], ub);
    if (hA + hB + c->gap < d) {
        c->cheap_accept++;
        return 1;
    }
    double ra = pa->scale * rin_dir(ha, ua), rb = pb->scale * rin_dir(hb, ub);
    if (ra + rb + c->gap > d) {
        c->cheap_reject++;
        return 0;
    }
    /* (1b) separating planes in other directions: hill-climb the margin
     * m(n) = (pb - pa).n - h_A(n) - h_B(-n) from the centre line */
    {
        double dv[3] = {pb->pos[0] - pa->pos[0], pb->pos[1] - pa->pos[1],
                        pb->pos[2] - pa->pos[2]};
        double n[3] = {u[0], u[1], u[2]}, best = d - hA - hB;
        double e1[3], e2[3];
        /* orthonormal frame about u */
        double t[3] = {fabs(u[0]) < 0.9 ? 1 : 0, fabs(u[0]) < 0.9 ? 0 : 1, 0};
        double dt = t[0] * u[0] + t[1] * u[1];
        for (int k = 0; k < 3; k++)
            e1[k] = t[k] - dt * u[k];
        double ne = sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]);
        for (int k = 0; k < 3; k++)
            e1[k] /= ne;
        e2[0] = u[1] * e1[2] - u[2] * e1[1];
        e2[1] = u[2] * e1[0] - u[0] * e1[2];
        e2[2] = u[0] * e1[1] - u[1] * e1[0];
        double step = 0.3;
        for (int it = 0; it < 12 && step > 0.01; it++) {
            int improved = 0;
            for (int q = 0; q < 4; q++) {
                double a1 = (q == 0 ? step : q == 1 ? -step : 0),
                       a2 = (q == 2 ? step : q == 3 ? -step : 0);
                double m[3], mm = 0;
                for (int k = 0; k < 3; k++) {
                    m[k] = n[k] + a1 * e1[k] + a2 * e2[k];
                    mm += m[k] * m[k];
                }
                mm = sqrt(mm);
                for (int k = 0; k < 3; k++)
                    m[k] /= mm;
                double va[3], vb[3];
                for (int k = 0; k < 3; k++) {
                    va[k] = Ra[k] * m[0] + Ra[3 + k] * m[1] + Ra[6 + k] * m[2];
                    vb[k] = -(Rb[k] * m[0] + Rb[3 + k] * m[1] +
                              Rb[6 + k] * m[2]);
                }
                double marg = dv[0] * m[0] + dv[1] * m[1] + dv[2] * m[2] -
                              pa->scale * sh_pair_support(c->ps[sa], va) -
                              pb->scale * sh_pair_support(c->ps[sb], vb);
                if (marg > best) {
                    best = marg;
                    memcpy(n, m, sizeof n);
                    improved = 1;
                    break;
                }
            }
            if (best > c->gap) {
                c->cheap_accept++;
                return 1;
            }
            if (!improved)
                step /= 2;
        }
    }
    /* (2b) a point of A's level-0 surface cover inside B's sampled inner
     * radial function: overlap */
    {
        double M[9], t[3];
        rel_transform(pa, pb, M, t);
        for (int pass = 0; pass < 2; pass++) {
            const sh_hull *h1 = pass ? hb : ha, *h2 = pass ? ha : hb;
            if (pass)
                rel_transform(pb, pa, M, t);
            int nn = h1->nt0 * h1->np0;
            for (int q = 0; q < nn; q++) {
                const double *cc = h1->cov[0] + 4 * (size_t)q;
                double y[3];
                for (int r = 0; r < 3; r++)
                    y[r] = M[3 * r] * cc[0] + M[3 * r + 1] * cc[1] +
                           M[3 * r + 2] * cc[2] + t[r];
                double dy = sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
                if (!(dy > 0))
                    continue;
                double v[3] = {y[0] / dy, y[1] / dy, y[2] / dy};
                if (dy < rin_dir(h2, v)) {
                    c->cheap_reject++;
                    return 0;
                }
            }
        }
    }
    double RA = pa->scale * ha->r_outer, RB = pb->scale * hb->r_outer;
    /* nesting: B inside A needs the ball (pb, r_inner_lo B) inside the
     * ball (pa, RA) */
    if (d + pb->scale * hb->r_inner_lo <= RA ||
        d + pa->scale * ha->r_inner_lo <= RB)
        return 0;
    c->exact_tests++;
    sh_pair_body A, B;
    if (sh_pair_body_set(&A, c->sc->shapes[sa], c->ps[sa], pa, NULL) ||
        sh_pair_body_set(&B, c->sc->shapes[sb], c->ps[sb], pb, NULL))
        return 0;
    double size = fmax(RA, RB);
    sh_pair_opts o;
    sh_pair_opts_default(&o, size);
    sh_pair_contact ct;
    int found = 1;
    if (sh_pair_closest(&A, &B, c->gap + 1e-9 * size, &o, &ct, &found, c->pw,
                        NULL))
        return 0;
    if (found)
        c->exact_overlap++;
    return !found;
}

/* candidate body b vs bodies in the grid: -1 ok, else index of a body it
 * may overlap */
static int check_neighbours(pctx *c, const sh_pose *pb, int shape,
                            int skip_upto)
{
    const sh_hull *hb = c->hull[shape];
    double Rb[9];
    sh_quat_to_mat(pb->q, Rb);
    double reach = pb->scale * hb->r_outer + c->rmax_world + c->gap;
    int r = (int)ceil(reach / c->g.cell);
    int ci = grid_coord(&c->g, 0, pb->pos[0]), cj = grid_coord(&c->g, 1, pb->pos[1]),
        ck = grid_coord(&c->g, 2, pb->pos[2]);
    for (int k = ck - r; k <= ck + r; k++) {
        if (k < 0 || k >= c->g.n[2])
            continue;
        for (int j = cj - r; j <= cj + r; j++) {
            if (j < 0 || j >= c->g.n[1])
                continue;
            for (int i = ci - r; i <= ci + r; i++) {
                if (i < 0 || i >= c->g.n[0])
                    continue;
                size_t cell = ((size_t)k * c->g.n[1] + j) * c->g.n[0] + i;
                for (int o = c->g.head[cell]; o >= 0; o = c->g.next[o]) {
                    if (o < skip_upto)
                        continue;
                    const sh_body *ob = &c->sc->bodies[o];
                    const sh_hull *ho = c->hull[ob->shape];
                    double dx = ob->pose.pos[0] - pb->pos[0],
                           dy = ob->pose.pos[1] - pb->pos[1],
                           dz = ob->pose.pos[2] - pb->pos[2];
                    double d2 = dx * dx + dy * dy + dz * dz;
                    double rs = pb->scale * hb->r_outer +
                                ob->pose.scale * ho->r_outer + c->gap;
                    if (d2 > rs * rs)
                        continue;
                    double ri = pb->scale * hb->r_inner_lo +
                                ob->pose.scale * ho->r_inner_lo;
                    if (d2 < ri * ri)
                        return o;
                    if (!pair_clear(c, shape, pb, Rb, ob->shape, &ob->pose,
                                    c->Rm + 9 * (size_t)o, d2))
                        return o;
                }
            }
        }
    }
    return -1;
}

void sh_pack_opts_default(sh_pack_opts *o)
{
    memset(o, 0, sizeof *o);
    o->place = SH_PACK_RSA;
    o->size = SH_SIZE_UNIT_SPHERE;
    o->unit_radius = 1.0;
    o->random_orientation = 1;
    o->jitter = 0;
    o->gap = 0;
    o->max_attempts = 20000;
    o->material = 0;
    o->seed = 1;
    o->hull_level = 0;
}

/* uniform random rotation (Shoemake 1992) */
static void random_quat(gsl_rng *r, double q[4])
{
    double u1 = gsl_rng_uniform(r), u2 = gsl_rng_uniform(r),
           u3 = gsl_rng_uniform(r);
    double a = sqrt(1 - u1), b = sqrt(u1);
    q[0] = b * cos(2 * M_PI * u3);
    q[1] = a * sin(2 * M_PI * u2);
    q[2] = a * cos(2 * M_PI * u2);
    q[3] = b * sin(2 * M_PI * u3);
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int i = 0; i < 4; i++)
        q[i] /= n;
}

/* equivalent-sphere diameter (m) by the size rule; NAN for unit-sphere */
static double draw_size(const sh_pack_opts *o, gsl_rng *r, long k)
{
    switch (o->size) {
    case SH_SIZE_ESD:
        return o->d;
    case SH_SIZE_LIST:
        return o->d_list[k % o->n_list];
    case SH_SIZE_UNIFORM:
        return o->d_min + (o->d_max - o->d_min) * gsl_rng_uniform(r);
    case SH_SIZE_LOGNORMAL:
        for (int t = 0; t < 100000; t++) {
            double d = gsl_ran_lognormal(r, o->ln_mu, o->ln_sigma);
            if ((o->d_min <= 0 || d >= o->d_min) &&
                (o->d_max <= 0 || d <= o->d_max))
                return d;
        }
        return NAN;
    case SH_SIZE_SIEVE: {
        /* draw by mass (inverse of the passing curve, log-linear), then
         * accept with probability (d_lo / d)^3: number-weighted sizes
         * whose mass distribution is the sieve curve */
        const double *sd = o->sieve_d, *sp = o->sieve_p;
        int n = o->n_sieve;
        double dlo = sd[0];
        for (int t = 0; t < 1000000; t++) {
            double u = sp[0] + (sp[n - 1] - sp[0]) * gsl_rng_uniform(r);
            int i = 0;
            while (i < n - 2 && sp[i + 1] < u)
                i++;
            double f = sp[i + 1] > sp[i] ? (u - sp[i]) / (sp[i + 1] - sp[i]) : 0;
            double d = exp(log(sd[i]) + f * (log(sd[i + 1]) - log(sd[i])));
            double acc = pow(dlo / d, 3);
            if (gsl_rng_uniform(r) < acc)
                return d;
        }
        return NAN;
    }
    default:
        return NAN;
    }
}

static int check_opts(const sh_pack_opts *o, const sh_scene *sc,
                      const int *ids, int n_ids, sh_status *st)
{
    if (n_ids < 1 || !ids)
        return sh_status_set(st, SH_EUSAGE, "no shapes to pack");
    for (int i = 0; i < n_ids; i++)
        if (ids[i] < 0 || ids[i] >= sc->n_shapes)
            return sh_status_set(st, SH_EUSAGE, "shape index %d unknown (%d "
                                 "shapes)", ids[i], sc->n_shapes);
    if (o->material < 0 || o->material >= sc->n_materials)
        return sh_status_set(st, SH_EINVAL, "material index %d unknown (%d "
                             "materials)", o->material, sc->n_materials);
    if (!(o->gap >= 0) || !isfinite(o->gap))
        return sh_status_set(st, SH_EINVAL, "gap %g is negative", o->gap);
    switch (o->size) {
    case SH_SIZE_UNIT_SPHERE:
        if (!(o->unit_radius > 0) || !isfinite(o->unit_radius))
            return sh_status_set(st, SH_EINVAL, "unit radius %g is not "
                                 "positive", o->unit_radius);
        break;
    case SH_SIZE_ESD:
        if (!(o->d > 0) || !isfinite(o->d))
            return sh_status_set(st, SH_EINVAL, "grain size %g is not "
                                 "positive", o->d);
        break;
    case SH_SIZE_LIST:
        if (o->n_list < 1 || !o->d_list)
            return sh_status_set(st, SH_EINVAL, "empty size list");
        for (int i = 0; i < o->n_list; i++)
            if (!(o->d_list[i] > 0) || !isfinite(o->d_list[i]))
                return sh_status_set(st, SH_EINVAL, "size list entry %d: %g "
                                     "is not positive", i + 1, o->d_list[i]);
        break;
    case SH_SIZE_UNIFORM:
        if (!(o->d_min > 0) || !(o->d_max >= o->d_min) || !isfinite(o->d_max))
            return sh_status_set(st, SH_EINVAL, "uniform sizes %g..%g: need "
                                 "0 < min <= max", o->d_min, o->d_max);
        break;
    case SH_SIZE_LOGNORMAL:
        if (!isfinite(o->ln_mu) || !(o->ln_sigma >= 0) ||
            !isfinite(o->ln_sigma) || o->d_min < 0 || o->d_max < 0 ||
            (o->d_max > 0 && o->d_max < o->d_min))
            return sh_status_set(st, SH_EINVAL, "lognormal sizes: median "
                                 "%g, sigma %g, range %g..%g invalid",
                                 exp(o->ln_mu), o->ln_sigma, o->d_min,
                                 o->d_max);
        break;
    case SH_SIZE_SIEVE:
        if (o->n_sieve < 2 || !o->sieve_d || !o->sieve_p)
            return sh_status_set(st, SH_EINVAL, "sieve curve needs at least "
                                 "2 rows");
        for (int i = 0; i < o->n_sieve; i++) {
            if (!(o->sieve_d[i] > 0) || !isfinite(o->sieve_d[i]) ||
                !(o->sieve_p[i] >= 0 && o->sieve_p[i] <= 1))
                return sh_status_set(st, SH_EINVAL, "sieve row %d: size %g / "
                                     "passing fraction %g invalid", i + 1,
                                     o->sieve_d[i], o->sieve_p[i]);
            if (i > 0 && (!(o->sieve_d[i] > o->sieve_d[i - 1]) ||
                          o->sieve_p[i] < o->sieve_p[i - 1]))
                return sh_status_set(st, SH_EINVAL, "sieve row %d: sizes must "
                                     "increase and passing fractions not "
                                     "decrease", i + 1);
        }
        if (!(o->sieve_p[o->n_sieve - 1] > o->sieve_p[0]))
            return sh_status_set(st, SH_EINVAL, "sieve curve is flat");
        break;
    default:
        return sh_status_set(st, SH_EUSAGE, "size rule %d unknown", o->size);
    }
    if (o->place == SH_PACK_EXPLICIT) {
        if (o->n_explicit < 0 || (o->n_explicit > 0 && !o->x_explicit))
            return sh_status_set(st, SH_EUSAGE, "explicit placement without "
                                 "positions");
        return SH_OK;
    }
    if (o->place != SH_PACK_RSA && o->place != SH_PACK_LATTICE)
        return sh_status_set(st, SH_EUSAGE, "placement %d unknown", o->place);
    sh_status rs;
    if (o->region.kind == SH_REGION_NONE)
        return sh_status_set(st, SH_EINVAL, "no region (box or cylinder) to "
                             "pack into");
    sh_scene tmp;
    memset(&tmp, 0, sizeof tmp);
    sh_run_default(&tmp.run);
    tmp.region = o->region;
    if (sh_scene_validate(&tmp, &rs))
        return sh_status_set(st, rs.code, "%s", rs.msg);
    if (o->n < 0)
        return sh_status_set(st, SH_EINVAL, "number of grains %ld is negative",
                             o->n);
    if (!(o->target_fraction >= 0 && o->target_fraction < 1))
        return sh_status_set(st, SH_EINVAL, "target solid fraction %g outside "
                             "[0, 1)", o->target_fraction);
    if (o->n == 0 && o->target_fraction == 0)
        return sh_status_set(st, SH_EINVAL, "give a number of grains or a "
                             "target solid fraction");
    if (!(o->jitter >= 0 && o->jitter <= 0.5))
        return sh_status_set(st, SH_EINVAL, "jitter %g outside [0, 0.5]",
                             o->jitter);
    return SH_OK;
}

typedef struct grain {
    int shape;
    double scale;
    double vol;
} grain;

static int cmp_grain(const void *a, const void *b)
{
    const grain *x = a, *y = b;
    if (x->vol > y->vol)
        return -1;
    if (x->vol < y->vol)
        return 1;
    return 0;
}

static int try_place(pctx *c, sh_body *b, const sh_region *reg, int *who,
                     int *why)
{
    posed p;
    *who = -1;
    *why = 0;
    posed_set(&p, c->hull[b->shape], &b->pose);
    if (reg && !body_in_region(reg, &p, c->gap)) {
        *why = 2;
        return 0;
    }
    int w = body_vs_walls(c->sc, &p, c->gap, why);
    if (w) {
        *who = w - 1;
        *why = 10 + *why;
        return 0;
    }
    int o = check_neighbours(c, &b->pose, b->shape, 0);
    if (o >= 0) {
        *who = o;
        *why = 1;
        return 0;
    }
    return 1;
}

static int commit(pctx *c, const sh_body *b, sh_status *st)
{
    int idx;
    int rc = sh_scene_add_body(c->sc, b, &idx, st);
    if (rc)
        return rc;
    if (grid_add(&c->g, idx, b->pose.pos) < 0 || pctx_set_R(c, idx) < 0)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    double r = b->pose.scale * c->hull[b->shape]->r_outer;
    if (r > c->rmax_world)
        c->rmax_world = r;
    return SH_OK;
}

int sh_pack(sh_scene *sc, const int *ids, int n_ids, const sh_pack_opts *o,
            sh_pack_report *rep, sh_status *st)
{
    sh_pack_report R;
    memset(&R, 0, sizeof R);
    if (rep)
        *rep = R;
    if (!sc || !o)
        return sh_status_set(st, SH_EUSAGE, "sh_pack: NULL argument");
    int rc = check_opts(o, sc, ids, n_ids, st);
    if (rc)
        return rc;
    pctx c;
    memset(&c, 0, sizeof c);
    c.sc = sc;
    c.gap = o->gap;
    c.hull = calloc((size_t)sc->n_shapes + 1, sizeof *c.hull);
    c.ps = calloc((size_t)sc->n_shapes + 1, sizeof *c.ps);
    int *need = malloc(sizeof(int) * ((size_t)sc->n_shapes + 1));
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    grain *gr = NULL;
    long ng = 0;
    double *rsamp = calloc((size_t)sc->n_shapes + 1, sizeof(double));
    const sh_region *reg = NULL;
    double vreg = 0;
    double *skip = NULL;    /* lattice: skipped nodes */
    if (!c.hull || !c.ps || !need || !rng || !rsamp) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    gsl_rng_set(rng, (unsigned long)o->seed);
    {
        int nn = 0;
        char *used = calloc((size_t)sc->n_shapes + 1, 1);
        if (!used) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        for (int i = 0; i < n_ids; i++)
            used[ids[i]] = 1;
        for (int i = 0; i < sc->n_bodies; i++)
            used[sc->bodies[i].shape] = 1;
        for (int i = 0; i < sc->n_shapes; i++)
            if (used[i])
                need[nn++] = i;
        free(used);
        if ((rc = ensure_hulls(&c, need, nn, o->hull_level, o->nthreads, st)))
            goto done;
    }
    /* the grains to place: shape, scale, volume */
    reg = o->place == SH_PACK_EXPLICIT ? NULL : &o->region;
    vreg = reg ? sh_region_volume(reg) : 0;
    {
        long cap = 1024;
        gr = malloc(sizeof *gr * (size_t)cap);
        if (!gr) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        double vsum = 0;
        long want = o->place == SH_PACK_EXPLICIT ? o->n_explicit : o->n;
        for (long k = 0;; k++) {
            if (want > 0 && k >= want)
                break;
            if (want == 0 && (o->place == SH_PACK_EXPLICIT ||
                              vsum >= o->target_fraction * vreg))
                break;
            if (k >= 100000000L) {
                rc = sh_status_set(st, SH_EINVAL, "more than 1e8 grains "
                                   "needed");
                goto done;
            }
            if (ng >= cap) {
                cap *= 2;
                grain *ngr = realloc(gr, sizeof *gr * (size_t)cap);
                if (!ngr) {
                    rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                    goto done;
                }
                gr = ngr;
            }
            int shp;
            if (o->place == SH_PACK_EXPLICIT && o->shape_explicit) {
                shp = o->shape_explicit[k];
                if (shp < 0 || shp >= sc->n_shapes || !c.hull[shp]) {
                    int nn = 1;
                    need[0] = shp;
                    if (shp < 0 || shp >= sc->n_shapes) {
                        rc = sh_status_set(st, SH_EINVAL, "grain %ld: shape "
                                           "index %d unknown", k, shp);
                        goto done;
                    }
                    if ((rc = ensure_hulls(&c, need, nn, o->hull_level, 1,
                                           st)))
                        goto done;
                }
            } else if (o->place == SH_PACK_EXPLICIT || n_ids == 1) {
                shp = ids[k % n_ids];
            } else {
                shp = ids[gsl_rng_uniform_int(rng, (unsigned long)n_ids)];
            }
            double d = NAN;
            if (o->place == SH_PACK_EXPLICIT && o->d_explicit)
                d = o->d_explicit[k];
            else if (o->size != SH_SIZE_UNIT_SPHERE)
                d = draw_size(o, rng, k);
            if (o->size != SH_SIZE_UNIT_SPHERE || (o->d_explicit &&
                                                   o->place == SH_PACK_EXPLICIT)) {
                if (!(d > 0) || !isfinite(d)) {
                    rc = sh_status_set(st, SH_EINVAL, "grain %ld: size %g is "
                                       "not positive", k, d);
                    goto done;
                }
            }
            gr[ng].shape = shp;
            if (isnan(d)) {
                /* the paper's Sec. 5.1 rule: farthest point at unit_radius */
                if (!(rsamp[shp] > 0)) {
                    double rb;
                    if ((rc = sh_shape_radius_bound(sc->shapes[shp], &rb,
                                                    &rsamp[shp], st)))
                        goto done;
                }
                gr[ng].scale = o->unit_radius / rsamp[shp];
            } else {
                gr[ng].scale = d / sc->shapes[shp]->mass.esd;
            }
            double s3 = gr[ng].scale * gr[ng].scale * gr[ng].scale;
            gr[ng].vol = s3 * sc->shapes[shp]->mass.volume;
            vsum += gr[ng].vol;
            ng++;
        }
    }
    if (o->place == SH_PACK_RSA)
        qsort(gr, (size_t)ng, sizeof *gr, cmp_grain);
    /* grid over the region (or the explicit positions) and existing bodies */
    {
        double lo[3], hi[3], rmx = 0;
        for (long k = 0; k < ng; k++)
            rmx = fmax(rmx, gr[k].scale * c.hull[gr[k].shape]->r_outer);
        for (int i = 0; i < sc->n_bodies; i++)
            rmx = fmax(rmx, sc->bodies[i].pose.scale *
                                c.hull[sc->bodies[i].shape]->r_outer);
        for (int d = 0; d < 3; d++) {
            lo[d] = INFINITY;
            hi[d] = -INFINITY;
        }
        if (reg && reg->kind == SH_REGION_BOX)
            for (int d = 0; d < 3; d++) {
                lo[d] = reg->lo[d];
                hi[d] = reg->hi[d];
            }
        else if (reg) {
            lo[0] = reg->centre[0] - reg->radius;
            hi[0] = reg->centre[0] + reg->radius;
            lo[1] = reg->centre[1] - reg->radius;
            hi[1] = reg->centre[1] + reg->radius;
            lo[2] = reg->centre[2];
            hi[2] = reg->centre[2] + reg->height;
        }
        for (long k = 0; o->place == SH_PACK_EXPLICIT && k < o->n_explicit;
             k++)
            for (int d = 0; d < 3; d++) {
                double x = o->x_explicit[3 * k + d];
                if (!isfinite(x)) {
                    rc = sh_status_set(st, SH_EINVAL, "grain %ld: position "
                                       "not finite", k);
                    goto done;
                }
                lo[d] = fmin(lo[d], x);
                hi[d] = fmax(hi[d], x);
            }
        for (int i = 0; i < sc->n_bodies; i++)
            for (int d = 0; d < 3; d++) {
                lo[d] = fmin(lo[d], sc->bodies[i].pose.pos[d]);
                hi[d] = fmax(hi[d], sc->bodies[i].pose.pos[d]);
            }
        for (int d = 0; d < 3; d++)
            if (!(lo[d] <= hi[d])) {
                lo[d] = 0;
                hi[d] = 1;
            }
        if (!(rmx > 0))
            rmx = 1;
        if (grid_init(&c.g, lo, hi, 2 * rmx + o->gap, sc->n_bodies + (int)ng) <
            0) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        for (int i = 0; i < sc->n_bodies; i++) {
            grid_add(&c.g, i, sc->bodies[i].pose.pos);
            if (pctx_set_R(&c, i) < 0) {
                rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                goto done;
            }
            c.rmax_world = fmax(c.rmax_world,
                                sc->bodies[i].pose.scale *
                                    c.hull[sc->bodies[i].shape]->r_outer);
        }
        /* neighbour reach covers the largest grain still to come */
        c.rmax_world = fmax(c.rmax_world, rmx);
    }
    int first_new = sc->n_bodies;
    sh_body b;
    memset(&b, 0, sizeof b);
    b.material = o->material;
    b.motion = SH_MOTION_FREE;
    if (o->place == SH_PACK_EXPLICIT) {
        for (long k = 0; k < ng; k++) {
            b.shape = gr[k].shape;
            b.pose.scale = gr[k].scale;
            memcpy(b.pose.pos, o->x_explicit + 3 * k, sizeof b.pose.pos);
            if (o->q_explicit) {
                memcpy(b.pose.q, o->q_explicit + 4 * k, sizeof b.pose.q);
                double qn = sqrt(b.pose.q[0] * b.pose.q[0] +
                                 b.pose.q[1] * b.pose.q[1] +
                                 b.pose.q[2] * b.pose.q[2] +
                                 b.pose.q[3] * b.pose.q[3]);
                if (!(qn > 0) || !isfinite(qn)) {
                    rc = sh_status_set(st, SH_EINVAL, "grain %ld: quaternion "
                                       "is zero or not finite", k);
                    goto done;
                }
                for (int d = 0; d < 4; d++)
                    b.pose.q[d] /= qn;
            } else if (o->random_orientation) {
                random_quat(rng, b.pose.q);
            } else {
                b.pose.q[0] = 1;
                b.pose.q[1] = b.pose.q[2] = b.pose.q[3] = 0;
            }
            int who, why;
            if (!try_place(&c, &b, NULL, &who, &why)) {
                if (why == 1)
                    rc = sh_status_set(st, SH_EINVAL,
                                       "grain %ld at (%g %g %g) overlaps body "
                                       "%d at (%g %g %g) (or is closer than "
                                       "the overlap test can resolve)",
                                       k, b.pose.pos[0], b.pose.pos[1],
                                       b.pose.pos[2], who,
                                       sc->bodies[who].pose.pos[0],
                                       sc->bodies[who].pose.pos[1],
                                       sc->bodies[who].pose.pos[2]);
                else
                    rc = sh_status_set(st, SH_EINVAL,
                                       "grain %ld at (%g %g %g) %s wall %d "
                                       "(%s)",
                                       k, b.pose.pos[0], b.pose.pos[1],
                                       b.pose.pos[2],
                                       why == 11 ? "is outside" : "touches",
                                       who,
                                       sc->groups[sc->walls[who].group].desc);
                goto done;
            }
            if ((rc = commit(&c, &b, st)))
                goto done;
            R.placed++;
            R.solids_volume += gr[k].vol;
        }
        R.complete = 1;
    } else if (o->place == SH_PACK_LATTICE) {
        /* Rectangular lattice inset from the region's bounding box by the
         * largest grain's equivalent radius m (so grains near the faces can
         * fit), n_d nodes per axis at spacing a_d = (L_d - 2m)/(n_d - 1),
         * counts grown on the axis of largest spacing until the nodes in
         * the region number at least the grains plus 3 % spare (nodes where
         * no tried orientation fits are skipped).  Each node tries up to
         * LAT_TRIES random orientations (and jitters), each verified by the
         * overlap tests; the first that fits is kept. */
        enum { LAT_TRIES = 60 };
        double lo[3], hi[3], m = 0;
        for (long k = 0; k < ng; k++)
            m = fmax(m, cbrt(3 * gr[k].vol / (4 * M_PI)));
        if (reg->kind == SH_REGION_BOX) {
            memcpy(lo, reg->lo, sizeof lo);
            memcpy(hi, reg->hi, sizeof hi);
        } else {
            lo[0] = reg->centre[0] - reg->radius;
            hi[0] = reg->centre[0] + reg->radius;
            lo[1] = reg->centre[1] - reg->radius;
            hi[1] = reg->centre[1] + reg->radius;
            lo[2] = reg->centre[2];
            hi[2] = reg->centre[2] + reg->height;
        }
        double L[3], sp[3];
        int nn[3];
        for (int d = 0; d < 3; d++) {
            L[d] = hi[d] - lo[d] - 2 * m;
            if (L[d] < 0)
                L[d] = 0;
        }
        long need_nodes = ng + (long)ceil(0.03 * (double)ng);
        double a0 = cbrt(vreg / (double)(need_nodes > 0 ? need_nodes : 1));
        for (int d = 0; d < 3; d++)
            nn[d] = L[d] > 0 ? (int)floor(L[d] / a0) + 1 : 1;
        long nodes = 0;
        for (int it = 0; it < 100000; it++) {
            for (int d = 0; d < 3; d++)
                sp[d] = nn[d] > 1 ? L[d] / (nn[d] - 1) : 0;
            nodes = 0;
            for (int kz = 0; kz < nn[2]; kz++)
                for (int jy = 0; jy < nn[1]; jy++)
                    for (int ix = 0; ix < nn[0]; ix++) {
                        double x = lo[0] + m + ix * sp[0],
                               y = lo[1] + m + jy * sp[1];
                        if (reg->kind == SH_REGION_CYLINDER &&
                            hypot(x - reg->centre[0], y - reg->centre[1]) >
                                reg->radius - m)
                            continue;
                        nodes++;
                    }
            if (nodes >= need_nodes || nodes >= 100000000L)
                break;
            int dm = -1;
            for (int d = 0; d < 3; d++)
                if (L[d] > 0 && (dm < 0 || sp[d] > sp[dm] || nn[dm] == 1))
                    dm = d;
            if (dm < 0)
                break;
            nn[dm]++;
        }
        double amin = INFINITY;
        for (int d = 0; d < 3; d++)
            if (nn[d] > 1)
                amin = fmin(amin, sp[d]);
        if (!isfinite(amin))
            amin = 0;
        long k = 0, skipped = 0, cap_skip = 0;
        int last_why = 0;
        for (int kz = 0; kz < nn[2] && k < ng; kz++)
            for (int jy = 0; jy < nn[1] && k < ng; jy++)
                for (int ix = 0; ix < nn[0] && k < ng; ix++) {
                    double x0[3] = {lo[0] + m + ix * sp[0],
                                    lo[1] + m + jy * sp[1],
                                    lo[2] + m + kz * sp[2]};
                    if (reg->kind == SH_REGION_CYLINDER &&
                        hypot(x0[0] - reg->centre[0], x0[1] - reg->centre[1]) >
                            reg->radius - m)
                        continue;
                    b.shape = gr[k].shape;
                    b.pose.scale = gr[k].scale;
                    int ok = 0, who = -1, why = 0;
                    int idx3[3] = {ix, jy, kz}, face = 0;
                    for (int t = 0; t < LAT_TRIES && !ok; t++) {
                        if (why == 2)
                            face = 1;
                        for (int d = 0; d < 3; d++) {
                            b.pose.pos[d] = x0[d] + o->jitter * amin *
                                                        (2 * gsl_rng_uniform(rng) - 1);
                            /* a node on a face of the lattice whose grain
                             * has touched the region: after 10 tries, move
                             * it inwards, up to 0.45 spacings */
                            double f = t < 10 ? 0 : 0.45 * (t - 9) / (LAT_TRIES - 10);
                            if (face && idx3[d] == 0 && nn[d] > 1)
                                b.pose.pos[d] += f * sp[d];
                            if (face && idx3[d] == nn[d] - 1 && nn[d] > 1)
                                b.pose.pos[d] -= f * sp[d];
                        }
                        if (o->random_orientation)
                            random_quat(rng, b.pose.q);
                        else {
                            b.pose.q[0] = 1;
                            b.pose.q[1] = b.pose.q[2] = b.pose.q[3] = 0;
                        }
                        R.attempts++;
                        ok = try_place(&c, &b, reg, &who, &why);
                        if (!o->random_orientation && o->jitter == 0)
                            break;  /* every try would be the same */
                    }
                    if (!ok) {
                        if (skipped >= cap_skip) {
                            long ncap = cap_skip ? 2 * cap_skip : 256;
                            double *nsk = realloc(skip, sizeof(double) * 3 *
                                                            (size_t)ncap);
                            if (!nsk) {
                                rc = sh_status_set(st, SH_ENOMEM,
                                                   "out of memory");
                                goto done;
                            }
                            skip = nsk;
                            cap_skip = ncap;
                        }
                        memcpy(skip + 3 * skipped, x0, sizeof x0);
                        skipped++;
                        last_why = why;
                        continue;
                    }
                    if ((rc = commit(&c, &b, st)))
                        goto done;
                    R.placed++;
                    R.solids_volume += gr[k].vol;
                    k++;
                }
        /* second pass: the skipped nodes (holes in the lattice), with
         * LAT_TRIES2 tries each jittered by up to 0.3 spacings */
        enum { LAT_TRIES2 = 200 };
        for (long q = 0; q < skipped && k < ng; q++) {
            b.shape = gr[k].shape;
            b.pose.scale = gr[k].scale;
            int ok = 0, who = -1, why = 0;
            for (int t = 0; t < LAT_TRIES2 && !ok; t++) {
                for (int d = 0; d < 3; d++)
                    b.pose.pos[d] = skip[3 * q + d] + 0.3 * amin *
                                                          (2 * gsl_rng_uniform(rng) - 1);
                if (o->random_orientation)
                    random_quat(rng, b.pose.q);
                else {
                    b.pose.q[0] = 1;
                    b.pose.q[1] = b.pose.q[2] = b.pose.q[3] = 0;
                }
                R.attempts++;
                ok = try_place(&c, &b, reg, &who, &why);
            }
            if (!ok) {
                last_why = why;
                continue;
            }
            if ((rc = commit(&c, &b, st)))
                goto done;
            R.placed++;
            R.solids_volume += gr[k].vol;
            k++;
        }
        if (k < ng) {
            R.fraction = vreg > 0 ? R.solids_volume / vreg : 0;
            rc = sh_status_set(st, SH_ENOCONV,
                               "lattice: %ld nodes (spacing %g m, grain size "
                               "%g m), %ld where no orientation fits %s "
                               "(even jittered): "
                               "placed %ld of %ld grains, solid fraction %.4f",
                               nodes, amin,
                               2 * gr[0].scale * c.hull[gr[0].shape]->r_outer,
                               skipped,
                               last_why == 2 ? "in the region"
                               : last_why == 1 ? "beside its neighbours"
                                               : "between the walls",
                               R.placed, ng, R.fraction);
            goto done;
        }
        R.complete = 1;
    } else {
        /* random sequential addition, largest grains first */
        for (long k = 0; k < ng; k++) {
            b.shape = gr[k].shape;
            b.pose.scale = gr[k].scale;
            double rin = gr[k].scale * c.hull[gr[k].shape]->r_inner;
            long fails = 0;
            int ok = 0;
            while (!ok) {
                if (fails >= o->max_attempts) {
                    R.fraction = vreg > 0 ? R.solids_volume / vreg : 0;
                    rc = sh_status_set(st, SH_ENOCONV,
                                       "random sequential addition: no room "
                                       "for grain %ld after %ld attempts: "
                                       "placed %ld of %ld grains, solid "
                                       "fraction %.4f (target %.4f)",
                                       k, fails, R.placed, ng, R.fraction,
                                       o->target_fraction > 0
                                           ? o->target_fraction
                                           : (vreg > 0 ? 0 : 0));
                    goto done;
                }
                R.attempts++;
                fails++;
                if (reg->kind == SH_REGION_BOX) {
                    for (int d = 0; d < 3; d++) {
                        double a = reg->lo[d] + rin, bb = reg->hi[d] - rin;
                        if (bb < a)
                            a = bb = (reg->lo[d] + reg->hi[d]) / 2;
                        b.pose.pos[d] = a + (bb - a) * gsl_rng_uniform(rng);
                    }
                } else {
                    double rr = reg->radius - rin;
                    if (rr < 0)
                        rr = 0;
                    double u = sqrt(gsl_rng_uniform(rng)) * rr,
                           ang = 2 * M_PI * gsl_rng_uniform(rng);
                    b.pose.pos[0] = reg->centre[0] + u * cos(ang);
                    b.pose.pos[1] = reg->centre[1] + u * sin(ang);
                    double a = reg->centre[2] + rin,
                           bb = reg->centre[2] + reg->height - rin;
                    if (bb < a)
                        a = bb = reg->centre[2] + reg->height / 2;
                    b.pose.pos[2] = a + (bb - a) * gsl_rng_uniform(rng);
                }
                if (o->random_orientation)
                    random_quat(rng, b.pose.q);
                else {
                    b.pose.q[0] = 1;
                    b.pose.q[1] = b.pose.q[2] = b.pose.q[3] = 0;
                }
                int who, why;
                ok = try_place(&c, &b, reg, &who, &why);
            }
            if ((rc = commit(&c, &b, st)))
                goto done;
            R.placed++;
            R.solids_volume += gr[k].vol;
        }
        R.complete = 1;
    }
    (void)first_new;
    rc = SH_OK;
done:
    R.region_volume = vreg;
    R.fraction = vreg > 0 ? R.solids_volume / vreg : 0;
    R.exact_tests = c.exact_tests;
    R.exact_overlaps = c.exact_overlap;
    R.cheap_accepts = c.cheap_accept;
    R.cheap_rejects = c.cheap_reject;
    if (rep)
        *rep = R;
    pctx_free(&c);
    free(skip);
    free(need);
    free(gr);
    free(rsamp);
    gsl_rng_free(rng);
    if (rc == SH_OK)
        sh_status_clear(st);
    return rc;
}

int sh_scene_check_overlaps(const sh_scene *sc, double gap, sh_status *st)
{
    if (!sc)
        return sh_status_set(st, SH_EUSAGE, "NULL scene");
    if (sc->n_bodies == 0)
        return SH_OK;
    pctx c;
    memset(&c, 0, sizeof c);
    c.sc = (sh_scene *)sc;
    c.gap = gap;
    c.hull = calloc((size_t)sc->n_shapes + 1, sizeof *c.hull);
    c.ps = calloc((size_t)sc->n_shapes + 1, sizeof *c.ps);
    int *need = malloc(sizeof(int) * ((size_t)sc->n_shapes + 1));
    int rc = SH_OK;
    if (!c.hull || !c.ps || !need) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (int i = 0; i < sc->n_shapes; i++)
        need[i] = i;
    if ((rc = ensure_hulls(&c, need, sc->n_shapes, 0, 0, st)))
        goto done;
    double lo[3] = {INFINITY, INFINITY, INFINITY},
           hi[3] = {-INFINITY, -INFINITY, -INFINITY}, rmx = 0;
    for (int i = 0; i < sc->n_bodies; i++) {
        const sh_body *b = &sc->bodies[i];
        for (int d = 0; d < 3; d++) {
            lo[d] = fmin(lo[d], b->pose.pos[d]);
            hi[d] = fmax(hi[d], b->pose.pos[d]);
        }
        rmx = fmax(rmx, b->pose.scale * c.hull[b->shape]->r_outer);
    }
    c.rmax_world = rmx;
    if (grid_init(&c.g, lo, hi, 2 * rmx + gap, sc->n_bodies) < 0) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (int i = 0; i < sc->n_bodies; i++) {
        const sh_body *b = &sc->bodies[i];
        posed p;
        posed_set(&p, c.hull[b->shape], &b->pose);
        int why = 0, w = body_vs_walls(sc, &p, gap, &why);
        if (w) {
            rc = sh_status_set(st, SH_EINVAL, "body %d at (%g %g %g) %s wall "
                               "%d (%s)", i, b->pose.pos[0], b->pose.pos[1],
                               b->pose.pos[2], why ? "is outside" : "touches",
                               w - 1, sc->groups[sc->walls[w - 1].group].desc);
            goto done;
        }
        int o = check_neighbours(&c, &b->pose, b->shape, 0);
        if (o >= 0) {
            rc = sh_status_set(st, SH_EINVAL, "body %d at (%g %g %g) overlaps "
                               "body %d (or is closer than the overlap test "
                               "can resolve)", i, b->pose.pos[0],
                               b->pose.pos[1], b->pose.pos[2], o);
            goto done;
        }
        grid_add(&c.g, i, b->pose.pos);
        if (pctx_set_R(&c, i) < 0) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
    }
done:
    pctx_free(&c);
    free(need);
    if (rc == SH_OK)
        sh_status_clear(st);
    return rc;
}
