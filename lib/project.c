/* Closest point on an SH-body surface (shdda/contact.h, docs/CONTACT.md).
 *
 *  - nearest grid vertex: a k-d tree over the 65 x 65 body-frame vertices,
 *    pruned with floating-point-safe plane bounds, ties broken by the lowest
 *    index, so the answer is bit-identical to a brute-force scan;
 *  - SH_PROJ_NEWTON: Newton on f = |x - p|^2 / 2 with a positive-definiteness
 *    check (Gauss-Newton step otherwise), a metric trust region and a
 *    backtracking line search, on the chart where the iterate is far from the
 *    chart's poles;
 *  - SH_PROJ_FIRST / SH_PROJ_HUWALLNER: the paper's iterations (Eq. 43-52),
 *    chart 0, analytic derivatives;
 *  - global mode: branch and bound over parameter cells with rigorous lower
 *    bounds (Bernstein inequalities for the trigonometric polynomial
 *    x(theta, phi)), Newton from every cell whose centre beats the best.
 */
#define _GNU_SOURCE
#include <complex.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <omp.h>
#include "shdda/contact.h"
#include "proj_internal.h"

#define NG SH_PROJ_GRID
#define NV (NG * NG)
#define LEAF 8
#define POLE_SIN 0.3420201433256687   /* sin(20 deg): switch chart below */
#define POLE_T 0.3490658503988659     /* 20 deg */
#define GLOBAL_MAX_CELLS 400000
#define GLOBAL_MAX_LEVEL 40
/* blocks of BW x BW vertices for the nearest-vertex search and the basin
 * check (65 = 13 x 5) */
#define BW 5
#define NBL (NG / BW)
#define NBK (NBL * NBL)
#define BV (BW * BW)
#define HS_SAFETY 1.25      /* sampled cell radius x this */
#define R2S_SAFETY 1.5      /* sampled tangent-plane remainder x this */
#define NRANGE_MARGIN 0.1   /* margin of the remainder's normal range, x r2 */
#define SEED_MAX 64         /* basin check: seeds kept per query */
#define RUN_MAX 12          /* basin check: extra Newton runs per query */
#define TD 6                /* start patches: total degree of the Taylor patch */
#define NTAY ((TD + 1) * (TD + 2) / 2)
#define PATCH_BOX 1.5       /* patch valid for |dt| <= 1.5 ht0, |dp| <= 1.5 hp0 */
#define PATCH_MAXERR 1e-4   /* no patch where its sampled error exceeds this x size */
#define PATCH_NMAX 21       /* no patches above this degree: their error grows like
                               (N h)^7; with 1e-4 size as the limit, N = 21 left 15 %,
                               N = 25 54 % and N = 31 77 % of the vertices without one
                               (grain 20001), for a build 3-10x longer */


/* ---- small vector helpers ---------------------------------------------*/
static inline double dot(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static inline void cross(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}
static inline double norm(const double a[3]) { return sqrt(dot(a, a)); }
/* x if x > lo, else lo (also for NaN x, as fmax(x, lo)); inline where
 * fmax is a libm call (hot loops: 0.7 % of a query's instructions) */
static inline double pos_or(double x, double lo) { return x > lo ? x : lo; }
/* sin(t) < sin(20 deg) without the sine for canonical t in [0, pi] (the
 * Newton loop's per-iteration chart test: 1 % of a query's instructions) */
static inline int near_pole(double t)
{
    if (t < 0 || t > M_PI)
        return sin(t) < POLE_SIN;
    return t < POLE_T || t > M_PI - POLE_T;
}

/* ---- index --------------------------------------------------------------*/
typedef struct kd_node {
    double split;       /* split value (inner) */
    int axis;           /* 0..2 inner, -1 leaf */
    int lo, hi;         /* leaf: point range [lo, hi) in perm order;
                           inner: children node ids */
} kd_node;

typedef struct root_cell {
    double x[3], xt[3], xp[3];
    double n[3];        /* unit normal of the tangent plane (xt x xp) */
    double rad;         /* rigorous radius of the cell's surface patch about x */
    double r2;          /* rigorous second-order Taylor remainder bound */
} root_cell;

struct sh_proj_index {
    int N;
    double *v;          /* NV x 3 vertices, grid order */
    double *pv;         /* NV x 3 vertices in tree order */
    int *perm;          /* tree order -> grid index */
    kd_node *nodes;
    int nnodes;
    /* global mode */
    double Mnorm;       /* |(sup|x|, sup|y|, sup|z|)|, rigorous */
    root_cell *cells;   /* NV root cells, centred at the vertices */
    double size;        /* r_max of the shape (length scale) */
    double centroid[3];
    double *hcell;      /* NV sampled cell radii (x 1.25): heuristic basin check */
    double hmax;
    int radial;         /* 1 if x(theta, phi) = r u(theta, phi) about the
                           body origin (anm shapes): radial test is exact */
    /* blocks (BW x BW vertices), structure of arrays */
    double *bc;         /* 3 x NBK block centres: x[NBK], y[NBK], z[NBK] */
    double *brad;       /* NBK: max |x_k - c| over the block's vertices */
    double *bcov;       /* NBK: max |x_k - c| + hs_k: the block's patch */
    double *bv;         /* block b: bv[3 BV b ...]: BV x, BV y, BV z */
    int *bvid;          /* NV: grid index of the block-ordered vertices */
    double *bhs;        /* NV: hs of the block-ordered vertices */
    double *bcf;        /* NBK x BCF_N x BV, block order: what the basin
                           check's cell test reads, one row of BV per field
                           (BCF_*), so that the test runs as one vector pass
                           over a block */
    double *hs;         /* NV: sampled cell radius (x HS_SAFETY) */
    double *r2s;        /* NV: sampled |x(c + d) - x(c) - J d| bound over the
                           cell (x R2S_SAFETY) */
    double *nlo, *nhi;  /* NV: sampled range of n . (x(c + d) - x(c) - J d)
                           (the remainder's normal part; nhi ~ 0 where the
                           patch curves away from the normal), with margins */
    double *rts;        /* NV: sampled |tangential part of the remainder| */
    double *rlo, *rhi;  /* NV, radial shapes only: the surface radius |x| over
                           the cell (sampled range widened by half of it):
                           the radial inside test decides without an
                           evaluation when |p| is outside [rlo, rhi] */
    struct vstart {     /* NV: order-2 start data on the Newton chart */
        sh_surf_point sp;
        double t, ph;
        int chart;
        double terr;    /* sampled error bound of the start patch (length),
                           0 when the vertex has none */
    } *vs;
    double *tay;        /* NV x NTAY x 4: degree-TD Taylor patch of x about
                           each vertex's start (chart vs.chart, coordinates
                           (t - vs.t, ph - vs.ph)), monomials u^a v^b in the
                           order a = 0..TD, b = 0..TD-a; (x, y, z, 0) each */
};

struct sh_proj_ws {
    int N;
    sh_eval_ws *ev;
    /* global mode cell stack */
    size_t cap;
    struct gcell { double t, p, ht, hp; int level; } *stack;
    int *cand;          /* NV: range-query results */
    /* basin check scratch */
    double lbc[NBK];    /* |p - block centre| - bcov: the block's patch bound */
    double *lbv;        /* NV: cell lower bounds of this query */
    unsigned *mark;     /* NV: == stamp when lbv is valid (live cell) */
    unsigned stamp;
    int *live;          /* NV: live cells of this query */
    /* cells left by the basin check's sphere pass, for its full test in one
     * vector pass: their vertex and BCF_NF fields as rows of NV (SoA), grid
     * index, result */
    double *pk;
    int *sk;
    long long *sin;
    double *sbd;
};

sh_proj_ws *sh_proj_ws_alloc(int N)
{
    if (N < 0 || N > SH_NMAX)
        return NULL;
    sh_proj_ws *w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    w->N = N;
    w->ev = sh_eval_ws_alloc(N);
    w->cap = 4096;
    w->stack = malloc(w->cap * sizeof *w->stack);
    w->cand = malloc(NV * sizeof(int));
    w->lbv = malloc(NV * sizeof(double));
    w->mark = calloc(NV, sizeof(unsigned));
    w->live = malloc(NV * sizeof(int));
    w->pk = malloc((size_t)(3 + BCF_NF) * NV * sizeof(double));
    w->sk = malloc(NV * sizeof(int));
    w->sin = malloc(NV * sizeof(long long));
    w->sbd = malloc(NV * sizeof(double));
    if (!w->ev || !w->stack || !w->cand || !w->lbv || !w->mark || !w->live || !w->pk ||
        !w->sk || !w->sin || !w->sbd) {
        sh_proj_ws_free(w);
        return NULL;
    }
    return w;
}

void sh_proj_ws_free(sh_proj_ws *w)
{
    if (!w)
        return;
    sh_eval_ws_free(w->ev);
    free(w->stack);
    free(w->cand);
    free(w->lbv);
    free(w->mark);
    free(w->live);
    free(w->pk);
    free(w->sk);
    free(w->sin);
    free(w->sbd);
    free(w);
}

static const double *g_sort_v; /* only used during build (single thread) */
static int g_sort_axis;
static int cmp_axis(const void *a, const void *b)
{
    int i = *(const int *)a, j = *(const int *)b;
    double x = g_sort_v[3 * i + g_sort_axis], y = g_sort_v[3 * j + g_sort_axis];
    return x < y ? -1 : x > y ? 1 : (i - j);
}

static int kd_build(sh_proj_index *ix, int lo, int hi)
{
    int id = ix->nnodes++;
    kd_node *nd = &ix->nodes[id];
    if (hi - lo <= LEAF) {
        nd->axis = -1;
        nd->lo = lo;
        nd->hi = hi;
        return id;
    }
    double mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int k = lo; k < hi; k++)
        for (int c = 0; c < 3; c++) {
            double t = ix->v[3 * ix->perm[k] + c];
            mn[c] = fmin(mn[c], t);
            mx[c] = fmax(mx[c], t);
        }
    int ax = 0;
    for (int c = 1; c < 3; c++)
        if (mx[c] - mn[c] > mx[ax] - mn[ax])
            ax = c;
    g_sort_v = ix->v;
    g_sort_axis = ax;
    qsort(ix->perm + lo, hi - lo, sizeof(int), cmp_axis);
    int mid = (lo + hi) / 2;
    /* left: [lo, mid) all <= split, right: [mid, hi) all >= split */
    double split = ix->v[3 * ix->perm[mid] + ax];
    int l = kd_build(ix, lo, mid);
    int r = kd_build(ix, mid, hi);
    nd = &ix->nodes[id];
    nd->axis = ax;
    nd->split = split;
    nd->lo = l;
    nd->hi = r;
    return id;
}

/* Bernstein: x restricted to any theta- or phi-line is a trigonometric
 * polynomial of degree <= N with sup <= sup over the sphere, so each partial
 * derivative costs at most a factor N.  Sampling on a grid with spacings dt,
 * dp gives sup|x_c| <= S_c / (1 - N (dt + dp) / 2). */
static void global_sup(const sh_shape *s, sh_eval_ws *ev, double *Mnorm)
{
    int N = s->N, nt = 12 * N + 1, np = 24 * N;
    if (N < 1) {
        nt = 3;
        np = 4;
    }
    double dt = M_PI / (nt - 1), dp = 2 * M_PI / np, S[3] = {0, 0, 0};
    double th[8], ph[8];
    sh_surf_point sp[8];
    size_t total = (size_t)nt * np, i = 0;
    while (i < total) {
        int cnt = 0;
        for (; cnt < 8 && i + cnt < total; cnt++) {
            size_t q = i + cnt;
            th[cnt] = (double)(q / np) * dt;
            ph[cnt] = (double)(q % np) * dp;
        }
        sh_shape_eval_batch(s, 0, cnt, th, ph, 0, sp, ev);
        for (int l = 0; l < cnt; l++)
            for (int c = 0; c < 3; c++)
                S[c] = fmax(S[c], fabs(sp[l].x[c]));
        i += cnt;
    }
    double f = 1.0 - N * (dt + dp) / 2;
    *Mnorm = norm(S) / f * (1 + 1e-12);
}

/* Rigorous bound of |x(c + d) - x(c) - J d| for |d_theta| <= ht,
 * |d_phi| <= hp, from the second derivatives at c and the Bernstein bound
 * of the third ones. */
static double taylor_r2(const sh_surf_point *sp, double ht, double hp, int N,
                        double Mnorm)
{
    double H = ht + hp, n2 = (double)N * N;
    double d2 = norm(sp->xtt) * ht * ht + 2 * norm(sp->xtp) * ht * hp +
                norm(sp->xpp) * hp * hp;
    double a = 0.5 * (d2 + n2 * N * Mnorm * H * H * H);
    double b = 0.5 * n2 * Mnorm * H * H;
    return fmin(a, b) * (1 + 1e-12);
}

static inline double vtheta(int i) { return (i + 0.5) * M_PI / NG; }
static inline double vphi(int j) { return 2.0 * M_PI * j / NG; }

/* Sampled per-cell data (5 x 5 samples over each root cell, corners
 * included): the cell radius hs about the vertex and the remainder r2s of
 * the tangent-plane approximation x(c) + J d, both with safety factors (the
 * basin check, docs/CONTACT.md); the order-2 start data of every vertex on
 * the chart Newton uses there; the blocks.  ix->v, ix->cells filled. */
/* ---- start patches -------------------------------------------------------
 * x(t, ph) on the torus [0, 2 pi)^2 (extended by x(t, ph) = x(2 pi - t,
 * ph + pi) for t > pi, which is how every term P_n^m(cos t) e^{i m ph}
 * continues) is a trigonometric polynomial of degree <= N in each variable,
 * so M = 2N + 2 samples per variable give its Fourier coefficients exactly
 * (to rounding), and from them every derivative at any point: the Taylor
 * coefficients of a patch about each vertex's start.  Newton runs its first
 * steps on the patch (~0.85k instead of ~5.5k instructions per evaluation at
 * N = 15) and finishes on the exact surface. */
typedef double v4d __attribute__((vector_size(32)));

static void patch_eval(const double *T, double u, double v, sh_surf_point *o)
{
    double pu[TD + 1], pv[TD + 1];
    pu[0] = pv[0] = 1;
    for (int i = 1; i <= TD; i++) {
        pu[i] = pu[i - 1] * u;
        pv[i] = pv[i - 1] * v;
    }
    const v4d z = {0, 0, 0, 0};
    v4d x = z, xt = z, xp = z, xtt = z, xtp = z, xpp = z;
    int q = 0;
    for (int a = 0; a <= TD; a++) {
        /* S = sum_b T_ab v^b and its first two v-derivatives */
        v4d S = z, S1 = z, S2 = z;
        for (int b = 0; a + b <= TD; b++, q++) {
            v4d c;
            __builtin_memcpy(&c, T + 4 * q, sizeof c);
            S += c * pv[b];
            if (b >= 1)
                S1 += c * (b * pv[b - 1]);
            if (b >= 2)
                S2 += c * (b * (b - 1) * pv[b - 2]);
        }
        x += S * pu[a];
        xp += S1 * pu[a];
        xpp += S2 * pu[a];
        if (a >= 1) {
            xt += S * (a * pu[a - 1]);
            xtp += S1 * (a * pu[a - 1]);
        }
        if (a >= 2)
            xtt += S * (a * (a - 1) * pu[a - 2]);
    }
    for (int c = 0; c < 3; c++) {
        o->x[c] = x[c];
        o->xt[c] = xt[c];
        o->xp[c] = xp[c];
        o->xtt[c] = xtt[c];
        o->xtp[c] = xtp[c];
        o->xpp[c] = xpp[c];
    }
}

/* Fourier coefficients of chart c on the M x M torus grid: F[(k M + m) 3 + c]
 * (frequencies k, m taken mod M into [-M/2, M/2); the Nyquist ones are 0). */
static int torus_dft(const sh_shape *s, int chart, int M, double complex *F,
                     sh_eval_ws *ev)
{
    double complex *Q = malloc((size_t)M * M * 3 * sizeof *Q), *w = malloc(M * sizeof *w);
    double *S = malloc((size_t)M * M * 3 * sizeof *S);
    if (!Q || !w || !S) {
        free(Q);
        free(w);
        free(S);
        return -1;
    }
    for (int j = 0; j < M; j++)
        w[j] = cexp(-2 * M_PI * I * j / M);
    for (int a = 0; a < M; a++)
        for (int b = 0; b < M; b++) {
            double t = 2 * M_PI * a / M, ph = 2 * M_PI * b / M;
            if (t > M_PI) {
                t = 2 * M_PI - t;
                ph += M_PI;
            }
            sh_surf_point sp;
            sh_shape_eval(s, chart, t, ph, 0, &sp, ev);
            memcpy(S + 3 * ((size_t)a * M + b), sp.x, 3 * sizeof(double));
        }
    for (int a = 0; a < M; a++)             /* over ph: Q[a][m] */
        for (int m = 0; m < M; m++)
            for (int c = 0; c < 3; c++) {
                double complex acc = 0;
                for (int b = 0; b < M; b++)
                    acc += S[3 * ((size_t)a * M + b) + c] * w[(size_t)m * b % M];
                Q[3 * ((size_t)a * M + m) + c] = acc;
            }
    for (int k = 0; k < M; k++)             /* over t */
        for (int m = 0; m < M; m++)
            for (int c = 0; c < 3; c++) {
                double complex acc = 0;
                if (k != M / 2 && m != M / 2)
                    for (int a = 0; a < M; a++)
                        acc += Q[3 * ((size_t)a * M + m) + c] * w[(size_t)k * a % M];
                F[3 * ((size_t)k * M + m) + c] = acc / ((double)M * M);
            }
    free(Q);
    free(w);
    free(S);
    return 0;
}

/* Taylor coefficients T (NTAY x 4) about (t0, p0) from F; G (scratch,
 * (TD + 1) x M x 3 complex as re/im pairs) holds sum_k F_km (i k)^a
 * e^{i k t0}, reused while t0 repeats (*gt0).  Real arithmetic: C's
 * complex product goes through __muldc3 (NaN rules), 4x slower here. */
static void patch_coefs(const double *Fre, const double *Fim, int M, double t0,
                        double p0, double *G, double *gt0, double *T)
{
    const int L = M * 3;    /* one plane row: (m, c) */
    if (*gt0 != t0) {
        for (int i = 0; i < 2 * (TD + 1) * L; i++)
            G[i] = 0;
        for (int k = 0; k < M; k++) {
            int kk = k < M / 2 ? k : k - M;
            double er = cos(kk * t0), ei = sin(kk * t0);
            for (int a = 0; a <= TD; a++) {
                /* times e^{i k t0} (i k)^a; G_a: L re, then L im */
                double *restrict gr = G + 2 * (size_t)a * L, *restrict gi = gr + L;
                const double *fr = Fre + (size_t)k * L, *fi = Fim + (size_t)k * L;
#pragma omp simd
                for (int j = 0; j < L; j++) {
                    gr[j] += fr[j] * er - fi[j] * ei;
                    gi[j] += fr[j] * ei + fi[j] * er;
                }
                double nr = -ei * kk, ni = er * kk;     /* times i k */
                er = nr;
                ei = ni;
            }
        }
        *gt0 = t0;
    }
    double fact[TD + 1];
    fact[0] = 1;
    for (int i = 1; i <= TD; i++)
        fact[i] = fact[i - 1] * i;
    double Er[(TD + 1) * 2 * (SH_NMAX + 1)], Ei[(TD + 1) * 2 * (SH_NMAX + 1)];
    for (int m = 0; m < M; m++) {
        int mm = m < M / 2 ? m : m - M;
        double er = cos(mm * p0), ei = sin(mm * p0);
        for (int b = 0; b <= TD; b++) {
            Er[b * M + m] = er;
            Ei[b * M + m] = ei;
            double nr = -ei * mm, ni = er * mm;
            er = nr;
            ei = ni;
        }
    }
    int q = 0;
    for (int a = 0; a <= TD; a++)
        for (int b = 0; a + b <= TD; b++, q++) {
            double acc[3] = {0, 0, 0};
            const double *gr = G + 2 * (size_t)a * L, *gi = gr + L;
            for (int m = 0; m < M; m++)
                for (int c = 0; c < 3; c++)
                    acc[c] += gr[3 * m + c] * Er[b * M + m] - gi[3 * m + c] * Ei[b * M + m];
            for (int c = 0; c < 3; c++)
                T[4 * q + c] = acc[c] / (fact[a] * fact[b]);
            T[4 * q + 3] = 0;
        }
}

/* Patches of every vertex's start and their sampled errors: the patch
 * against the exact surface at the corners and edge midpoints of the
 * validity box (a Taylor remainder grows outwards), x 2. */
static int build_patches(const sh_shape *s, sh_proj_index *ix, sh_eval_ws *ev)
{
    if (s->N > PATCH_NMAX) {
        for (int k = 0; k < NV; k++)
            ix->vs[k].terr = 0;
        return 0;
    }
    const int M = 2 * s->N + 2;
    double complex *F[2] = {malloc((size_t)M * M * 3 * sizeof(double complex)),
                            malloc((size_t)M * M * 3 * sizeof(double complex))};
    double *G = malloc((size_t)2 * (TD + 1) * M * 3 * sizeof *G);
    double *Fp = malloc((size_t)4 * M * M * 3 * sizeof *Fp);   /* re, im planes per chart */
    int rc = -1;
    if (!F[0] || !F[1] || !G || !Fp || torus_dft(s, 0, M, F[0], ev) ||
        torus_dft(s, 1, M, F[1], ev))
        goto out;
    for (int c = 0; c < 2; c++)
        for (size_t i = 0; i < (size_t)M * M * 3; i++) {
            Fp[(2 * c) * (size_t)M * M * 3 + i] = creal(F[c][i]);
            Fp[(2 * c + 1) * (size_t)M * M * 3 + i] = cimag(F[c][i]);
        }
    const double bt = PATCH_BOX * 0.5 * M_PI / NG, bp = PATCH_BOX * M_PI / NG;
    static const double pts[8][2] = {{-1, -1}, {-1, 1}, {1, -1}, {1, 1},
                                     {-1, 0}, {1, 0}, {0, -1}, {0, 1}};
    double gt0 = NAN;   /* the chart-0 row t whose sums G holds (NaN: none) */
    for (int k = 0; k < NV; k++) {
        struct vstart *v = &ix->vs[k];
        double *T = ix->tay + (size_t)k * NTAY * 4;
        const size_t pl = (size_t)M * M * 3;
        if (v->chart) {     /* chart-1 starts each have their own t */
            double none = NAN;
            patch_coefs(Fp + 2 * pl, Fp + 3 * pl, M, v->t, v->ph, G, &none, T);
            gt0 = NAN;
        } else {            /* chart-0 starts share t along a grid row */
            patch_coefs(Fp, Fp + pl, M, v->t, v->ph, G, &gt0, T);
        }
        double e = 0, th[8], ph[8];
        sh_surf_point ex[8];
        for (int q = 0; q < 8; q++) {
            th[q] = v->t + pts[q][0] * bt;
            ph[q] = v->ph + pts[q][1] * bp;
        }
        sh_shape_eval_batch(s, v->chart, 8, th, ph, 0, ex, ev);
        for (int q = 0; q < 8; q++) {
            sh_surf_point a;
            patch_eval(T, pts[q][0] * bt, pts[q][1] * bp, &a);
            double d[3] = {a.x[0] - ex[q].x[0], a.x[1] - ex[q].x[1], a.x[2] - ex[q].x[2]};
            e = fmax(e, norm(d));
        }
        v->terr = 2 * e + 1e-13 * ix->size;
        if (!(v->terr <= PATCH_MAXERR * ix->size))
            v->terr = 0;
    }
    rc = 0;
out:
    free(F[0]);
    free(F[1]);
    free(G);
    free(Fp);
    return rc;
}

static int build_sampled(const sh_shape *s, sh_proj_index *ix, sh_eval_ws *ev)
{
    const double ht = 0.5 * M_PI / NG, hp = M_PI / NG;
    enum { NS = 5, NSS = NS * NS };
    double th[NSS], ph[NSS];
    sh_surf_point sp[NSS];
    for (int k = 0; k < NV; k++) {
        const root_cell *rc = &ix->cells[k];
        double tc = vtheta(k / NG), pc = vphi(k % NG), h = 0, e = 0, lo = 0, hi = 0, et = 0;
        double rmin = INFINITY, rmax = 0;
        for (int a = 0; a < NS; a++)
            for (int b = 0; b < NS; b++) {
                th[a * NS + b] = tc + ht * (2.0 * a / (NS - 1) - 1);
                ph[a * NS + b] = pc + hp * (2.0 * b / (NS - 1) - 1);
            }
        sh_shape_eval_batch(s, 0, NSS, th, ph, 0, sp, ev);
        for (int q = 0; q < NSS; q++) {
            double dt = th[q] - tc, dp = ph[q] - pc, d[3], l[3];
            for (int c = 0; c < 3; c++) {
                d[c] = sp[q].x[c] - rc->x[c];
                l[c] = d[c] - rc->xt[c] * dt - rc->xp[c] * dp;
            }
            h = fmax(h, norm(d));
            e = fmax(e, norm(l));
            double ln = dot(l, rc->n), lt[3] = {l[0] - ln * rc->n[0], l[1] - ln * rc->n[1],
                                                l[2] - ln * rc->n[2]};
            lo = fmin(lo, ln);
            hi = fmax(hi, ln);
            et = fmax(et, norm(lt));
            rmin = fmin(rmin, norm(sp[q].x));
            rmax = fmax(rmax, norm(sp[q].x));
        }
        /* the 5 x 5 samples include the cell's edges and corners; an
         * extremum between samples exceeds them by ~1/16 of the sampled
         * range for a quadratic patch: half the range as margin (measured
         * on the nine shipped grains at 25 x 25 points per cell: at most
         * 0.042 of the range, 6.6e-4 size; test_radial_signs) */
        ix->rlo[k] = ix->radial ? rmin - 0.5 * (rmax - rmin) - 1e-12 * ix->size : INFINITY;
        ix->rhi[k] = ix->radial ? rmax + 0.5 * (rmax - rmin) + 1e-12 * ix->size : 0;
        ix->hs[k] = HS_SAFETY * h + 1e-13 * ix->size;
        ix->r2s[k] = R2S_SAFETY * e + 1e-13 * ix->size;
        /* the one-sided range: safety factor and, for the extremum between
         * samples (~e / 16 for a quadratic patch sampled at h / 2), a margin
         * of NRANGE_MARGIN x the remainder */
        ix->nlo[k] = R2S_SAFETY * lo - NRANGE_MARGIN * e - 1e-13 * ix->size;
        ix->nhi[k] = R2S_SAFETY * hi + NRANGE_MARGIN * e + 1e-13 * ix->size;
        ix->rts[k] = R2S_SAFETY * et + 1e-13 * ix->size;
        ix->hcell[k] = ix->hs[k];
    }
    ix->hmax = 0;
    for (int k = 0; k < NV; k++)
        ix->hmax = fmax(ix->hmax, ix->hcell[k]);
    /* start data */
    for (int k = 0; k < NV; k++) {
        struct vstart *v = &ix->vs[k];
        double t = vtheta(k / NG), p = vphi(k % NG);
        v->chart = 0;
        if (sin(t) < POLE_SIN) {
            sh_chart_map(0, t, p, &v->t, &v->ph);
            v->chart = 1;
        } else {
            v->t = t;
            v->ph = p;
        }
        sh_shape_eval(s, v->chart, v->t, v->ph, 2, &v->sp, ev);
    }
    if (build_patches(s, ix, ev))
        return -1;
    /* blocks */
    for (int bi = 0; bi < NBL; bi++)
        for (int bj = 0; bj < NBL; bj++) {
            int b = bi * NBL + bj, q = 0;
            double c[3] = {0, 0, 0};
            for (int a = 0; a < BW; a++)
                for (int e = 0; e < BW; e++, q++) {
                    int k = (bi * BW + a) * NG + bj * BW + e;
                    ix->bvid[b * BV + q] = k;
                    ix->bhs[b * BV + q] = ix->hs[k];
                    double *cf = ix->bcf + (size_t)b * BCF_NF * BV + q;
                    const double *u = ix->cells[k].xt, *v = ix->cells[k].xp;
                    for (int d = 0; d < 3; d++) {
                        cf[(BCF_N + d) * BV] = ix->cells[k].n[d];
                        cf[(BCF_XT + d) * BV] = u[d];
                        cf[(BCF_XP + d) * BV] = v[d];
                    }
                    double E = dot(u, u), F = dot(u, v), G = dot(v, v), det = E * G - F * F;
                    cf[BCF_NLO * BV] = ix->nlo[k];
                    cf[BCF_NHI * BV] = ix->nhi[k];
                    cf[BCF_RTS * BV] = ix->rts[k];
                    cf[BCF_R2S * BV] = ix->r2s[k];
                    cf[BCF_E * BV] = E;
                    cf[BCF_F * BV] = F;
                    cf[BCF_G * BV] = G;
                    cf[BCF_IE * BV] = E > 0 ? 1 / E : 0;
                    cf[BCF_IG * BV] = G > 0 ? 1 / G : 0;
                    cf[BCF_IDET * BV] = det > 1e-12 * E * G ? 1 / det : NAN;
                    for (int d = 0; d < 3; d++) {
                        ix->bv[3 * BV * b + d * BV + q] = ix->v[3 * k + d];
                        c[d] += ix->v[3 * k + d] / BV;
                    }
                }
            double rad = 0, cov = 0;
            for (q = 0; q < BV; q++) {
                int k = ix->bvid[b * BV + q];
                double d[3] = {ix->v[3 * k] - c[0], ix->v[3 * k + 1] - c[1],
                               ix->v[3 * k + 2] - c[2]};
                rad = fmax(rad, norm(d));
                cov = fmax(cov, norm(d) + ix->hs[k]);
            }
            for (int d = 0; d < 3; d++)
                ix->bc[d * NBK + b] = c[d];
            ix->brad[b] = rad * (1 + 1e-13) + 1e-300;
            ix->bcov[b] = cov * (1 + 1e-13);
        }
    return 0;
}

sh_proj_index *sh_proj_index_alloc(const sh_shape *s, sh_status *st)
{
    if (!s || !s->prepared) {
        sh_status_set(st, SH_EUSAGE, "shape is not prepared");
        return NULL;
    }
    sh_proj_index *ix = calloc(1, sizeof *ix);
    sh_eval_ws *ev = sh_eval_ws_alloc(s->N);
    if (!ix || !ev)
        goto nomem;
    ix->N = s->N;
    ix->v = malloc(3 * NV * sizeof(double));
    ix->pv = malloc(3 * NV * sizeof(double));
    ix->perm = malloc(NV * sizeof(int));
    ix->nodes = malloc(2 * (NV / LEAF + 2) * 2 * sizeof(kd_node));
    ix->cells = malloc(NV * sizeof(root_cell));
    ix->hcell = malloc(NV * sizeof(double));
    ix->bc = malloc(3 * NBK * sizeof(double));
    ix->brad = malloc(NBK * sizeof(double));
    ix->bcov = malloc(NBK * sizeof(double));
    ix->bv = malloc(3 * NV * sizeof(double));
    ix->bvid = malloc(NV * sizeof(int));
    ix->hs = malloc(NV * sizeof(double));
    ix->r2s = malloc(NV * sizeof(double));
    ix->bhs = malloc(NV * sizeof(double));
    ix->nlo = malloc(NV * sizeof(double));
    ix->nhi = malloc(NV * sizeof(double));
    ix->rts = malloc(NV * sizeof(double));
    ix->rlo = malloc(NV * sizeof(double));
    ix->rhi = malloc(NV * sizeof(double));
    ix->vs = malloc(NV * sizeof *ix->vs);
    ix->tay = malloc((size_t)NV * NTAY * 4 * sizeof(double));
    ix->bcf = malloc((size_t)NBK * BCF_NF * BV * sizeof(double));
    if (!ix->hcell || !ix->v || !ix->pv || !ix->perm || !ix->nodes || !ix->cells ||
        !ix->bc || !ix->brad || !ix->bcov || !ix->bv || !ix->bvid || !ix->hs ||
        !ix->r2s || !ix->bhs || !ix->nlo || !ix->nhi || !ix->rts || !ix->vs || !ix->tay || !ix->bcf ||
        !ix->rlo || !ix->rhi)
        goto nomem;
    global_sup(s, ev, &ix->Mnorm);
    const double ht = 0.5 * M_PI / NG, hp = M_PI / NG;
    double th[8], ph[8];
    sh_surf_point sp[8];
    int radial = 1;
    for (int i = 0; i < NV;) {
        int cnt = 0;
        for (; cnt < 8 && i + cnt < NV; cnt++) {
            th[cnt] = vtheta((i + cnt) / NG);
            ph[cnt] = vphi((i + cnt) % NG);
        }
        sh_shape_eval_batch(s, 0, cnt, th, ph, 2, sp, ev);
        for (int l = 0; l < cnt; l++) {
            root_cell *rc = &ix->cells[i + l];
            memcpy(rc->x, sp[l].x, sizeof rc->x);
            memcpy(rc->xt, sp[l].xt, sizeof rc->xt);
            memcpy(rc->xp, sp[l].xp, sizeof rc->xp);
            sh_surf_normal(&sp[l], rc->n);
            rc->r2 = taylor_r2(&sp[l], ht, hp, s->N, ix->Mnorm);
            rc->rad = (norm(sp[l].xt) * ht + norm(sp[l].xp) * hp + rc->r2) *
                      (1 + 1e-12);
            memcpy(ix->v + 3 * (i + l), sp[l].x, 3 * sizeof(double));
            double u[3] = {sin(th[l]) * cos(ph[l]), sin(th[l]) * sin(ph[l]),
                           cos(th[l])}, c[3];
            cross(sp[l].x, u, c);
            if (norm(c) > 1e-10 * norm(sp[l].x) || dot(sp[l].x, u) <= 0)
                radial = 0;
        }
        i += cnt;
    }
    ix->radial = radial;
    ix->size = s->mass.r_max > 0 ? s->mass.r_max : 1.0;
    if (build_sampled(s, ix, ev))
        goto nomem;
    memcpy(ix->centroid, s->mass.centroid, sizeof ix->centroid);
    for (int k = 0; k < NV; k++)
        ix->perm[k] = k;
    ix->nnodes = 0;
    kd_build(ix, 0, NV);
    for (int k = 0; k < NV; k++)
        memcpy(ix->pv + 3 * k, ix->v + 3 * ix->perm[k], 3 * sizeof(double));
    sh_eval_ws_free(ev);
    return ix;
nomem:
    sh_eval_ws_free(ev);
    sh_proj_index_free(ix);
    sh_status_set(st, SH_ENOMEM, "out of memory for the projection index");
    return NULL;
}

void sh_proj_index_free(sh_proj_index *ix)
{
    if (!ix)
        return;
    free(ix->v);
    free(ix->pv);
    free(ix->perm);
    free(ix->nodes);
    free(ix->cells);
    free(ix->hcell);
    free(ix->bc);
    free(ix->brad);
    free(ix->bcov);
    free(ix->bv);
    free(ix->bvid);
    free(ix->hs);
    free(ix->r2s);
    free(ix->bhs);
    free(ix->nlo);
    free(ix->nhi);
    free(ix->rts);
    free(ix->rlo);
    free(ix->rhi);
    free(ix->vs);
    free(ix->tay);
    free(ix->bcf);
    free(ix);
}

const double *sh_proj_vertex(const sh_proj_index *ix, int v)
{
    return ix->v + 3 * v;
}

/* Nearest vertex through the blocks.  d2 is computed from the same doubles
 * with the same expression as a brute-force scan; a block is skipped only
 * when its sphere bound |p - c| - rad exceeds the best distance by a margin
 * far above the rounding of the bound (1e-12 relative), so ties are visited
 * and broken by the lowest grid index: the answer is bit-identical to the
 * scan.  lbc[NBK] receives |p - c_b| - bcov_b for every block (the basin
 * check's block bound). */
static inline void block_scan(const sh_proj_index *ix, int b, const double p[3],
                              double *bd, int *best)
{
    const double *x = ix->bv + 3 * BV * b, *y = x + BV, *z = y + BV;
    const int *id = ix->bvid + BV * b;
    double d2[BV], mn = INFINITY;
#pragma omp simd reduction(min : mn)
    for (int q = 0; q < BV; q++) {
        double dx = x[q] - p[0], dy = y[q] - p[1], dz = z[q] - p[2];
        d2[q] = dx * dx + dy * dy + dz * dz;
        mn = d2[q] < mn ? d2[q] : mn;
    }
    /* no vertex closer than (or as close as) the best: nothing to update */
    if (mn > *bd)
        return;
    for (int q = 0; q < BV; q++)
        if (d2[q] < *bd || (d2[q] == *bd && id[q] < *best)) {
            *bd = d2[q];
            *best = id[q];
        }
}

static int nearest_blocks(const sh_proj_index *ix, const double p[3],
                          double *lbc, double *d2out)
{
    const double *cx = ix->bc, *cy = cx + NBK, *cz = cy + NBK, *br = ix->brad,
                 *bc = ix->bcov;
    double lb[NBK];     /* sphere bound less its slack */
#pragma omp simd
    for (int b = 0; b < NBK; b++) {
        double dx = cx[b] - p[0], dy = cy[b] - p[1], dz = cz[b] - p[2];
        double d = sqrt(dx * dx + dy * dy + dz * dz);
        lb[b] = (d - br[b]) - 1e-12 * (d + br[b]);
        lbc[b] = d - bc[b];
    }
    /* the block with the lowest bound first (any of equal bounds: the
     * answer does not depend on the order, only the work does) */
    double fl = INFINITY;
#pragma omp simd reduction(min : fl)
    for (int b = 0; b < NBK; b++)
        fl = lb[b] < fl ? lb[b] : fl;
    int first = 0;
    while (first < NBK - 1 && !(lb[first] == fl))
        first++;
    double bd = INFINITY;
    int best = -1;
    block_scan(ix, first, p, &bd, &best);
    double sb = sqrt(bd);
    lb[first] = INFINITY;
    for (int b = 0; b < NBK; b++) {
        if (lb[b] > sb)
            continue;
        block_scan(ix, b, p, &bd, &best);
        sb = sqrt(bd);
    }
    if (d2out)
        *d2out = bd;
    return best;
}

int sh_proj_nearest_vertex(const sh_proj_index *ix, const double p[3],
                           double *d2out)
{
    double lbc[NBK];
    return nearest_blocks(ix, p, lbc, d2out);
}

/* All vertices with squared distance < r2 (grid indices into out). */
static int kd_range(const sh_proj_index *ix, const double p[3], double r2, int *out)
{
    int stack[64], sp = 0, n = 0;
    stack[sp++] = 0;
    while (sp) {
        const kd_node *nd = &ix->nodes[stack[--sp]];
        if (nd->axis < 0) {
            for (int k = nd->lo; k < nd->hi; k++) {
                const double *q = ix->pv + 3 * k;
                double dx = q[0] - p[0], dy = q[1] - p[1], dz = q[2] - p[2];
                if (dx * dx + dy * dy + dz * dz < r2)
                    out[n++] = ix->perm[k];
            }
            continue;
        }
        double diff = p[nd->axis] - nd->split;
        if (diff <= 0 || diff * diff < r2)
            stack[sp++] = nd->lo;
        if (diff >= 0 || diff * diff < r2)
            stack[sp++] = nd->hi;
    }
    return n;
}

/* ---- options -------------------------------------------------------------*/
void sh_proj_opts_default(sh_proj_opts *o)
{
    memset(o, 0, sizeof *o);
    o->method = SH_PROJ_NEWTON;
    o->tol = 1e-12;
    o->max_iter = 30;
    o->global = 0;
    o->stop_rule = SH_PROJ_STOP_INCREMENT;
    o->start = SH_PROJ_START_INDEX;
    o->sign_check = 1;
    o->multi_start = 0;
    o->basin_check = 1;
    o->start_patch = 1;
}

void sh_proj_opts_paper(sh_proj_opts *o, int method)
{
    sh_proj_opts_default(o);
    o->method = method;
    o->tol = 1e-5;
    o->max_iter = 50;
    o->start = SH_PROJ_START_SCAN;
    o->sign_check = 0;
    o->multi_start = 0;
    o->basin_check = 0;
    o->start_patch = 0;
}

/* ---- helpers ---------------------------------------------------------------*/
static inline void canon(double *t, double *p)
{
    if (*t < 0) {
        *t = -*t;
        *p += M_PI;
    } else if (*t > M_PI) {
        *t = 2 * M_PI - *t;
        *p += M_PI;
    }
    if (*p < 0 || *p >= 2 * M_PI) {
        *p = fmod(*p, 2 * M_PI);
        if (*p < 0)
            *p += 2 * M_PI;
        if (*p >= 2 * M_PI)
            *p = 0;
    }
}

/* Fill foot, normal, dist (unsigned), grad_norm from an evaluated point. */
static void finish(const sh_surf_point *sp, const double p[3], sh_proj_result *r)
{
    double d[3] = {p[0] - sp->x[0], p[1] - sp->x[1], p[2] - sp->x[2]}, n[3];
    memcpy(r->foot, sp->x, sizeof r->foot);
    sh_surf_normal(sp, n);
    memcpy(r->normal, n, sizeof r->normal);
    double dn = dot(d, n), t[3];
    for (int c = 0; c < 3; c++)
        t[c] = d[c] - dn * n[c];
    r->grad_norm = norm(t);
    double dd = norm(d);
    r->dist = dn < 0 ? -dd : dd;
}

/* Normal and certificate when the foot sits at a chart pole: use the
 * other chart. */
static void finish_chart(const sh_shape *s, const double p[3], int chart,
                         double t, double ph, sh_surf_point *sp,
                         sh_proj_result *r, sh_eval_ws *ev)
{
    double n[3];
    if (sh_surf_normal(sp, n) <= 1e-8 * (norm(sp->xt) + 1e-300) * norm(sp->xt)) {
        double t2, p2;
        sh_chart_map(chart, t, ph, &t2, &p2);
        sh_shape_eval(s, !chart, t2, p2, 1, sp, ev);
    }
    finish(sp, p, r);
}

/* ---- Newton ----------------------------------------------------------------*/
/* Trust-region step: minimise g.d + d.H.d/2 subject to |J d| <= trust, with
 * A = J^T J = [[E,F],[F,G]].  In orthonormal tangent coordinates (A = L L^T)
 * the 2 x 2 subproblem is solved exactly via the eigenvalues of
 * L^-1 H L^-T (secular equation by Newton on 1/|s|; hard case by the
 * eigenvector).  Returns 1 if the unconstrained Newton step was taken (H
 * positive definite, step inside); *pred is the model decrease. */
static int tr_step(double E, double F, double G, double H00, double H01,
                   double H11, double g0, double g1, double trust, double *d0,
                   double *d1, double *pred)
{
    /* the common case first: H positive definite and its Newton step inside
     * the trust region, from the 2 x 2 solve (one division; the
     * eigen-decomposition below is a chain of eight divisions and square
     * roots, measured ~7 % of a query's time) */
    double det = H00 * H11 - H01 * H01;
    if (H00 > 0 && det > 0) {
        double id = 1 / det, n0 = -(H11 * g0 - H01 * g1) * id, n1 = -(H00 * g1 - H01 * g0) * id;
        if (E * n0 * n0 + 2 * F * n0 * n1 + G * n1 * n1 <= trust * trust) {
            *d0 = n0;
            *d1 = n1;
            *pred = -0.5 * (g0 * n0 + g1 * n1);
            return 1;
        }
    }
    double l00 = sqrt(E), l10 = F / l00, l11 = sqrt(pos_or(G - l10 * l10, 1e-300));
    /* Li = L^-1 */
    double i00 = 1 / l00, i10 = -l10 / (l00 * l11), i11 = 1 / l11;
    /* gh = Li g */
    double a0 = i00 * g0, a1 = i10 * g0 + i11 * g1;
    /* Hh = Li H Li^T */
    double t00 = i00 * H00, t01 = i00 * H01;              /* Li H, row 0 */
    double t10 = i10 * H00 + i11 * H01, t11 = i10 * H01 + i11 * H11;
    double h00 = t00 * i00, h01 = t00 * i10 + t01 * i11, h11 = t10 * i10 + t11 * i11;
    /* eigen-decomposition of [[h00,h01],[h01,h11]] */
    double tr = 0.5 * (h00 + h11), df = 0.5 * (h00 - h11);
    /* sqrt of the sum, not hypot (4 % of a query's time; the terms are far
     * from overflow, and an underflow to 0 takes the rad == 0 branch) */
    double rad = sqrt(df * df + h01 * h01), lam1 = tr - rad, lam2 = tr + rad;   /* lam1 <= lam2 */
    double c, sn;   /* eigenvector of lam1: (c, sn) */
    if (rad == 0) {
        c = 1;
        sn = 0;
    } else {
        /* lam2's vector (cos a, sin a), 2a = atan2(h01, df), by the
         * half-angle formulas on the larger of the two (no cancellation;
         * atan2, sin and cos were 3 % of a query's instructions) */
        double c2 = df / rad, s2 = h01 / rad, ca, sa;
        if (c2 >= 0) {
            ca = sqrt(0.5 * (1 + c2));
            sa = s2 / (2 * ca);
        } else {
            sa = copysign(sqrt(0.5 * (1 - c2)), s2);
            ca = s2 / (2 * sa);
        }
        c = -sa;
        sn = ca;
    }
    /* gamma in eigenbasis: q1 = (c, sn) for lam1, q2 = (-sn, c) for lam2 */
    double y1 = c * a0 + sn * a1, y2 = -sn * a0 + c * a1, s1, s2;
    int newton = 0;
    if (lam1 > 0) {
        s1 = -y1 / lam1;
        s2 = -y2 / lam2;
        if (s1 * s1 + s2 * s2 <= trust * trust)
            newton = 1;
    }
    if (!newton) {
        /* find lam >= max(0, -lam1) with |s(lam)| = trust */
        double lo = fmax(0.0, -lam1), lam = lo + 1e-14 * (fabs(lam1) + fabs(lam2) + 1e-300);
        double gn = sqrt(y1 * y1 + y2 * y2);
        if (fabs(y1) <= 1e-14 * gn && lam1 <= 0) {
            /* hard case: step along the lam1 eigenvector to the boundary */
            lam = -lam1;
            s2 = lam2 + lam > 0 ? -y2 / (lam2 + lam) : 0;
            double rem = trust * trust - s2 * s2;
            s1 = rem > 0 ? sqrt(rem) : 0;
            if (y1 > 0)
                s1 = -s1;
        } else {
            lam = fmax(lo, gn / trust - lam1);   /* |s(lam)| <= trust here */
            if (lam <= lo)
                lam = lo + 1e-12 * (gn / trust + 1e-300);
            for (int k = 0; k < 30; k++) {
                double e1 = lam1 + lam, e2 = lam2 + lam;
                s1 = -y1 / e1;
                s2 = -y2 / e2;
                double sn2 = s1 * s1 + s2 * s2, snn = sqrt(sn2);
                /* phi(lam) = 1/|s| - 1/trust; phi' = (s1^2/e1 + s2^2/e2)/|s|^3 */
                double phi = 1 / snn - 1 / trust;
                double dphi = (s1 * s1 / e1 + s2 * s2 / e2) / (sn2 * snn);
                double step = phi / dphi;
                double nl = lam - step;
                if (nl <= lo)
                    nl = 0.5 * (lam + lo);
                if (fabs(nl - lam) <= 1e-12 * lam) {
                    lam = nl;
                    break;
                }
                lam = nl;
            }
            s1 = -y1 / (lam1 + lam);
            s2 = -y2 / (lam2 + lam);
        }
    }
    /* back to (theta, phi): shat = (c s1 - sn s2, sn s1 + c s2); d = Li^T shat */
    double u0 = c * s1 - sn * s2, u1 = sn * s1 + c * s2;
    *d0 = i00 * u0 + i10 * u1;
    *d1 = i11 * u1;
    *pred = -(y1 * s1 + y2 * s2) - 0.5 * (lam1 * s1 * s1 + lam2 * s2 * s2);
    return newton;
}

/* Newton from (chart, t, ph); sp0 (may be NULL) is the order-2 surface point
 * there, precomputed (index vertices: then (t, ph) is canonical and away from
 * the chart's poles).  A run with stop_above < INFINITY (the basin check's
 * extra runs) is abandoned -- r->dist = INFINITY, not converged -- once its
 * model at a positive-definite iterate says it cannot end below stop_above:
 * model minimum f - pred, less the last accepted step's model error
 * |actual - predicted decrease|, still >= stop_above^2 / 2; or once an
 * iterate, or the first-order landing point of a full Newton step from it,
 * is within sqrt(cap2) (sqrt(cap2) / 2) of one of the nfeet feet already
 * found (*captured, if not NULL, is then set to 1). */
/* tangential residual |P_T (x - p)| = sqrt(g^T (J^T J)^-1 g), rv = x - p */
static inline double tan_resid(const sh_surf_point *sp, const double rv[3])
{
    double E = dot(sp->xt, sp->xt), F = dot(sp->xt, sp->xp), G = dot(sp->xp, sp->xp);
    double g0 = dot(rv, sp->xt), g1 = dot(rv, sp->xp), det = E * G - F * F;
    double tn2 = det > 0 ? (G * g0 * g0 - 2 * F * g0 * g1 + E * g1 * g1) / det : INFINITY;
    return sqrt(pos_or(tn2, 0));
}

/* the exact order-2 surface point at (t, ph) into sp, rv = x - p, f */
static inline void exact_at(const sh_shape *s, int chart, double t, double ph,
                            const double p[3], sh_surf_point *sp, double rv[3],
                            double *f, sh_eval_ws *ev)
{
    sh_shape_eval(s, chart, t, ph, 2, sp, ev);
    for (int c = 0; c < 3; c++)
        rv[c] = sp->x[c] - p[c];
    *f = 0.5 * dot(rv, rv);
}

static inline double wrap_pi(double v)
{
    return v > M_PI ? v - 2 * M_PI : v < -M_PI ? v + 2 * M_PI : v;
}

/* the start patch of vertex k, unless the options turn patches off */
/* patch changes per run, and steps across two patches rejected, at most
 * (then the exact surface) */
#define NSWITCH 4
#define NREJ 2
#define PATCH_OF(ix, k, o) ((o)->start_patch ? (ix)->tay + (size_t)(k) * NTAY * 4 : NULL)

static int newton_run(const sh_shape *s, const sh_proj_index *ix, const double p[3], int chart,
                      double t, double ph, const sh_surf_point *sp0,
                      const double *tay, double terr, double tc, double pc,
                      const sh_proj_opts *o, double scale, double stop_above,
                      const double (*feet)[3], int nfeet, double cap2,
                      sh_proj_result *r, sh_eval_ws *ev, int *captured)
{
    sh_surf_point sp, tr;
    int it = 0, conv = 0, abandoned = 0, nev = 0, nswitch = 0, nrej = 0;
    /* start patch (tay, about (tc, pc) in this chart: the vertex's start;
     * without sp0 the run starts on the patch at (t, ph)): the steps run on
     * it until its residual reaches its own error (terr), then on the exact
     * surface; sp never leaves the patch phase holding patch data */
    int onpatch = tay && terr > 0;
    double t0 = tc, p0 = pc;
    const double pbt = PATCH_BOX * 0.5 * M_PI / NG, pbp = PATCH_BOX * M_PI / NG;
    double merr = INFINITY;     /* |actual - predicted| decrease of the last step */
    const double fstop = stop_above < INFINITY ? 0.5 * stop_above * stop_above : INFINITY;
    const double tol = o->tol * scale;
    if (sp0) {
        sp = *sp0;
    } else if (onpatch) {
        canon(&t, &ph);
        patch_eval(tay, t - t0, wrap_pi(ph - p0), &sp);
    } else {
        canon(&t, &ph);
        if (sin(t) < POLE_SIN) {
            double t2, p2;
            sh_chart_map(chart, t, ph, &t2, &p2);
            chart = !chart;
            t = t2;
            ph = p2;
        }
        sh_shape_eval(s, chart, t, ph, 2, &sp, ev);
    }
    double rv[3] = {sp.x[0] - p[0], sp.x[1] - p[1], sp.x[2] - p[2]};
    double f = 0.5 * dot(rv, rv);
    double trust = 0.25 * scale;        /* metric trust radius, length */
    double tn_prev = INFINITY;          /* residual before the last accepted step */
    int order1 = 0;                     /* sp holds order-1 data only */
    int reeval = 0;                     /* order-2 evaluations after such a point */
    for (;;) {
        if (near_pole(t)) {            /* switch chart near a pole */
            double t2, p2;
            sh_chart_map(chart, t, ph, &t2, &p2);
            chart = !chart;
            t = t2;
            ph = p2;
            sh_shape_eval(s, chart, t, ph, 2, &sp, ev);
            nev++;
            order1 = 0;
            onpatch = 0;
            for (int c = 0; c < 3; c++)
                rv[c] = sp.x[c] - p[c];
            f = 0.5 * dot(rv, rv);
        }
        double E = dot(sp.xt, sp.xt), F = dot(sp.xt, sp.xp), G = dot(sp.xp, sp.xp);
        double g0 = dot(rv, sp.xt), g1 = dot(rv, sp.xp);
        double det = E * G - F * F;
        /* tangential residual |P_T (x - p)| = sqrt(g^T (J^T J)^-1 g) */
        double tn2 = det > 0 ? (G * g0 * g0 - 2 * F * g0 * g1 + E * g1 * g1) / det : INFINITY;
        double tn = sqrt(pos_or(tn2, 0));
        /* an iterate within the capture radius of a known foot: converging
         * to it (on the patch too: its error is far below the radius) */
        int cap = 0;
        for (int q = 0; q < nfeet && !cap; q++) {
            double dx = sp.x[0] - feet[q][0], dy = sp.x[1] - feet[q][1], dz = sp.x[2] - feet[q][2];
            cap = dx * dx + dy * dy + dz * dz <= cap2;
        }
        if (cap) {
            abandoned = 1;
            if (captured)
                *captured = 1;
            break;
        }
        if (onpatch && (tn <= 2 * terr || tn <= tol || it >= o->max_iter)) {
            /* the patch's own accuracy reached: on to the exact surface,
             * with a trust radius that admits the correcting step (the
             * patch phase may have shrunk it far below the exact
             * residual, which for far points is |x - p| times the patch's
             * derivative error: stagnation at 6e-6 size, far query 79953
             * of the bench's grain 20001) */
            exact_at(s, chart, t, ph, p, &sp, rv, &f, ev);
            nev++;
            onpatch = 0;
            tn_prev = INFINITY;
            double tx = tan_resid(&sp, rv);
            if (isfinite(tx))
                trust = fmax(trust, 10 * tx);
            continue;
        }
        if (tn <= tol) {
            conv = 1;
            break;
        }
        if (it >= o->max_iter)
            break;
        if (order1) {   /* predicted converged, was not: the second derivatives */
            sh_shape_eval(s, chart, t, ph, 2, &sp, ev);
            order1 = 0;
            reeval++;
        }
        double H00 = E + dot(rv, sp.xtt), H01 = F + dot(rv, sp.xtp),
               H11 = G + dot(rv, sp.xpp);
        double d0, d1, pred;
        int pd = tr_step(E, F, G, H00, H01, H11, g0, g1, trust, &d0, &d1, &pred);
        /* on the patch, f and the model are off by up to |x - p| terr */
        double pmarg = onpatch ? 2 * sqrt(2 * f) * terr + terr * terr : 0;
        if (pd && f - pred - merr - pmarg >= fstop) {
            abandoned = 1;
            break;
        }
        double sl = sqrt(pos_or(E * d0 * d0 + 2 * F * d0 * d1 + G * d1 * d1, 0));
        double dmax = fabs(d0) > fabs(d1) ? fabs(d0) : fabs(d1);
        if (dmax > 0.5) {   /* parameter-space cap (chart validity) */
            double k = 0.5 / dmax;
            d0 *= k;
            d1 *= k;
            sl *= k;
            pred = -(g0 * d0 + g1 * d1) -
                   0.5 * (H00 * d0 * d0 + 2 * H01 * d0 * d1 + H11 * d1 * d1);
        }
        /* the same capture one evaluation earlier: a full (interior,
         * positive-definite) Newton step whose first-order landing point
         * x + J d is within half the capture radius of a known foot (the
         * model then converges to it; distinct minima lie >= 0.2 cell
         * radii apart).  Measured: evaluations 6.58 -> 5.82 per query, the
         * same answers on the bench's 20,000 and 10^5 x 9 queries */
        if (nfeet && pd && sl < trust) {
            double y[3];
            for (int c = 0; c < 3; c++)
                y[c] = sp.x[c] + sp.xt[c] * d0 + sp.xp[c] * d1;
            int pc = 0;
            for (int q = 0; q < nfeet && !pc; q++) {
                double dx = y[0] - feet[q][0], dy = y[1] - feet[q][1], dz = y[2] - feet[q][2];
                pc = dx * dx + dy * dy + dz * dz <= 0.25 * cap2;
            }
            if (pc) {
                abandoned = 1;
                if (captured)
                    *captured = 1;
                break;
            }
        }
        double t2 = t + d0, p2 = ph + d1;
        canon(&t2, &p2);
        /* the patch the trial point is evaluated on: a step that leaves
         * the current one goes on on the patch of the chart-0 vertex whose
         * cell it lands in, where that has one (value and model then come
         * from two patches, off by up to both errors, which the ratio test
         * cannot tell from a bad step: after NREJ such steps rejected, or
         * NSWITCH changes, the exact surface) */
        const double *ntay = tay;
        double nterr = terr, nt0 = t0, np0 = p0;
        if (onpatch && !(fabs(t2 - t0) <= pbt && fabs(wrap_pi(p2 - p0)) <= pbp)) {
            int k2 = -1;
            if (ix && chart == 0 && nswitch < NSWITCH && nrej < NREJ) {
                int i2 = (int)(t2 * (NG / M_PI)), j2 = (int)floor(p2 * (NG / (2 * M_PI)) + 0.5);
                i2 = i2 < 0 ? 0 : i2 >= NG ? NG - 1 : i2;
                j2 = j2 >= NG ? j2 - NG : j2 < 0 ? j2 + NG : j2;
                k2 = i2 * NG + j2;
                if (ix->vs[k2].chart != 0 || !(ix->vs[k2].terr > 0))
                    k2 = -1;
            }
            if (k2 < 0) {
                /* the exact surface here first */
                exact_at(s, chart, t, ph, p, &sp, rv, &f, ev);
                nev++;
                onpatch = 0;
                tn_prev = INFINITY;
                continue;
            }
            ntay = ix->tay + (size_t)k2 * NTAY * 4;
            nterr = ix->vs[k2].terr;
            nt0 = ix->vs[k2].t;
            np0 = ix->vs[k2].ph;
        }
        /* in the quadratic regime (residuals r_k with r_k / r_{k-1}^2 =
         * K), a full Newton step predicted to land below the tolerance
         * needs only first derivatives there (the convergence test and the
         * foot's normal); if it has not converged after all, the second
         * derivatives are evaluated before the next step.  Measured
         * (callgrind, 2000 queries of the mix, tol 1e-10): 132.3M -> 129.5M
         * instructions, the same answers; a tenth of the tolerance: 129.8M */
        int o1 = !onpatch && pd && sl < trust && tn_prev < INFINITY &&
                 tn * (tn / tn_prev) * (tn / tn_prev) <= 1.0 * tol;
        if (onpatch) {
            patch_eval(ntay, t2 - nt0, wrap_pi(p2 - np0), &tr);
        } else {
            sh_shape_eval(s, chart, t2, p2, o1 ? 1 : 2, &tr, ev);
            nev++;
        }
        it++;
        double r2[3] = {tr.x[0] - p[0], tr.x[1] - p[1], tr.x[2] - p[2]};
        double f2 = 0.5 * dot(r2, r2), ared = f - f2;
        double rho = pred > 0 ? ared / pred : -1;
        /* accept on a good ratio, or a small PD Newton step whose decrease is
         * below rounding (quadratic-convergence regime) */
        int small = pd && sl <= 1e-5 * scale && f2 <= f + 1e-13 * (f + scale * scale);
        if (rho > 0.1 || small) {
            merr = fabs(ared - pred);
            if (rho > 0.75 && sl >= 0.99 * trust)
                trust *= 2;
            else if (sl > 0)    /* an interior step: the model's reach */
                trust = fmin(trust, fmax(2 * sl, 1e-9 * scale));
            t = t2;
            ph = p2;
            sp = tr;
            nswitch += ntay != tay;
            tay = ntay;
            terr = nterr;
            t0 = nt0;
            p0 = np0;
            order1 = o1;
            tn_prev = tn;
            memcpy(rv, r2, sizeof rv);
            f = f2;
        } else {
            trust = 0.25 * sl;
            nrej += ntay != tay;
            if (trust <= 1e-15 * scale) {
                conv = tn <= 1e-9 * scale;  /* stagnation at rounding level */
                break;
            }
        }
    }
    if (onpatch && !abandoned) {
        /* left on the patch (iteration cap, stagnation): the exact surface
         * for the answer and its certificate */
        sh_shape_eval(s, chart, t, ph, 1, &sp, ev);
        nev++;
        double rr[3] = {sp.x[0] - p[0], sp.x[1] - p[1], sp.x[2] - p[2]};
        conv = tan_resid(&sp, rr) <= tol;
    }
    r->chart = chart;
    r->theta = t;
    r->phi = ph;
    r->iter = it;
    r->evals = nev + reeval;
    r->starts = 1;
    r->converged = conv;
    if (abandoned) {
        r->dist = INFINITY;
        return SH_OK;
    }
    finish_chart(s, p, chart, t, ph, &sp, r, ev);
    return SH_OK;
}

static int newton_local(const sh_shape *s, const sh_proj_index *ix, const double p[3], int chart,
                        double t, double ph, const sh_surf_point *sp0,
                        const double *tay, double terr, const sh_proj_opts *o,
                        double scale, sh_proj_result *r, sh_eval_ws *ev)
{
    return newton_run(s, ix, p, chart, t, ph, sp0, tay, terr, t, ph, o, scale, INFINITY, NULL, 0,
                      0, r, ev, NULL);
}

/* ---- paper methods (Eq. 43-52), chart 0 ----------------------------------*/
static double reflect(double psi_bar, double psi0, double dpsi)
{
    /* Eq. 51 */
    if (psi_bar < psi0 - dpsi)
        return psi0 + dpsi - fmod(psi0 - dpsi - psi_bar, 2 * dpsi);
    if (psi_bar > psi0 + dpsi)
        return psi0 - dpsi + fmod(psi_bar - psi0 - dpsi, 2 * dpsi);
    return psi_bar;
}

static int paper_local(const sh_shape *s, const double p[3], int chart,
                       double t0, double p0, const sh_proj_opts *o,
                       sh_proj_result *r, sh_eval_ws *ev)
{
    const double dt = M_PI / NG, dp = 2 * M_PI / NG;
    double t = t0, ph = p0;
    sh_surf_point sp;
    int it = 0, conv = 0;
    sh_shape_eval(s, chart, t, ph, 2, &sp, ev);
    while (it < o->max_iter) {
        double v[3] = {p[0] - sp.x[0], p[1] - sp.x[1], p[2] - sp.x[2]};  /* I_k P */
        double E = dot(sp.xt, sp.xt), F = dot(sp.xt, sp.xp), G = dot(sp.xp, sp.xp);
        double b0 = dot(sp.xt, v), b1 = dot(sp.xp, v), det = E * G - F * F;
        if (!(det > 0))
            break;
        double lt = (G * b0 - F * b1) / det, lp = (E * b1 - F * b0) / det;  /* Eq. 45 */
        double n[3];
        sh_surf_normal(&sp, n);
        if (o->stop_rule == SH_PROJ_STOP_ANGLE) {
            double vn = norm(v), c = vn > 0 ? dot(v, n) / vn : 1.0;
            /* angle to n or to -n (inside points: angle ~ pi) */
            double ang = acos(fmin(1.0, fabs(c)));
            if (ang <= o->tol) {
                conv = 1;
                break;
            }
        }
        double dth = lt, dph = lp;
        if (o->method == SH_PROJ_HUWALLNER) {
            double cp[3];   /* c'_k, Eq. 46 */
            for (int c = 0; c < 3; c++)
                cp[c] = lt * sp.xt[c] + lp * sp.xp[c];
            double L = dot(sp.xtt, n), M = dot(sp.xtp, n), Nn = dot(sp.xpp, n);
            double num = L * lt * lt + 2 * M * lt * lp + Nn * lp * lp;
            double den = E * lt * lt + 2 * F * lt * lp + G * lp * lp;
            double kn = den > 0 ? num / den : 0;    /* Eq. 47 */
            double cpn = norm(cp);
            if (kn != 0 && cpn > 0 && isfinite(kn)) {
                double O[3], a[3], ia[3], cr[3];
                for (int c = 0; c < 3; c++)
                    O[c] = sp.x[c] + n[c] / kn;
                for (int c = 0; c < 3; c++)
                    a[c] = p[c] - O[c];
                double an = norm(a), R = 1.0 / fabs(kn);
                if (an > 0) {
                    for (int c = 0; c < 3; c++)
                        ia[c] = O[c] + a[c] / an * R - sp.x[c];   /* I_k A */
                    cross(cp, ia, cr);
                    double ds = sqrt(2 * norm(cr) / (fabs(kn) * cpn * cpn * cpn));
                    if (dot(cp, ia) < 0)
                        ds = -ds;                                  /* Eq. 50 */
                    dth = lt * ds;
                    dph = lp * ds;                                 /* Eq. 49 */
                }
            }
        }
        it++;
        t = reflect(t + dth, t0, dt);     /* Eq. 51-52 */
        ph = reflect(ph + dph, p0, dp);
        sh_shape_eval(s, chart, t, ph, 2, &sp, ev);
        if (o->stop_rule == SH_PROJ_STOP_INCREMENT && fabs(dth) <= o->tol &&
            fabs(dph) <= o->tol) {
            conv = 1;
            break;
        }
    }
    r->chart = chart;
    r->theta = t;
    r->phi = ph;
    r->iter = it;
    r->evals = it;
    r->starts = 1;
    r->converged = conv;
    finish_chart(s, p, chart, t, ph, &sp, r, ev);
    return SH_OK;
}

/* ---- radial test -----------------------------------------------------------*/
static int radial_sign(const sh_shape *s, const sh_proj_index *ix,
                       const double p[3], sh_eval_ws *ev)
{
    int radial = ix ? ix->radial : 0;
    const double *c = radial ? (const double[3]){0, 0, 0} : s->mass.centroid;
    double d[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]}, dn = norm(d);
    if (dn == 0)
        return -1;
    double u[3] = {d[0] / dn, d[1] / dn, d[2] / dn};
    double t = atan2(sqrt(u[0] * u[0] + u[1] * u[1]), u[2]);
    double ph = atan2(u[1], u[0]);
    if (ph < 0)
        ph += 2 * M_PI;
    if (radial) {   /* the cell holding direction u: its radius range */
        int i = (int)(t / (M_PI / NG)), j = (int)floor(ph / (2 * M_PI / NG) + 0.5);
        i = i < 0 ? 0 : i >= NG ? NG - 1 : i;
        j = j < 0 ? j + NG : j >= NG ? j - NG : j;
        if (dn < ix->rlo[i * NG + j])
            return -1;
        if (dn > ix->rhi[i * NG + j])
            return 1;
    }
    int chart = 0;
    sh_surf_point sp;
    if (!radial) {
        /* Gauss-Newton on the components of x - c orthogonal to u */
        if (sin(t) < POLE_SIN) {
            double t2, p2;
            sh_chart_map(0, t, ph, &t2, &p2);
            chart = 1;
            t = t2;
            ph = p2;
        }
        for (int it = 0; it < 30; it++) {
            sh_shape_eval(s, chart, t, ph, 1, &sp, ev);
            double y[3], a[3], b[3];
            for (int k = 0; k < 3; k++)
                y[k] = sp.x[k] - c[k];
            double yu = dot(y, u), au = dot(sp.xt, u), bu = dot(sp.xp, u);
            for (int k = 0; k < 3; k++) {
                y[k] -= yu * u[k];
                a[k] = sp.xt[k] - au * u[k];
                b[k] = sp.xp[k] - bu * u[k];
            }
            double E = dot(a, a), F = dot(a, b), G = dot(b, b), det = E * G - F * F;
            double g0 = dot(a, y), g1 = dot(b, y);
            if (!(det > 0))
                break;
            double d0 = -(G * g0 - F * g1) / det, d1 = -(E * g1 - F * g0) / det;
            t += d0;
            ph += d1;
            canon(&t, &ph);
            if (fabs(d0) + fabs(d1) < 1e-13)
                break;
        }
    }
    sh_shape_eval(s, chart, t, ph, 0, &sp, ev);
    double rho = dot((double[3]){sp.x[0] - c[0], sp.x[1] - c[1], sp.x[2] - c[2]}, u);
    if (fabs(dn - rho) <= 1e-13 * fabs(rho))
        return 0;
    return dn < rho ? -1 : 1;
}

int sh_proj_inside_radial(const sh_shape *s, const sh_proj_index *ix,
                          const double p[3], sh_proj_ws *w)
{
    return radial_sign(s, ix, p, w->ev);
}

/* ---- global mode ---------------------------------------------------------*/
/* min over |a| <= ha, |b| <= hb of |w + a u + b v| (convex box QP, exact) */
static double box_dist(const double w[3], const double u[3], const double v[3],
                       double ha, double hb)
{
    double E = dot(u, u), F = dot(u, v), G = dot(v, v);
    double gu = dot(w, u), gv = dot(w, v), det = E * G - F * F;
    double best = INFINITY, y[3];
    if (det > 1e-12 * E * G) {
        double a = -(G * gu - F * gv) / det, b = -(E * gv - F * gu) / det;
        if (fabs(a) <= ha && fabs(b) <= hb) {
            for (int c = 0; c < 3; c++)
                y[c] = w[c] + a * u[c] + b * v[c];
            return norm(y);
        }
    }
    for (int e = 0; e < 4; e++) {
        double a, b;
        if (e < 2) {
            a = e ? ha : -ha;
            b = G > 0 ? -(gv + a * F) / G : 0;
            b = fmax(-hb, fmin(hb, b));
        } else {
            b = e == 3 ? hb : -hb;
            a = E > 0 ? -(gu + b * F) / E : 0;
            a = fmax(-ha, fmin(ha, a));
        }
        for (int c = 0; c < 3; c++)
            y[c] = w[c] + a * u[c] + b * v[c];
        best = fmin(best, norm(y));
    }
    return best;
}

static int push(sh_proj_ws *w, size_t *n, double t, double p, double ht,
                double hp, int level)
{
    if (*n >= w->cap) {
        size_t cap = w->cap * 2;
        void *q = realloc(w->stack, cap * sizeof *w->stack);
        if (!q)
            return -1;
        w->stack = q;
        w->cap = cap;
    }
    w->stack[(*n)++] = (struct gcell){t, p, ht, hp, level};
    return 0;
}

static int global_search(const sh_shape *s, const sh_proj_index *ix,
                         const double p[3], const sh_proj_opts *o,
                         sh_proj_result *r, sh_proj_ws *w)
{
    const double scale = ix->size, eps = 1e-12 * scale;
    double best = fabs(r->dist);
    int total_iter = r->iter, certified = 1;
    size_t n = 0, cells = 0;
    sh_proj_result tr;
    sh_surf_point sp;
    const double ht0 = 0.5 * M_PI / NG, hp0 = M_PI / NG;
    /* root cells: precomputed rigorous spheres and patches */
    for (int k = 0; k < NV; k++) {
        const root_cell *rc = &ix->cells[k];
        double wv[3] = {rc->x[0] - p[0], rc->x[1] - p[1], rc->x[2] - p[2]};
        if (norm(wv) - rc->rad >= best - eps)
            continue;
        if (box_dist(wv, rc->xt, rc->xp, ht0, hp0) - rc->r2 >= best - eps)
            continue;
        double tc = vtheta(k / NG), pc = vphi(k % NG);
        /* 2 x 2 children */
        for (int a = 0; a < 2; a++)
            for (int b = 0; b < 2; b++)
                if (push(w, &n, tc + (a ? 0.5 : -0.5) * ht0, pc + (b ? 0.5 : -0.5) * hp0,
                         0.5 * ht0, 0.5 * hp0, 1))
                    return SH_ENOMEM;
    }
    while (n) {
        struct gcell c = w->stack[--n];
        if (++cells > GLOBAL_MAX_CELLS) {
            certified = 0;
            break;
        }
        sh_shape_eval(s, 0, c.t, c.p, 2, &sp, w->ev);
        double wv[3] = {sp.x[0] - p[0], sp.x[1] - p[1], sp.x[2] - p[2]};
        double r2 = taylor_r2(&sp, c.ht, c.hp, s->N, ix->Mnorm);
        double lb = box_dist(wv, sp.xt, sp.xp, c.ht, c.hp) - r2;
        if (lb >= best - eps)
            continue;
        if (norm(wv) < best - eps) {
            newton_local(s, NULL, p, 0, c.t, c.p, NULL, NULL, 0, o, scale, &tr, w->ev);
            total_iter += tr.iter;
            if (fabs(tr.dist) < best && tr.converged) {
                best = fabs(tr.dist);
                *r = tr;
            }
        }
        if (c.level >= GLOBAL_MAX_LEVEL) {
            certified = 0;
            continue;
        }
        for (int a = 0; a < 2; a++)
            for (int b = 0; b < 2; b++)
                if (push(w, &n, c.t + (a ? 0.5 : -0.5) * c.ht, c.p + (b ? 0.5 : -0.5) * c.hp,
                         0.5 * c.ht, 0.5 * c.hp, c.level + 1))
                    return SH_ENOMEM;
    }
    r->iter = total_iter;
    r->evals = total_iter;
    r->converged = r->converged && certified;
    return SH_OK;
}

/* ---- public entry points -------------------------------------------------*/
static int check_args(const sh_shape *s, const double p[3], const sh_proj_opts *o,
                      sh_proj_ws *w)
{
    if (!s || !s->prepared || !o || !w || w->N < s->N)
        return SH_EUSAGE;
    if (o->method < 0 || o->method > 2 || !(o->tol > 0) || o->max_iter < 0)
        return SH_EUSAGE;
    if (!isfinite(p[0]) || !isfinite(p[1]) || !isfinite(p[2]))
        return SH_EINVAL;
    return SH_OK;
}

static void set_sign(const sh_shape *s, const sh_proj_index *ix,
                     const double p[3], sh_proj_result *r, sh_eval_ws *ev,
                     double scale, int *disagree)
{
    *disagree = 0;
    int rs = radial_sign(s, ix, p, ev);
    if (rs == 0 || fabs(r->dist) <= 1e-9 * scale)
        return;
    int ns = r->dist < 0 ? -1 : 1;
    if (rs != ns) {
        *disagree = 1;
        r->dist = rs * fabs(r->dist);
    }
}

int sh_project_point_from(const sh_shape *s, const double p[3], int chart,
                          double theta, double phi, const sh_proj_opts *o,
                          sh_proj_result *r, sh_proj_ws *w)
{
    int rc = check_args(s, p, o, w);
    if (rc)
        return rc;
    double scale = s->mass.r_max > 0 ? s->mass.r_max : 1.0;
    if (o->method == SH_PROJ_NEWTON)
        return newton_local(s, NULL, p, chart ? 1 : 0, theta, phi, NULL, NULL, 0, o, scale, r, w->ev);
    return paper_local(s, p, chart ? 1 : 0, theta, phi, o, r, w->ev);
}

/* Other basins: the global foot x* lies in some cell k with
 * |p - x_k| <= d* + h_k (h_k the cell radius), so every vertex whose
 * |p - x_k| - h_k is below the best distance found and that lies away
 * (> 3 grid steps) from the starts and feet explored so far starts another
 * Newton run.  h_k is sampled (heuristic; --global is the rigorous mode). */
#define MS_MAX 8
static void multi_start(const sh_shape *s, const sh_proj_index *ix,
                        const double p[3], const sh_proj_opts *o, double scale,
                        int v0, sh_proj_result *r, sh_proj_ws *w)
{
    double ex[2 * MS_MAX + 2][3];   /* explored directions (chart 0) */
    int nex = 0, total = r->iter;
    const double cmin = cos(3.0 * M_PI / NG);
#define ADD_DIR(t, ph) do { double st_ = sin(t); ex[nex][0] = st_ * cos(ph); \
        ex[nex][1] = st_ * sin(ph); ex[nex][2] = cos(t); nex++; } while (0)
    ADD_DIR(vtheta(v0 / NG), vphi(v0 % NG));
    {
        double t = r->theta, ph = r->phi;
        if (r->chart)
            sh_chart_map(1, r->theta, r->phi, &t, &ph);
        ADD_DIR(t, ph);
    }
    for (int round = 0; round < MS_MAX; round++) {
        double best = fabs(r->dist), rr = best + ix->hmax;
        int n = kd_range(ix, p, rr * rr, w->cand), pick = -1;
        double pd = INFINITY;
        for (int q = 0; q < n; q++) {
            int k = w->cand[q];
            const double *x = ix->v + 3 * k;
            double d[3] = {x[0] - p[0], x[1] - p[1], x[2] - p[2]}, dn = norm(d);
            if (dn - ix->hcell[k] >= best * (1 - 1e-12) || dn >= pd)
                continue;
            double t = vtheta(k / NG), ph = vphi(k % NG), st = sin(t);
            double u[3] = {st * cos(ph), st * sin(ph), cos(t)};
            int near = 0;
            for (int e = 0; e < nex && !near; e++)
                near = dot(u, ex[e]) >= cmin;
            if (near)
                continue;
            pick = k;
            pd = dn;
        }
        if (pick < 0)
            break;
        sh_proj_result tr;
        double t = vtheta(pick / NG), ph = vphi(pick % NG);
        newton_local(s, NULL, p, 0, t, ph, NULL, NULL, 0, o, scale, &tr, w->ev);
        total += tr.iter;
        ADD_DIR(t, ph);
        {
            double t2 = tr.theta, p2 = tr.phi;
            if (tr.chart)
                sh_chart_map(1, tr.theta, tr.phi, &t2, &p2);
            ADD_DIR(t2, p2);
        }
        if (tr.converged && fabs(tr.dist) < best)
            *r = tr;
    }
#undef ADD_DIR
    r->iter = total;
}

/* ---- basin check (default Newton) ------------------------------------------
 * Every surface point lies in one of the 65 x 65 root cells; for cell k the
 * sampled bounds give |p - x(u)| >= |p - x_k| - hs_k and
 * |p - x(u)| >= dist(p, parallelogram x_k + J_k d) - r2s_k.  A cell is *live*
 * if both bounds are below the best distance d (it could hold a closer
 * point); blocks whose sphere |p - c_b| - bcov_b is >= d hold no live cell.
 * The cells of the start and of every foot found are explained.  Every
 * other live cell that is a local minimum of the bound over the live cells
 * (8-neighbourhood, across the poles), or whose vertex's Newton model has
 * its minimum inside the cell (crit_in_cell), seeds a Newton run from its
 * vertex, in increasing order of the bound, while the bound is still below
 * the best distance -- unless that model minimum lies at a foot already
 * found.  No live cell left unexplained = the answer is the global one up
 * to the sampling of hs, r2s (docs/CONTACT.md). */
/* root cell (grid index) holding the foot of r */
static int foot_cell(const sh_proj_result *r)
{
    double t = r->theta, ph = r->phi;
    if (r->chart)
        sh_chart_map(1, r->theta, r->phi, &t, &ph);
    int i = (int)(t / (M_PI / NG)), j = (int)floor(ph / (2 * M_PI / NG) + 0.5);
    i = i < 0 ? 0 : i >= NG ? NG - 1 : i;
    j = ((j % NG) + NG) % NG;
    return i * NG + j;
}

/* Cell k is the start or the cell of a foot already found. */
static int explained(int k, const int *done, int nd)
{
    for (int f = 0; f < nd; f++)
        if (done[f] == k)
            return 1;
    return 0;
}

static int grid_nbrs(int k, int out[8])
{
    int i = k / NG, j = k % NG, n = 0;
    for (int di = -1; di <= 1; di++)
        for (int dj = -1; dj <= 1; dj++) {
            if (!di && !dj)
                continue;
            int ii = i + di, jj = j + dj;
            if (ii < 0 || ii >= NG) {   /* across the pole */
                ii = i;
                jj = j + NG / 2 + dj;
            }
            jj = jj < 0 ? jj + NG : jj >= NG ? jj - NG : jj;  /* -1 <= jj < 2 NG */
            out[n++] = ii * NG + jj;
        }
    return n;
}

/* A seed whose model minimum lies within sqrt(SAME_FOOT2) hs_k of a foot
 * already found is taken to return to it -- only where the model can tell
 * feet apart: the cell's Taylor remainder r2s at most MODEL_R2S x the best
 * distance (in sharp concave valleys two minima lie 0.2 hs apart and the
 * vertex models of a whole neighbourhood point at either).  Measured on
 * 2 x 100,000 queries of the mix (grains 20001, 20002): SAME_FOOT2 0.25
 * or no MODEL_R2S test lost 5-11 global feet, these values none. */
#define SAME_FOOT2 0.1
#define MODEL_R2S 0.5
/* An extra run whose iterate comes within CAPTURE x the seed cell's radius
 * of a foot already found is abandoned: it is converging to that foot
 * (distinct minima of the mix lie >= 0.2 cell radii apart; measured on
 * 2 x 100,000 queries: 0.01 keeps every answer, 17 % fewer evaluations;
 * 0.03 and 0.1 lost 1 and 2 feet closer than the grid reference). */
#define CAPTURE 0.01
/* Does the Newton model at vertex k (its precomputed order-2 data) put a
 * local minimum of |x - p|^2 / 2 inside the cell?  Positive-definite
 * Hessian and a Newton step no longer than the cell radius; y = the model's
 * minimum (x_k + J d).  Such a cell seeds a run even when a neighbour's
 * bound is lower: in concave regions the bound falls monotonically from a
 * separate basin to the foot already found (18 of 20,000 queries of the
 * mix ended in a non-global basin that way). */
static int crit_in_cell(const sh_proj_index *ix, int k, const double p[3], double y[3])
{
    const sh_surf_point *sp = &ix->vs[k].sp;
    double rv[3] = {sp->x[0] - p[0], sp->x[1] - p[1], sp->x[2] - p[2]};
    double E = dot(sp->xt, sp->xt), F = dot(sp->xt, sp->xp), G = dot(sp->xp, sp->xp);
    double g0 = dot(rv, sp->xt), g1 = dot(rv, sp->xp);
    double H00 = E + dot(rv, sp->xtt), H01 = F + dot(rv, sp->xtp), H11 = G + dot(rv, sp->xpp);
    double det = H00 * H11 - H01 * H01;
    if (!(H00 > 0 && det > 0))
        return 0;
    double d0 = -(H11 * g0 - H01 * g1) / det, d1 = -(H00 * g1 - H01 * g0) / det;
    double sl2 = E * d0 * d0 + 2 * F * d0 * d1 + G * d1 * d1;
    for (int c = 0; c < 3; c++)
        y[c] = sp->x[c] + sp->xt[c] * d0 + sp->xp[c] * d1;
    return sl2 <= ix->hs[k] * ix->hs[k];
}

static void basin_check(const sh_shape *s, const sh_proj_index *ix,
                        const double p[3], const sh_proj_opts *o, double scale,
                        int v0, sh_proj_result *r, sh_proj_ws *w)
{
    const double ht0 = 0.5 * M_PI / NG, hp0 = M_PI / NG, eps = 1e-11 * scale;
    int done[3 * RUN_MAX + 3], nd = 0, nl = 0, total = r->evals, runs = 0;
    double best = r->converged ? fabs(r->dist) : INFINITY;
    double feet[RUN_MAX + 1][3];
    int nft = 0;
    done[nd++] = v0;
    if (r->converged) {
        done[nd++] = foot_cell(r);
        memcpy(feet[nft++], r->foot, sizeof feet[0]);
    }
    if (++w->stamp == 0) {
        memset(w->mark, 0, NV * sizeof(unsigned));
        w->stamp = 1;
    }
    const unsigned stamp = w->stamp;
    /* live cells: the blocks whose sphere reaches below the best distance
     * (a branch-free pass), then their cells */
    int blk[NBK], nblk = 0;
    const double beb = best - eps;
    for (int b = 0; b < NBK; b++) {
        blk[nblk] = b;
        nblk += w->lbc[b] < beb;
    }
    /* |p - x_k| - hs_k >= best - eps, without the square root: a cheap
     * vector pass over each block, its survivors gathered */
    const double be = best - eps;
    int nsv = 0;
    for (int bq = 0; bq < nblk; bq++) {
        const int b = blk[bq];
        const double *x = ix->bv + 3 * BV * b, *y = x + BV, *z = y + BV, *bh = ix->bhs + BV * b;
        const int *id = ix->bvid + BV * b;
        long long in[BV];
#pragma omp simd
        for (int q = 0; q < BV; q++) {
            double dx = x[q] - p[0], dy = y[q] - p[1], dz = z[q] - p[2], t = be + bh[q];
            in[q] = (t > 0) & (dx * dx + dy * dy + dz * dz < t * t * (1 + 1e-15));
        }
        const double *cf = ix->bcf + (size_t)BCF_NF * BV * b;
        for (int q = 0; q < BV; q++) {
            if (!in[q])
                continue;
            double *P = w->pk + nsv;
            P[0] = x[q];
            P[NV] = y[q];
            P[2 * NV] = z[q];
#pragma GCC unroll 19
            for (int f = 0; f < BCF_NF; f++)
                P[(3 + f) * NV] = cf[f * BV + q];
            w->sk[nsv++] = id[q];
        }
    }
    /* the full test of the survivors (proj_cells.c), one vector pass */
    long long *sin_ = w->sin;
    sh_proj_cells_test(nsv, w->pk, NV, p, be, ht0, hp0, sin_, w->sbd);
    for (int m = 0; m < nsv; m++) {
        if (!sin_[m])
            continue;
        int k = w->sk[m];
        w->lbv[k] = w->sbd[m];
        w->mark[k] = stamp;
        w->live[nl++] = k;
    }
    /* seeds: unexplained local minima of the bound over the live cells */
    int seed[SEED_MAX], ns = 0;
    for (int q = 0; q < nl; q++) {
        int k = w->live[q], nb[8], ismin = 1;
        if (explained(k, done, nd))
            continue;
        int nn = grid_nbrs(k, nb);
        for (int e = 0; e < nn && ismin; e++) {
            int m = nb[e];
            if (w->mark[m] == stamp &&
                (w->lbv[m] < w->lbv[k] || (w->lbv[m] == w->lbv[k] && m < k)))
                ismin = 0;
        }
        double y[3];
        if (!ismin && !crit_in_cell(ix, k, p, y))
            continue;
        /* insertion by bound (ties: lower index) */
        int pos = ns < SEED_MAX ? ns : SEED_MAX - 1;
        if (ns == SEED_MAX && !(w->lbv[k] < w->lbv[seed[pos]]))
            continue;
        while (pos > 0 && (w->lbv[seed[pos - 1]] > w->lbv[k] ||
                           (w->lbv[seed[pos - 1]] == w->lbv[k] && seed[pos - 1] > k))) {
            seed[pos] = seed[pos - 1];
            pos--;
        }
        seed[pos] = k;
        if (ns < SEED_MAX)
            ns++;
    }
    for (int q = 0; q < ns && runs < RUN_MAX; q++) {
        int k = seed[q];
        if (w->lbv[k] >= best - eps)
            break;
        if (explained(k, done, nd))
            continue;
        /* a cell whose model minimum is a foot already found */
        double y[3];
        if (ix->r2s[k] <= MODEL_R2S * best && crit_in_cell(ix, k, p, y)) {
            int near = 0;
            for (int f = 0; f < nft && !near; f++) {
                double dy[3] = {y[0] - feet[f][0], y[1] - feet[f][1], y[2] - feet[f][2]};
                near = dot(dy, dy) <= SAME_FOOT2 * ix->hs[k] * ix->hs[k];
            }
            if (near)
                continue;
        }
        done[nd++] = k;
        /* the run from the vertex; if it is captured by a foot already found
         * where the cell is too curved for its vertex to stand for it (the
         * same r2s test) and its tangent parallelogram passes closer to p
         * than the best foot (lbv + r2s < best), runs from the cell's four
         * quarter-cell centres: in a sharp concave cell the vertex can
         * descend to a neighbouring minimum past one inside the cell (1 of
         * 20,000 queries of the mix; the test fires on 3 % of queries) */
        const struct vstart *vs = &ix->vs[k];
        const double cr = CAPTURE * ix->hs[k];
        const int split = ix->r2s[k] > MODEL_R2S * best && w->lbv[k] + ix->r2s[k] < best - eps;
        const int qpatch = o->start_patch && vs->chart == 0 && vs->terr > 0;
        for (int sub = -1; sub < (split ? 4 : 0) && runs < RUN_MAX; sub++) {
            sh_proj_result tr;
            int captured = 0;
            if (sub < 0)
                newton_run(s, ix, p, vs->chart, vs->t, vs->ph, &vs->sp, PATCH_OF(ix, k, o),
                           vs->terr, vs->t, vs->ph, o, scale, best - eps,
                           (const double (*)[3])feet, nft, cr * cr, &tr, w->ev, &captured);
            else
                /* from the vertex's patch where it is on chart 0 (the
                 * quarter centres lie inside its box) */
                newton_run(s, ix, p, 0, vtheta(k / NG) + (sub & 1 ? 0.5 : -0.5) * ht0,
                           vphi(k % NG) + (sub & 2 ? 0.5 : -0.5) * hp0, NULL,
                           qpatch ? PATCH_OF(ix, k, o) : NULL, qpatch ? vs->terr : 0, vs->t,
                           vs->ph, o, scale,
                           best - eps, (const double (*)[3])feet, nft, cr * cr, &tr, w->ev,
                           &captured);
            runs++;
            total += tr.evals + (sub >= 0 && !qpatch);
            if (tr.converged) {
                done[nd++] = foot_cell(&tr);
                memcpy(feet[nft++], tr.foot, sizeof feet[0]);
            }
            /* a run that returns to the same foot differs by rounding only:
             * keep the first (its iteration count is the one reported) */
            if (tr.converged && fabs(tr.dist) < best - eps) {
                best = fabs(tr.dist);
                *r = tr;
            }
            if (sub < 0 && !captured)
                break;
        }
    }
    r->evals = total;
    r->starts = 1 + runs;
}

static int scan_nearest(const sh_shape *s, const sh_proj_index *ix,
                        const double p[3], sh_eval_ws *ev)
{
    int best = -1;
    double bd = INFINITY;
    if (ix) {
        for (int k = 0; k < NV; k++) {
            const double *q = ix->v + 3 * k;
            double dx = q[0] - p[0], dy = q[1] - p[1], dz = q[2] - p[2];
            double d2 = dx * dx + dy * dy + dz * dz;
            if (d2 < bd) {
                bd = d2;
                best = k;
            }
        }
        return best;
    }
    /* no index: evaluate the grid on the fly (as the paper does) */
    double th[8], ph[8];
    sh_surf_point sp[8];
    for (int i = 0; i < NV;) {
        int cnt = 0;
        for (; cnt < 8 && i + cnt < NV; cnt++) {
            th[cnt] = vtheta((i + cnt) / NG);
            ph[cnt] = vphi((i + cnt) % NG);
        }
        sh_shape_eval_batch(s, 0, cnt, th, ph, 0, sp, ev);
        for (int l = 0; l < cnt; l++) {
            double dx = sp[l].x[0] - p[0], dy = sp[l].x[1] - p[1], dz = sp[l].x[2] - p[2];
            double d2 = dx * dx + dy * dy + dz * dz;
            if (d2 < bd) {
                bd = d2;
                best = i + l;
            }
        }
        i += cnt;
    }
    return best;
}

int sh_project_point(const sh_shape *s, const sh_proj_index *ix,
                     const double p[3], const sh_proj_opts *o,
                     sh_proj_result *r, sh_proj_ws *w)
{
    int rc = check_args(s, p, o, w);
    if (rc)
        return rc;
    if (!ix && (o->start != SH_PROJ_START_SCAN || o->global))
        return SH_EUSAGE;
    if (ix && ix->N != s->N)
        return SH_EUSAGE;
    double scale = s->mass.r_max > 0 ? s->mass.r_max : 1.0;
    int v = o->start == SH_PROJ_START_SCAN ? scan_nearest(s, ix, p, w->ev)
                                           : nearest_blocks(ix, p, w->lbc, NULL);
    double t0 = vtheta(v / NG), p0 = vphi(v % NG);
    if (o->method == SH_PROJ_NEWTON) {
        if (ix) {
            const struct vstart *vs = &ix->vs[v];
            newton_local(s, o->start_patch ? ix : NULL, p, vs->chart, vs->t, vs->ph, &vs->sp, PATCH_OF(ix, v, o), vs->terr,
                         o, scale, r, w->ev);
        } else {
            newton_local(s, NULL, p, 0, t0, p0, NULL, NULL, 0, o, scale, r, w->ev);
        }
        r->starts = 1;
        if (ix && o->basin_check && !o->global) {
            if (o->start == SH_PROJ_START_SCAN)
                nearest_blocks(ix, p, w->lbc, NULL);
            basin_check(s, ix, p, o, scale, v, r, w);
        }
        if (ix && o->multi_start)
            multi_start(s, ix, p, o, scale, v, r, w);
    } else {
        r->starts = 1;
        r->evals = r->iter;
        paper_local(s, p, 0, t0, p0, o, r, w->ev);
    }
    int disagree = 0;
    if (o->sign_check || o->global)
        set_sign(s, ix, p, r, w->ev, scale, &disagree);
    if (o->global || (disagree && ix && o->method == SH_PROJ_NEWTON)) {
        /* a sign disagreement proves the local foot is not the global one
         * (the segment p-foot of the global foot never crosses the surface) */
        rc = global_search(s, ix, p, o, r, w);
        if (rc)
            return rc;
    }
    return SH_OK;
}

int sh_project_points(const sh_shape *s, const sh_proj_index *ix, size_t n,
                      const double *p, const sh_proj_opts *o,
                      sh_proj_result *r, int nthreads, sh_status *st)
{
    if (!s || !s->prepared || !o || (!p && n) || (!r && n))
        return sh_status_set(st, SH_EUSAGE, "bad arguments to sh_project_points");
    if (nthreads <= 0)
        nthreads = 0;
    size_t bad = (size_t)-1;
    int badrc = SH_OK, oom = 0;
#pragma omp parallel num_threads(nthreads > 0 ? nthreads : omp_get_max_threads()) if (n > 64)
    {
        sh_proj_ws *w = sh_proj_ws_alloc(s->N);
        size_t mybad = (size_t)-1;
        int myrc = SH_OK;
        if (!w) {
#pragma omp atomic write
            oom = 1;
        }
#pragma omp for schedule(dynamic, 32)
        for (size_t i = 0; i < n; i++) {
            if (!w)
                continue;
            int rc = sh_project_point(s, ix, p + 3 * i, o, r + i, w);
            if (rc && i < mybad) {
                mybad = i;
                myrc = rc;
            }
        }
#pragma omp critical
        {
            if (mybad < bad) {
                bad = mybad;
                badrc = myrc;
            }
        }
        sh_proj_ws_free(w);
    }
    if (oom)
        return sh_status_set(st, SH_ENOMEM, "out of memory for projection workspaces");
    if (bad != (size_t)-1)
        return sh_status_set(st, badrc, "point %zu (%g %g %g): %s", bad,
                             p[3 * bad], p[3 * bad + 1], p[3 * bad + 2],
                             badrc == SH_EINVAL ? "not finite" : "bad options");
    return SH_OK;
}
