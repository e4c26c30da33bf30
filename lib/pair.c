/* Contacts between posed SH-bodies (paper Sec. 4.2): per-shape data, external
 * boxes, 4-parameter Newton on the common-normal equations, multi-region
 * seeding, global closest points and the paper's alternating projections.
 * See shdda/pair.h and docs/CONTACT-PAIRS.md. */
#define _GNU_SOURCE
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "pair_internal.h"

/* ---- small solvers ------------------------------------------------------*/
int sh_pair_chol_solve(int n, const double *H, double lam, const double *g,
                       double *x)
{
    double L[16];
    for (int i = 0; i < n; i++)
        for (int j = 0; j <= i; j++) {
            double s = H[i * n + j] + (i == j ? lam : 0.0);
            for (int k = 0; k < j; k++)
                s -= L[i * 4 + k] * L[j * 4 + k];
            if (i == j) {
                if (!(s > 0))
                    return 0;
                L[i * 4 + i] = sqrt(s);
            } else
                L[i * 4 + j] = s / L[j * 4 + j];
        }
    double y[4];
    for (int i = 0; i < n; i++) {
        double s = -g[i];
        for (int k = 0; k < i; k++)
            s -= L[i * 4 + k] * y[k];
        y[i] = s / L[i * 4 + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = y[i];
        for (int k = i + 1; k < n; k++)
            s -= L[k * 4 + i] * x[k];
        x[i] = s / L[i * 4 + i];
    }
    return 1;
}

int sh_pair_lu_solve(int n, const double *H, const double *g, double *x)
{
    double A[5][6];
    double scale = 0;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            A[i][j] = H[i * n + j];
            scale = fmax(scale, fabs(A[i][j]));
        }
        A[i][n] = -g[i];
    }
    if (!(scale > 0))
        return 0;
    for (int c = 0; c < n; c++) {
        int piv = c;
        for (int r = c + 1; r < n; r++)
            if (fabs(A[r][c]) > fabs(A[piv][c]))
                piv = r;
        if (!(fabs(A[piv][c]) > 1e-14 * scale))
            return 0;
        if (piv != c)
            for (int k = 0; k <= n; k++) {
                double t = A[c][k];
                A[c][k] = A[piv][k];
                A[piv][k] = t;
            }
        for (int r = c + 1; r < n; r++) {
            double f = A[r][c] / A[c][c];
            for (int k = c; k <= n; k++)
                A[r][k] -= f * A[c][k];
        }
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = A[i][n];
        for (int k = i + 1; k < n; k++)
            s -= A[i][k] * x[k];
        x[i] = s / A[i][i];
    }
    return 1;
}

/* ---- evaluation ---------------------------------------------------------*/
void sh_pair_eval_world(const sh_pair_body *b, int chart, double t, double p,
                        int order, wpt *o, sh_eval_ws *ew)
{
    sh_surf_point sp;
    sh_shape_eval(b->shape, chart, t, p, order, &sp, ew);
    double s = b->pose.scale;
    const double *R = b->R;
    body_to_world(b, sp.x, o->x);
#define TR(dst, src) do { double r_[3]; matvec(R, src, r_); \
        dst[0] = s * r_[0]; dst[1] = s * r_[1]; dst[2] = s * r_[2]; } while (0)
    TR(o->xt, sp.xt);
    TR(o->xp, sp.xp);
    if (order >= 2) {
        TR(o->xtt, sp.xtt);
        TR(o->xtp, sp.xtp);
        TR(o->xpp, sp.xpp);
    }
#undef TR
    double c[3];
    v3cross(o->xt, o->xp, c);
    double l = v3norm(c);
    if (l > 0) {
        o->n[0] = c[0] / l;
        o->n[1] = c[1] / l;
        o->n[2] = c[2] / l;
    } else
        o->n[0] = o->n[1] = o->n[2] = 0;
}

void sh_pair_param_norm(int *chart, double *t, double *p)
{
    double tt = *t, pp = *p;
    if (!isfinite(tt) || !isfinite(pp)) {
        tt = M_PI / 2;
        pp = 0;
    }
    tt = fmod(tt, 2.0 * M_PI);
    if (tt < 0)
        tt += 2.0 * M_PI;
    if (tt > M_PI) {
        tt = 2.0 * M_PI - tt;
        pp += M_PI;
    }
    pp = fmod(pp, 2.0 * M_PI);
    if (pp < 0)
        pp += 2.0 * M_PI;
    if (sin(tt) < 0.5) {
        double t2, p2;
        sh_chart_map(*chart, tt, pp, &t2, &p2);
        *chart ^= 1;
        tt = t2;
        pp = p2;
    }
    *t = tt;
    *p = pp;
}

/* Covering radius of a surface patch sampled on an na x ne grid (row
 * major): the largest sample distance to the nearest of the nc corners
 * cid (vertices xv), plus the allowance for the points between samples
 * (the distance is 1-Lipschitz; every point of a sub-cell is within 1.1 x
 * half its longer diagonal of one of its samples). */
static double sampled_cover(const sh_surf_point *sp, int na, int ne, const double *xv, const int *cid, int nc)
{
    double cm = 0, hd = 0;
    for (int q = 0; q < na * ne; q++) {
        double dm = INFINITY;
        for (int k = 0; k < nc; k++)
            dm = fmin(dm, v3dist(sp[q].x, xv + 3 * cid[k]));
        cm = fmax(cm, dm);
        if (q / ne < na - 1 && q % ne < ne - 1) {
            double d1 = v3dist(sp[q].x, sp[q + ne + 1].x), d2 = v3dist(sp[q + 1].x, sp[q + ne].x);
            hd = fmax(hd, 0.5 * fmax(d1, d2));
        }
    }
    return cm + 1.1 * hd;
}

/* ---- per-shape data -----------------------------------------------------*/
sh_pair_shape *sh_pair_shape_alloc(const sh_shape *s, sh_status *st)
{
    if (!s || !s->prepared) {
        sh_status_set(st, SH_EUSAGE, "shape is not prepared");
        return NULL;
    }
    sh_pair_shape *ps = calloc(1, sizeof *ps);
    sh_eval_ws *ew = sh_eval_ws_alloc(s->N);
    double *th = malloc(2 * PNV * sizeof(double));
    sh_surf_point *sp = malloc(PNV * sizeof *sp);
    if (!ps || !ew || !th || !sp)
        goto nomem;
    ps->N = s->N;
    memcpy(ps->c, s->mass.centroid, sizeof ps->c);
    ps->xv = malloc(3 * PNV * sizeof(double));
    ps->nv = malloc(3 * PNV * sizeof(double));
    ps->qf = malloc(9 * PNV * sizeof(double));
    ps->tv = malloc(6 * PNV * sizeof(double));
    if (!ps->xv || !ps->nv || !ps->qf || !ps->tv)
        goto nomem;
    double *ph = th + PNV;
    for (int v = 0; v < PNV; v++)
        vertex_param(v, &th[v], &ph[v]);
    sh_shape_eval_batch(s, 0, PNV, th, ph, 2, sp, ew);
    double rv = 0;
    for (int v = 0; v < PNV; v++) {
        memcpy(ps->xv + 3 * v, sp[v].x, 3 * sizeof(double));
        memcpy(ps->tv + 6 * v, sp[v].xt, 3 * sizeof(double));
        memcpy(ps->tv + 6 * v + 3, sp[v].xp, 3 * sizeof(double));
        sh_surf_normal(&sp[v], ps->nv + 3 * v);
        double E, F, Gm, L, M, Nn, *q = ps->qf + 9 * v;
        sh_surf_fundamental(&sp[v], &E, &F, &Gm, &L, &M, &Nn);
        double det = E * Gm - F * F;
        int i = v / PG;
        if (i < 3 || i > PG - 4 || !(det > 0)) { /* near the poles: plane only */
            memset(q, 0, 9 * sizeof(double));
        } else {
            for (int k = 0; k < 3; k++) {
                q[k] = (Gm * sp[v].xt[k] - F * sp[v].xp[k]) / det;
                q[3 + k] = (E * sp[v].xp[k] - F * sp[v].xt[k]) / det;
            }
            q[6] = L;
            q[7] = 2 * M;
            q[8] = Nn;
        }
        rv = fmax(rv, v3dist(sp[v].x, ps->c));
    }
    /* covering radius: cell centres (the farthest points from the four
     * corners of a grid cell) and the two poles */
    double cov = 0;
    {
        int nq = (PG - 1) * PG;
        for (int q = 0; q < nq; q++) {
            th[q] = (q / PG + 1) * PDT;
            ph[q] = (q % PG + 0.5) * PDP;
        }
        sh_shape_eval_batch(s, 0, nq, th, ph, 0, sp, ew);
        for (int q = 0; q < nq; q++) {
            int i = q / PG, j = q % PG;
            int cs[4] = {i * PG + j, i * PG + (j + 1) % PG, (i + 1) * PG + j,
                         (i + 1) * PG + (j + 1) % PG};
            double dm = INFINITY;
            for (int k = 0; k < 4; k++)
                dm = fmin(dm, v3dist(sp[q].x, ps->xv + 3 * cs[k]));
            cov = fmax(cov, dm);
            rv = fmax(rv, v3dist(sp[q].x, ps->c));
        }
        for (int pole = 0; pole < 2; pole++) {
            sh_surf_point pp;
            sh_shape_eval(s, 0, pole ? M_PI : 0.0, 0.0, 0, &pp, ew);
            int row = pole ? PG - 1 : 0;
            double dm = INFINITY;
            for (int j = 0; j < PG; j++)
                dm = fmin(dm, v3dist(pp.x, ps->xv + 3 * (row * PG + j)));
            cov = fmax(cov, dm);
        }
    }
    /* 1.3: safety for the sampled maximum (the true farthest point of a
     * curved cell is within a few percent of its centre's distance) */
    ps->cover = 1.3 * cov;
    ps->rmax = rv + ps->cover;
    /* coarse subset covering radius: every fine vertex to the nearest of the
     * coarse vertices around it, plus the fine covering radius */
    double covc = 0;
    for (int v = 0; v < PNV; v++) {
        int i = v / PG, j = v % PG;
        int k0 = (i - 2) / 4;
        if (i < 2) k0 = -1;
        double dm = INFINITY;
        for (int kk = k0; kk <= k0 + 1; kk++) {
            if (kk < 0 || kk >= CGT) continue;
            int ci = 2 + 4 * kk;
            for (int l = -1; l <= 1; l++) {
                int cj = (j / 4 + l) * 4;
                if (cj < 0) cj = 64;
                if (cj > 64) cj = 0;
                dm = fmin(dm, v3dist(ps->xv + 3 * v, ps->xv + 3 * (ci * PG + cj)));
            }
        }
        if (i < 2 || i > 62) { /* pole caps: across the pole too */
            int ci = i < 2 ? 2 : 62;
            for (int cj = 0; cj <= 64; cj += 4)
                dm = fmin(dm, v3dist(ps->xv + 3 * v, ps->xv + 3 * (ci * PG + cj)));
        }
        covc = fmax(covc, dm);
    }
    ps->cover_c = covc + ps->cover;
    /* vertex blocks */
    ps->bx = malloc(3 * PNV * sizeof(double));
    ps->bid = malloc(PNV * sizeof(int));
    if (!ps->bx || !ps->bid)
        goto nomem;
    ps->by = ps->bx + PNV;
    ps->bz = ps->bx + 2 * PNV;
    {
        int q = 0;
        for (int bi = 0; bi < 16; bi++)
            for (int bj = 0; bj < 16; bj++) {
                int bk = bi * 16 + bj, i1 = bi == 15 ? PG : 4 * bi + 4, j1 = bj == 15 ? PG : 4 * bj + 4;
                ps->bstart[bk] = q;
                double cm[3] = {0, 0, 0};
                for (int i = 4 * bi; i < i1; i++)
                    for (int j = 4 * bj; j < j1; j++) {
                        int v = i * PG + j;
                        const double *x = ps->xv + 3 * v;
                        ps->bid[q] = v;
                        ps->bx[q] = x[0];
                        ps->by[q] = x[1];
                        ps->bz[q] = x[2];
                        for (int k = 0; k < 3; k++)
                            cm[k] += x[k];
                        q++;
                    }
                int nq = q - ps->bstart[bk];
                double r = 0;
                for (int k = 0; k < 3; k++)
                    cm[k] /= nq;
                for (int t = ps->bstart[bk]; t < q; t++)
                    r = fmax(r, v3dist(cm, ps->xv + 3 * ps->bid[t]));
                memcpy(ps->bsph + 4 * bk, cm, sizeof cm);
                ps->bsph[4 * bk + 3] = r * (1 + 1e-12);
                double nm[3] = {0, 0, 0}, h = 0;
                for (int t = ps->bstart[bk]; t < q; t++)
                    for (int k = 0; k < 3; k++)
                        nm[k] += ps->nv[3 * ps->bid[t] + k];
                double nl = v3norm(nm);
                if (nl > 1e-3 * nq) {
                    for (int k = 0; k < 3; k++)
                        nm[k] /= nl;
                    for (int t = ps->bstart[bk]; t < q; t++) {
                        const double *x = ps->xv + 3 * ps->bid[t];
                        double d[3] = {x[0] - cm[0], x[1] - cm[1], x[2] - cm[2]};
                        h = fmax(h, fabs(v3dot(nm, d)));
                    }
                    /* rounding: the tests' dot product errs by ~1e-15 |x - c|
                     * with |x - c| < r + the search radius, and x (mapped
                     * into this frame) by ~1e-15 |x|; the tests add
                     * 1e-13 x the search radius, this the rest */
                    h = h * (1 + 1e-12) + 1e-14 * (r + v3norm(cm));
                } else {
                    /* no dominant direction: the slab is the sphere */
                    nm[0] = 0, nm[1] = 0, nm[2] = 1;
                    h = 2 * r + 1e-14 * v3norm(cm);
                }
                memcpy(ps->bslab + 4 * bk, nm, sizeof nm);
                ps->bslab[4 * bk + 3] = h;
            }
        ps->bstart[NBLK] = q;
        for (int sb = 0; sb < 16; sb++) {
            int si = sb / 4, sj = sb % 4, nq = 0;
            double cm[3] = {0, 0, 0}, r = 0;
            for (int pass = 0; pass < 2; pass++)
                for (int bi = 4 * si; bi < 4 * si + 4; bi++)
                    for (int bj = 4 * sj; bj < 4 * sj + 4; bj++) {
                        int bk = bi * 16 + bj;
                        for (int t = ps->bstart[bk]; t < ps->bstart[bk + 1]; t++) {
                            const double *x = ps->xv + 3 * ps->bid[t];
                            if (pass == 0) {
                                for (int k = 0; k < 3; k++)
                                    cm[k] += x[k];
                                nq++;
                            } else
                                r = fmax(r, v3dist(cm, x));
                        }
                        if (pass == 0 && bi == 4 * si + 3 && bj == 4 * sj + 3)
                            for (int k = 0; k < 3; k++)
                                cm[k] /= nq;
                    }
            memcpy(ps->ssph + 4 * sb, cm, sizeof cm);
            ps->ssph[4 * sb + 3] = r * (1 + 1e-12);
        }
    }
    /* per-block covering radii.  Each cell (and pole cap) is sampled on a
     * (PCK+1)^2 grid; the distance to the nearest corner is 1-Lipschitz, so
     * its maximum over the cell is at most the sampled maximum plus the
     * largest distance of a point of a sub-cell to that sub-cell's nearest
     * sample, bounded by 1.1 times half its longer diagonal (exact for a
     * flat parallelogram; the 10 % covers the curvature of a sub-cell, a
     * few times smaller than a cell).  A block's radius is the largest over
     * the cells with a corner in it. */
    {
        enum { PCK = 4, PCS = (PCK + 1) * (PCK + 1) };
        for (int b = 0; b < NBLK; b++)
            ps->bcov[b] = 0;
        for (int i = 0; i < PG - 1; i++) {
            int nq = PG * PCS;
            for (int j = 0; j < PG; j++)
                for (int a = 0; a <= PCK; a++)
                    for (int e = 0; e <= PCK; e++) {
                        th[j * PCS + a * (PCK + 1) + e] = (i + 0.5 + (double)a / PCK) * PDT;
                        ph[j * PCS + a * (PCK + 1) + e] = (j + (double)e / PCK) * PDP;
                    }
            sh_shape_eval_batch(s, 0, nq, th, ph, 0, sp, ew);
            for (int j = 0; j < PG; j++) {
                int cs[4] = {i * PG + j, i * PG + (j + 1) % PG, (i + 1) * PG + j,
                             (i + 1) * PG + (j + 1) % PG};
                double cm = sampled_cover(sp + j * PCS, PCK + 1, PCK + 1, ps->xv, cs, 4);
                for (int k = 0; k < 4; k++) {
                    int b = vertex_block(cs[k]);
                    ps->bcov[b] = fmax(ps->bcov[b], cm);
                }
            }
        }
        /* pole caps: rings from the pole (a = 0) to the first (last) row's
         * latitude, to the nearest of that row's vertices, all of which are
         * in the first (last) row of blocks */
        for (int pole = 0; pole < 2; pole++) {
            enum { NE = 2 * PG };
            int row = pole ? PG - 1 : 0, nq = 0;
            for (int a = 0; a <= PCK; a++)
                for (int e = 0; e <= NE; e++) {
                    double t = (double)a / PCK * 0.5 * PDT;
                    th[nq] = pole ? M_PI - t : t;
                    ph[nq++] = e * (2.0 * M_PI / NE);
                }
            sh_shape_eval_batch(s, 0, nq, th, ph, 0, sp, ew);
            int rid[PG];
            for (int j = 0; j < PG; j++)
                rid[j] = row * PG + j;
            double cm = sampled_cover(sp, PCK + 1, NE + 1, ps->xv, rid, PG);
            for (int bj = 0; bj < 16; bj++) {
                int b = (pole ? 15 : 0) * 16 + bj;
                ps->bcov[b] = fmax(ps->bcov[b], cm);
            }
        }
        for (int sb = 0; sb < 16; sb++)
            ps->scov[sb] = 0;
        for (int b = 0; b < NBLK; b++) {
            int sb = (b / 16 / 4) * 4 + (b % 16) / 4;
            ps->scov[sb] = fmax(ps->scov[sb], ps->bcov[b]);
            ps->bcov_max = fmax(ps->bcov_max, ps->bcov[b]);
        }
        for (int sq = 0; sq < 16; sq++)
            for (int qbk = 0; qbk < 16; qbk++) {
                int b = (4 * (sq / 4) + qbk / 4) * 16 + 4 * (sq % 4) + qbk % 4;
                for (int c = 0; c < 3; c++)
                    ps->sbs[sq][c][qbk] = ps->bsph[4 * b + c];
                ps->sbs[sq][3][qbk] = ps->bcov[b] + ps->bsph[4 * b + 3];
                ps->sbs[sq][4][qbk] = ps->bcov[b];
                for (int c = 0; c < 3; c++)
                    ps->sbs[sq][5 + c][qbk] = ps->bslab[4 * b + c];
                ps->sbs[sq][8][qbk] = ps->bslab[4 * b + 3];
            }
    }
    /* support cube map: h(p) <= max_v p.(x_v - c) + cover |p| */
    for (int f = 0; f < 6; f++) {
        int a = f / 2, b = (a + 1) % 3, cc = (a + 2) % 3;
        double sg = (f % 2) ? -1.0 : 1.0;
        for (int i = 0; i <= SUPK; i++)
            for (int k = 0; k <= SUPK; k++) {
                double d[3];
                d[a] = sg;
                d[b] = -1.0 + 2.0 * i / SUPK;
                d[cc] = -1.0 + 2.0 * k / SUPK;
                double m = -INFINITY;
                for (int v = 0; v < PNV; v++) {
                    const double *x = ps->xv + 3 * v;
                    double e = d[0] * (x[0] - ps->c[0]) + d[1] * (x[1] - ps->c[1]) +
                               d[2] * (x[2] - ps->c[2]);
                    if (e > m) m = e;
                }
                ps->sup[(f * (SUPK + 1) + i) * (SUPK + 1) + k] = m + ps->cover * v3norm(d);
            }
    }
    free(th);
    free(sp);
    sh_eval_ws_free(ew);
    return ps;
nomem:
    free(th);
    free(sp);
    sh_eval_ws_free(ew);
    sh_pair_shape_free(ps);
    sh_status_set(st, SH_ENOMEM, "out of memory for contact data of degree %d", s->N);
    return NULL;
}

void sh_pair_shape_free(sh_pair_shape *ps)
{
    if (!ps)
        return;
    free(ps->xv);
    free(ps->nv);
    free(ps->qf);
    free(ps->tv);
    free(ps->bx);
    free(ps->bid);
    free(ps);
}

double sh_pair_shape_cover(const sh_pair_shape *ps) { return ps->cover; }

/* Sublinearity of the support function: for d = sum lam_i p_i, lam >= 0,
 * h(d) <= sum lam_i h(p_i); the p_i are the cube-map grid points. */
double sh_pair_support(const sh_pair_shape *ps, const double d[3])
{
    int a = 0;
    if (fabs(d[1]) > fabs(d[a])) a = 1;
    if (fabs(d[2]) > fabs(d[a])) a = 2;
    double da = fabs(d[a]);
    if (!(da > 0))
        return 0;
    int f = 2 * a + (d[a] < 0);
    int b = (a + 1) % 3, c = (a + 2) % 3;
    double fu = (d[b] / da + 1.0) * 0.5 * SUPK, fv = (d[c] / da + 1.0) * 0.5 * SUPK;
    int i = (int)floor(fu), k = (int)floor(fv);
    if (i < 0) i = 0;
    if (i > SUPK - 1) i = SUPK - 1;
    if (k < 0) k = 0;
    if (k > SUPK - 1) k = SUPK - 1;
    double al = fu - i, be = fv - k;
    const double *S = ps->sup + (size_t)f * (SUPK + 1) * (SUPK + 1);
#define SV(ii, kk) S[(ii) * (SUPK + 1) + (kk)]
    double h;
    if (al + be <= 1.0)
        h = (1 - al - be) * SV(i, k) + al * SV(i + 1, k) + be * SV(i, k + 1);
    else
        h = (al + be - 1) * SV(i + 1, k + 1) + (1 - be) * SV(i + 1, k) + (1 - al) * SV(i, k + 1);
#undef SV
    return da * h;
}

/* ---- bodies, broad phase -----------------------------------------------*/
int sh_pair_body_set(sh_pair_body *b, const sh_shape *s,
                     const sh_pair_shape *ps, const sh_pose *p, sh_status *st)
{
    if (!b || !s || !ps || !p)
        return sh_status_set(st, SH_EUSAGE, "missing body, shape or pose");
    for (int k = 0; k < 3; k++)
        if (!isfinite(p->pos[k]))
            return sh_status_set(st, SH_EINVAL, "pose position %c is not finite (%g)", "xyz"[k], p->pos[k]);
    double qn = 0;
    for (int k = 0; k < 4; k++) {
        if (!isfinite(p->q[k]))
            return sh_status_set(st, SH_EINVAL, "pose quaternion component %d is not finite (%g)", k, p->q[k]);
        qn += p->q[k] * p->q[k];
    }
    if (!(qn > 0))
        return sh_status_set(st, SH_EINVAL, "pose quaternion is zero");
    if (!(p->scale > 0) || !isfinite(p->scale))
        return sh_status_set(st, SH_EINVAL, "pose scale %g is not positive", p->scale);
    b->shape = s;
    b->ps = ps;
    b->pose = *p;
    sh_quat_to_mat(p->q, b->R);
    b->radius = p->scale * ps->rmax;
    for (int k = 0; k < 3; k++) {
        const double *row = b->R + 3 * k;
        double m[3] = {-row[0], -row[1], -row[2]};
        b->box[2 * k] = p->pos[k] - p->scale * sh_pair_support(ps, m);
        b->box[2 * k + 1] = p->pos[k] + p->scale * sh_pair_support(ps, row);
    }
    return SH_OK;
}

int sh_pair_eob(const sh_pair_body *A, const sh_pair_body *B, double grow,
                double eob[6])
{
    double e[6];
    for (int k = 0; k < 3; k++) {
        e[2 * k] = fmax(A->box[2 * k], B->box[2 * k]) - grow;
        e[2 * k + 1] = fmin(A->box[2 * k + 1], B->box[2 * k + 1]) + grow;
        if (!(e[2 * k + 1] > e[2 * k]))
            return 0;
    }
    if (eob)
        memcpy(eob, e, sizeof e);
    return 1;
}

void sh_pair_opts_default(sh_pair_opts *o, double size)
{
    memset(o, 0, sizeof *o);
    o->d_contact = 0.01 * size;
    o->d_overlap = 1e-9 * size;
    o->max_pen = 0.05 * size;
    o->tol = 1e-9;
    o->max_iter = 40;
    o->method = SH_PAIR_NEWTON;
    o->both_sides = 0;
}

/* ---- workspace ----------------------------------------------------------*/
sh_pair_ws *sh_pair_ws_alloc(int N)
{
    sh_pair_ws *w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    w->N = N;
    w->ew = sh_eval_ws_alloc(N);
    w->pw = sh_proj_ws_alloc(N);
    if (!w->ew || !w->pw) {
        sh_pair_ws_free(w);
        return NULL;
    }
    return w;
}

void sh_pair_ws_free(sh_pair_ws *w)
{
    if (!w)
        return;
    sh_eval_ws_free(w->ew);
    sh_proj_ws_free(w->pw);
    free(w);
}

void sh_pair_ws_warm_stats(const sh_pair_ws *w, int *runs, int *found)
{
    if (runs) *runs = w ? w->warm_runs : 0;
    if (found) *found = w ? w->warm_found : 0;
}

static unsigned next_gen(sh_pair_ws *w)
{
    if (++w->gen == 0) {
        memset(w->stamp, 0, sizeof w->stamp);
        memset(w->sstamp, 0, sizeof w->sstamp);
        memset(w->qcand, 0, sizeof w->qcand);
        w->gen = 1;
    }
    return w->gen;
}

/* ---- 4-parameter Newton -------------------------------------------------*/
typedef struct nstate {
    int ca, cb;
    double u[4];        /* tA, pA, tB, pB */
    wpt A, B;
    double r[3], f, g[4], H[16];
} nstate;

/* r, f, g and H from the evaluated points s->A, s->B */
static void nstate_derive(nstate *s)
{
    for (int k = 0; k < 3; k++)
        s->r[k] = s->A.x[k] - s->B.x[k];
    s->f = 0.5 * v3dot(s->r, s->r);
    const double *JA[2] = {s->A.xt, s->A.xp}, *JB[2] = {s->B.xt, s->B.xp};
    s->g[0] = v3dot(JA[0], s->r);
    s->g[1] = v3dot(JA[1], s->r);
    s->g[2] = -v3dot(JB[0], s->r);
    s->g[3] = -v3dot(JB[1], s->r);
    double *H = s->H;
    H[0] = v3dot(JA[0], JA[0]) + v3dot(s->r, s->A.xtt);
    H[1] = v3dot(JA[0], JA[1]) + v3dot(s->r, s->A.xtp);
    H[5] = v3dot(JA[1], JA[1]) + v3dot(s->r, s->A.xpp);
    H[10] = v3dot(JB[0], JB[0]) - v3dot(s->r, s->B.xtt);
    H[11] = v3dot(JB[0], JB[1]) - v3dot(s->r, s->B.xtp);
    H[15] = v3dot(JB[1], JB[1]) - v3dot(s->r, s->B.xpp);
    H[2] = -v3dot(JA[0], JB[0]);
    H[3] = -v3dot(JA[0], JB[1]);
    H[6] = -v3dot(JA[1], JB[0]);
    H[7] = -v3dot(JA[1], JB[1]);
    H[4] = H[1];
    H[14] = H[11];
    H[8] = H[2];
    H[12] = H[3];
    H[9] = H[6];
    H[13] = H[7];
}

static void nstate_eval(const sh_pair_body *A, const sh_pair_body *B, nstate *s,
                        sh_eval_ws *ew)
{
    sh_pair_eval_world(A, s->ca, s->u[0], s->u[1], 2, &s->A, ew);
    sh_pair_eval_world(B, s->cb, s->u[2], s->u[3], 2, &s->B, ew);
    nstate_derive(s);
}

static double gnorm2(const nstate *s)
{
    return s->g[0] * s->g[0] + s->g[1] * s->g[1] + s->g[2] * s->g[2] + s->g[3] * s->g[3];
}

/* Capture: a run from a seed whose iterate has both points within
 * sqrt(cw->cap_r2) of a contact already found (cw->cap[0 .. ncap-1],
 * converged ones) is converging to it; the run stops with *conv = 3 and the
 * seed is dropped (see sh_pair_contacts).  cw NULL: no capture. */
static int captured(const sh_pair_ws *cw, const nstate *t)
{
    if (!cw)
        return 0;
    for (int r = 0; r < cw->ncap; r++) {
        const sh_pair_contact *c = &cw->cap[r];
        if (c->converged && v3dist2(t->A.x, c->a) <= cw->cap_r2 && v3dist2(t->B.x, c->b) <= cw->cap_r2)
            return 1;
    }
    return 0;
}

/* mode 0: minimise f (separated); mode 1: solve grad f = 0 (penetrating).
 * Returns iterations; *conv set: 1 converged, 0 not, 3 captured (cw: see
 * captured()).  handover (mode 0):
 * *conv = 2 and an early return when the run shows linear convergence (two
 * accepted full steps in a row each more than 0.5 times the one before, below
 * 0.02 rad).  Near touching the separation is quadratic in the tangential
 * offset, |a - b|^2 quartic, and the distance Newton only halves the distance
 * per step (17-23 iterations at gap 1e-6 on bench_pair); the caller goes on
 * with the common-normal Newton, which converges quadratically at any gap,
 * and comes back here if that fails. */
static int newton4(const sh_pair_body *A, const sh_pair_body *B, int mode,
                   nstate *s, const sh_pair_opts *o, int *conv, int handover, const sh_pair_ws *cw,
                   sh_eval_ws *ew)
{
    sh_pair_param_norm(&s->ca, &s->u[0], &s->u[1]);
    sh_pair_param_norm(&s->cb, &s->u[2], &s->u[3]);
    nstate_eval(A, B, s, ew);
    double delta = 0.5; /* trust radius, rad (max norm) */
    double sprev = -1;
    int it, nlin = 0;
    *conv = 0;
    for (it = 1; it <= o->max_iter; it++) {
        double d[4];
        int ok = 0;
        if (mode == 0) {
            double tr = fabs(s->H[0]) + fabs(s->H[5]) + fabs(s->H[10]) + fabs(s->H[15]);
            double lam = 0;
            for (int k = 0; k < 30 && !ok; k++) {
                ok = sh_pair_chol_solve(4, s->H, lam, s->g, d);
                lam = lam ? lam * 10 : 1e-10 * tr;
            }
        } else {
            ok = sh_pair_lu_solve(4, s->H, s->g, d);
        }
        if (!ok) {
            double tr = fabs(s->H[0]) + fabs(s->H[5]) + fabs(s->H[10]) + fabs(s->H[15]) + 1e-300;
            for (int k = 0; k < 4; k++)
                d[k] = -s->g[k] * 4.0 / tr;
        }
        double sn = 0;
        for (int k = 0; k < 4; k++)
            sn = fmax(sn, fabs(d[k]));
        if (!isfinite(sn))
            break;
        int full = sn <= delta;
        if (!full) {
            for (int k = 0; k < 4; k++)
                d[k] *= delta / sn;
            sn = delta;
        }
        nstate t = *s;
        for (int k = 0; k < 4; k++)
            t.u[k] += d[k];
        sh_pair_param_norm(&t.ca, &t.u[0], &t.u[1]);
        sh_pair_param_norm(&t.cb, &t.u[2], &t.u[3]);
        nstate_eval(A, B, &t, ew);
        int accept;
        if (mode == 0) {
            double gd = 0;
            for (int k = 0; k < 4; k++)
                gd += s->g[k] * d[k];
            accept = t.f <= s->f + 1e-4 * fmin(gd, 0.0) || (sn <= o->tol && t.f <= s->f * (1 + 1e-12));
        } else {
            accept = gnorm2(&t) < gnorm2(s) || (sn <= o->tol && gnorm2(&t) <= 4 * gnorm2(s));
        }
        if (accept) {
            *s = t;
            if (sn <= o->tol) {
                *conv = 1;
                break;
            }
            if (captured(cw, s)) {
                *conv = 3;
                break;
            }
            if (handover && mode == 0 && full) {
                nlin = sprev > 0 && sn > 0.5 * sprev && sn < 0.02 ? nlin + 1 : 0;
                if (nlin >= 2) {
                    *conv = 2;
                    break;
                }
            }
            sprev = full ? sn : -1;
            delta = fmin(1.0, fmax(delta, 4 * sn));
        } else {
            sprev = -1;
            nlin = 0;
            delta = 0.25 * sn;
            if (delta < 1e-3 * o->tol) {
                /* no progress possible: converged if already stationary */
                *conv = sn <= o->tol;
                break;
            }
        }
    }
    if (it > o->max_iter)
        it = o->max_iter;
    return it;
}

/* Signed common-normal system, unknowns (tA, pA, tB, pB, s):
 *   F0..2 = X_B - X_A - s n_A = 0,  F3 = n_A . B_t = 0,  F4 = n_A . B_p = 0.
 * Its solutions are the contacts with signed gap s, isolated through
 * touching and penetration (an intersection point a = b is no solution
 * unless the surfaces are tangent there).  Newton with |F|^2 backtracking. */
static double c5_resid(const nstate *st, double sgap, double F[5], double Jm[25])
{
    const wpt *a = &st->A, *b = &st->B;
    const double *n = a->n;
    double m[3], mt[3], mp[3], c1[3], c2[3];
    v3cross(a->xt, a->xp, m);
    double ml = v3norm(m);
    v3cross(a->xtt, a->xp, c1);
    v3cross(a->xt, a->xtp, c2);
    for (int k = 0; k < 3; k++) mt[k] = c1[k] + c2[k];
    v3cross(a->xtp, a->xp, c1);
    v3cross(a->xt, a->xpp, c2);
    for (int k = 0; k < 3; k++) mp[k] = c1[k] + c2[k];
    double nt[3], np[3], dt = v3dot(n, mt), dp = v3dot(n, mp);
    for (int k = 0; k < 3; k++) {
        nt[k] = (mt[k] - n[k] * dt) / ml;
        np[k] = (mp[k] - n[k] * dp) / ml;
    }
    double f2 = 0;
    for (int k = 0; k < 3; k++) {
        F[k] = b->x[k] - a->x[k] - sgap * n[k];
        f2 += F[k] * F[k];
    }
    F[3] = v3dot(n, b->xt);
    F[4] = v3dot(n, b->xp);
    f2 += F[3] * F[3] + F[4] * F[4];
    if (Jm) {
        for (int k = 0; k < 3; k++) {
            Jm[k * 5 + 0] = -a->xt[k] - sgap * nt[k];
            Jm[k * 5 + 1] = -a->xp[k] - sgap * np[k];
            Jm[k * 5 + 2] = b->xt[k];
            Jm[k * 5 + 3] = b->xp[k];
            Jm[k * 5 + 4] = -n[k];
        }
        Jm[15] = v3dot(nt, b->xt);
        Jm[16] = v3dot(np, b->xt);
        Jm[17] = v3dot(n, b->xtt);
        Jm[18] = v3dot(n, b->xtp);
        Jm[19] = 0;
        Jm[20] = v3dot(nt, b->xp);
        Jm[21] = v3dot(np, b->xp);
        Jm[22] = v3dot(n, b->xtp);
        Jm[23] = v3dot(n, b->xpp);
        Jm[24] = 0;
    }
    return f2;
}

static double c5_eval(const sh_pair_body *A, const sh_pair_body *B, nstate *st, double sgap,
                      double F[5], double Jm[25], sh_eval_ws *ew)
{
    sh_pair_eval_world(A, st->ca, st->u[0], st->u[1], 2, &st->A, ew);
    sh_pair_eval_world(B, st->cb, st->u[2], st->u[3], 2, &st->B, ew);
    return c5_resid(st, sgap, F, Jm);
}

#define NEWTON5_STALL 6

static int newton5(const sh_pair_body *A, const sh_pair_body *B, nstate *s,
                   const sh_pair_opts *o, int *conv, const sh_pair_ws *cw, sh_eval_ws *ew)
{
    sh_pair_param_norm(&s->ca, &s->u[0], &s->u[1]);
    sh_pair_param_norm(&s->cb, &s->u[2], &s->u[3]);
    double F[5], Jm[25];
    /* the start's gap along A's normal from the same (second-order)
     * evaluation that the system's residual and Jacobian use */
    sh_pair_eval_world(A, s->ca, s->u[0], s->u[1], 2, &s->A, ew);
    sh_pair_eval_world(B, s->cb, s->u[2], s->u[3], 2, &s->B, ew);
    double d0[3] = {s->B.x[0] - s->A.x[0], s->B.x[1] - s->A.x[1], s->B.x[2] - s->A.x[2]};
    double sg = v3dot(d0, s->A.n);
    double f2 = c5_resid(s, sg, F, Jm);
    double size = fmax(A->radius, B->radius), delta = 0.5;
    /* Stagnation: |F|^2 not quartered within NEWTON5_STALL iterations ends
     * the run unconverged (a non-root minimum of the merit: on bench_pair at
     * gap 1e-4, 21 of 528 runs sat at a constant |F| of 1e-2..0.3 until the
     * 40-iteration cap, a fifth of all the runs' iterations, and a few
     * "converged" there by a vanishing trust region, which the certificate
     * then rejected); the callers fall back on the distance Newton and the
     * nested minimisation as before.  Quadratic stop: after two full accepted
     * steps with |d_k| <= 0.1 |d_k-1|, the next step would be about
     * (|d_k| / |d_k-1|^2) |d_k|^2; when that is at most 1e-3 tol the current
     * point is the solution to it, and the confirming step (one more
     * evaluation of both bodies) is skipped: typically steps 1e-2, 5e-4,
     * 4e-7 then stop, instead of a fourth of 1e-13.  Together -10.5 % of
     * sh_pair_contacts' instructions, the same contacts (bench_pair). */
    double fref = f2, sprev = -1;
    int since = 0;
    int it;
    *conv = 0;
    for (it = 1; it <= o->max_iter; it++) {
        double d[5];
        if (!sh_pair_lu_solve(5, Jm, F, d))
            break;
        double sn = 0;
        for (int k = 0; k < 4; k++)
            sn = fmax(sn, fabs(d[k]));
        sn = fmax(sn, fabs(d[4]) / size);
        if (!isfinite(sn))
            break;
        int full = sn <= delta;
        if (!full) {
            for (int k = 0; k < 5; k++)
                d[k] *= delta / sn;
            sn = delta;
        }
        nstate t = *s;
        for (int k = 0; k < 4; k++)
            t.u[k] += d[k];
        double tsg = sg + d[4];
        sh_pair_param_norm(&t.ca, &t.u[0], &t.u[1]);
        sh_pair_param_norm(&t.cb, &t.u[2], &t.u[3]);
        double tF[5], tJ[25];
        double tf2 = c5_eval(A, B, &t, tsg, tF, tJ, ew);
        if (tf2 < f2 || (sn <= o->tol && tf2 <= 4 * f2 + 1e-30 * size * size)) {
            *s = t;
            sg = tsg;
            f2 = tf2;
            memcpy(F, tF, sizeof F);
            memcpy(Jm, tJ, sizeof Jm);
            if (sn <= o->tol) {
                *conv = 1;
                break;
            }
            if (full && sprev > 0 && sn <= 0.1 * sprev && sn * sn * sn <= 1e-3 * o->tol * sprev * sprev) {
                *conv = 1;
                break;
            }
            if (captured(cw, s)) {
                *conv = 3;
                break;
            }
            sprev = full ? sn : -1;
            delta = fmin(1.0, fmax(delta, 4 * sn));
        } else {
            sprev = -1;
            delta = 0.25 * sn;
            if (delta < 1e-3 * o->tol) {
                *conv = sn <= o->tol;
                break;
            }
        }
        if (f2 <= 0.25 * fref) {
            fref = f2;
            since = 0;
        } else if (++since >= NEWTON5_STALL) {
            break;
        }
    }
    if (it > o->max_iter)
        it = o->max_iter;
    /* s->r etc. for fill_contact */
    return it;
}

static void fill_contact(const nstate *s, int iters, int conv, sh_pair_contact *c)
{
    /* every byte defined (the padding too): equal contacts compare equal
     * bytewise at any thread count */
    memset(c, 0, sizeof *c);
    memcpy(c->a, s->A.x, sizeof c->a);
    memcpy(c->b, s->B.x, sizeof c->b);
    double n[3];
    for (int k = 0; k < 3; k++)
        n[k] = s->B.n[k] - s->A.n[k];
    double l = v3norm(n);
    if (l > 0)
        for (int k = 0; k < 3; k++)
            c->n[k] = n[k] / l;
    else
        memcpy(c->n, s->B.n, sizeof c->n);
    double ab[3];
    for (int k = 0; k < 3; k++) {
        ab[k] = c->a[k] - c->b[k];
        c->mid[k] = 0.5 * (c->a[k] + c->b[k]);
    }
    c->gap = v3dot(ab, c->n);
    c->ta = s->u[0];
    c->pa = s->u[1];
    c->tb = s->u[2];
    c->pb = s->u[3];
    c->chart_a = s->ca;
    c->chart_b = s->cb;
    c->feature = 0;
    c->iter = iters;
    double x1[3], x2[3];
    v3cross(ab, s->A.n, x1);
    v3cross(ab, s->B.n, x2);
    c->grad = fmax(v3norm(x1), v3norm(x2));
    /* a contact needs facing normals */
    c->converged = conv && v3dot(s->A.n, s->B.n) < -0.5;
}

/* A converged contact is a common-normal pair: its certificate (the
 * tangential residual |(a - b) x n|, fill_contact) is at rounding level,
 * about 1e-15 size after the Newtons' 1e-9 rad steps (error ~ step^2) and
 * below 1e-11 size after the nested minimisation.  A run that "converged"
 * by stagnating (a tiny accepted step) away from a stationary pair has a
 * residual of the order of its gap and reports a meaningless gap: in a
 * 10,000-grain drop (bench_dda, step 917) such a run claimed a 0.29 m
 * overlap of two grains 1.3e-6 m apart, and the position correction threw
 * them 0.13 m apart.  1e-8 size rejects it with 3 orders of margin above
 * the nested tolerance. */
#define PAIR_CERT_TOL 1e-8

/* clears c->converged when c's certificate is above PAIR_CERT_TOL size */
static void cert_check(const sh_pair_body *A, const sh_pair_body *B, sh_pair_contact *c)
{
    if (c->converged && !(c->grad <= PAIR_CERT_TOL * fmax(A->radius, B->radius)))
        c->converged = 0;
}

int sh_pair_refine(const sh_pair_body *A, const sh_pair_body *B,
                   const sh_pair_opts *o, sh_pair_contact *c, sh_pair_ws *w)
{
    nstate s;
    s.ca = c->chart_a;
    s.cb = c->chart_b;
    s.u[0] = c->ta;
    s.u[1] = c->pa;
    s.u[2] = c->tb;
    s.u[3] = c->pb;
    int conv;
    nstate s0 = s;
    int it = newton5(A, B, &s, o, &conv, NULL, w->ew);
    fill_contact(&s, it, conv, c);
    cert_check(A, B, c);
    if (c->converged)
        return SH_OK;
    s = s0;
    it += newton4(A, B, 0, &s, o, &conv, 0, NULL, w->ew);
    fill_contact(&s, it, conv, c);
    cert_check(A, B, c);
    return SH_OK;
}

/* ---- candidate vertices -------------------------------------------------*/
static int in_box(const double box[6], const double x[3])
{
    return x[0] >= box[0] && x[0] <= box[1] && x[1] >= box[2] && x[1] <= box[3] &&
           x[2] >= box[4] && x[2] <= box[5];
}

/* Interpolant seeds: a vertex that fails the discrete-minimum test by at most
 * NEARLOCAL_RT x rtol is tested by the quadratic through its 3 x 3 values
 * (1000-pair brute-force checks, 6 seeds: 20 finds every reference contact,
 * 5 misses 2 of them; +2.5 % instructions in sh_pair_contacts). */
#define NEARLOCAL_RT 20
typedef struct seed {
    double val;
    int v, nb;
    int weak;       /* from the interpolant rule (skipped near a contact) */
    double t, p;    /* start parameters on v's body (chart 0) */
} seed;

static int seed_cmp(const void *a, const void *b)
{
    const seed *x = a, *y = b;
    return (x->val > y->val) - (x->val < y->val);
}
static int contact_cmp(const void *a, const void *b)
{
    const sh_pair_contact *x = a, *y = b;
    if (x->gap != y->gap)
        return (x->gap > y->gap) - (x->gap < y->gap);
    /* a total order: a kink's two contacts can have equal gaps */
    for (int k = 0; k < 3; k++)
        if (x->b[k] != y->b[k])
            return (x->b[k] > y->b[k]) - (x->b[k] < y->b[k]);
    return 0;
}

/* Nearest vertex of Q's block b to the Q-frame point x if closer than
 * sqrt(*best): its id (and *best updated), else -1.  A vectorised pass
 * finds whether the block holds a closer vertex; only then a scalar pass
 * finds which (its distances are the decision: the first pass may differ
 * from it in the last bit where the compiler contracts differently). */
static inline int pair_block_nearest(const sh_pair_shape *qs, int b, double x0, double x1, double x2,
                                     double *best)
{
    int q0 = qs->bstart[b], n = qs->bstart[b + 1] - q0;
    const double *X = qs->bx + q0, *Y = qs->by + q0, *Z = qs->bz + q0;
    double mn = *best, d[BMAXV];
#pragma omp simd reduction(min : mn)
    for (int u = 0; u < n; u++) {
        double fx = X[u] - x0, fy = Y[u] - x1, fz = Z[u] - x2;
        d[u] = fx * fx + fy * fy + fz * fz;
        mn = d[u] < mn ? d[u] : mn;
    }
    if (!(mn < *best))
        return -1;
    /* the first vertex at the minimum of the stored distances (the
     * decision uses the values the minimum was taken over) */
    int iu = 0;
    while (iu < n - 1 && !(d[iu] == mn))
        iu++;
    *best = mn;
    return qs->bid[q0 + iu];
}

/* Seeds from P's side against Q: signed tangent-plane distance of P's
 * candidate vertices to Q's nearest vertex, then each connected close
 * region's minimum and every local minimum.  rho (world) bounds the
 * overlap box; d0 = max(d_contact, max_pen) sets the search radius with
 * the block covering radii.  Returns the number of seeds. */
__attribute__((noinline)) static int side_seeds(const sh_pair_body *P, const sh_pair_body *Q, double rho, double d0,
                      sh_pair_ws *w, seed *sd, int maxsd)
{
    unsigned gen = next_gen(w);
    double box[6];
    for (int k = 0; k < 3; k++) {
        box[2 * k] = fmax(P->box[2 * k], Q->box[2 * k] - rho);
        box[2 * k + 1] = fmin(P->box[2 * k + 1], Q->box[2 * k + 1] + rho);
        if (!(box[2 * k + 1] >= box[2 * k]))
            return 0;
    }
    /* P's body frame -> Q's body frame: x_Q = M x_P + t */
    const sh_pair_shape *pps = P->ps, *qs = Q->ps;
    double k = P->pose.scale / Q->pose.scale, iq = 1.0 / Q->pose.scale, M[9], t[3], dp[3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            M[3 * i + j] = k * (Q->R[i] * P->R[j] + Q->R[3 + i] * P->R[3 + j] + Q->R[6 + i] * P->R[6 + j]);
    for (int i = 0; i < 3; i++)
        dp[i] = P->pose.pos[i] - Q->pose.pos[i];
    for (int i = 0; i < 3; i++)
        t[i] = qs->c[i] + iq * (Q->R[i] * dp[0] + Q->R[3 + i] * dp[1] + Q->R[6 + i] * dp[2]) -
               (M[3 * i] * pps->c[0] + M[3 * i + 1] * pps->c[1] + M[3 * i + 2] * pps->c[2]);
#define XQ(x, y) do { y[0] = M[0] * x[0] + M[1] * x[1] + M[2] * x[2] + t[0]; \
        y[1] = M[3] * x[0] + M[4] * x[1] + M[5] * x[2] + t[1]; \
        y[2] = M[6] * x[0] + M[7] * x[1] + M[8] * x[2] + t[2]; } while (0)
    /* search radius, Q body units: d0 plus the two blocks' covering radii
     * (a vertex within bcov of a contact point with gap < d0 has a vertex of
     * the other body within this distance) */
    double rd = d0 * iq;
    /* super-block pairs (4 x 4 blocks each) by their bounding spheres */
    double scq[4 * 16];
    for (int sp = 0; sp < 16; sp++) {
        XQ((pps->ssph + 4 * sp), (scq + 4 * sp));
        scq[4 * sp + 3] = k * pps->ssph[4 * sp + 3];
    }
    int cnt = 0;
    for (int sp = 0; sp < 16; sp++) {
        const double *cs = scq + 4 * sp;
        int sq_ok[16], nsq = 0;
        for (int sq = 0; sq < 16; sq++) {
            const double *c = qs->ssph + 4 * sq;
            double dx = c[0] - cs[0], dy = c[1] - cs[1], dz = c[2] - cs[2];
            double r = rd + k * pps->scov[sp] + qs->scov[sq] + cs[3] + c[3];
            if (dx * dx + dy * dy + dz * dz <= r * r)
                sq_ok[nsq++] = sq;
        }
        if (!nsq)
            continue;
        for (int pbk = 0; pbk < 16; pbk++) {
            int pb = (4 * (sp / 4) + pbk / 4) * 16 + 4 * (sp % 4) + pbk % 4;
            double cb[3], rp = k * pps->bsph[4 * pb + 3], rbp = rd + k * pps->bcov[pb], qcm = 0;
            XQ((pps->bsph + 4 * pb), cb);
            /* Q blocks within d0 + both blocks' covering radii of this block
             * (sphere bound), then those whose slab lies within the vertex
             * search radius rb = rbp + qcm (qcm from the sphere pass, so the
             * slab culls only blocks that hold no vertex within rb of this
             * block's vertices: the candidates stay those of the sphere
             * pass) */
            int ns = 0;
            for (int qq = 0; qq < nsq; qq++) {
                int sq = sq_ok[qq];
                const double *c = qs->ssph + 4 * sq;
                double dx = c[0] - cb[0], dy = c[1] - cb[1], dz = c[2] - cb[2];
                double r = rbp + qs->scov[sq] + rp + c[3];
                if (dx * dx + dy * dy + dz * dz > r * r)
                    continue;
                /* the super-block's 16 blocks in one vector pass, then the
                 * survivors in order */
                const double (*sbs)[16] = qs->sbs[sq];
                const double rpp = rbp + rp;
                long long in[16];   /* 64-bit lanes: the pass vectorises */
                double hx[16];      /* distance to the slab's mid-plane less h */
#pragma omp simd
                for (int qbk = 0; qbk < 16; qbk++) {
                    double ex = sbs[0][qbk] - cb[0], ey = sbs[1][qbk] - cb[1], ez = sbs[2][qbk] - cb[2];
                    double rr = rpp + sbs[3][qbk];
                    hx[qbk] = fabs(ex * sbs[5][qbk] + ey * sbs[6][qbk] + ez * sbs[7][qbk]) - sbs[8][qbk];
                    in[qbk] = ex * ex + ey * ey + ez * ez <= rr * rr;
                }
                for (int qbk = 0; qbk < 16; qbk++) {
                    if (!in[qbk])
                        continue;
                    w->qlb[ns] = hx[qbk];
                    w->qsel[ns++] = (4 * (sq / 4) + qbk / 4) * 16 + 4 * (sq % 4) + qbk % 4;
                    qcm = qcm > sbs[4][qbk] ? qcm : sbs[4][qbk];
                }
            }
        /* the slab cull (a P vertex lies within rp of cb, a block vertex
         * within h of its mid-plane: none within rb if the plane is farther
         * than rp + rb; relative slack for the rounding of the distance),
         * and the kept blocks' spheres and slabs as arrays (one vector pass
         * per vertex tests them all) */
        double *scx = w->qsx, *scy = w->qsx + NBLK, *scz = w->qsx + 2 * NBLK, *scr = w->qsx + 3 * NBLK;
        double *snx = w->qsx + 4 * NBLK, *sny = w->qsx + 5 * NBLK, *snz = w->qsx + 6 * NBLK,
               *snh = w->qsx + 7 * NBLK;
        const double lim = (rbp + rp + qcm) * (1 + 1e-13);
        int m = 0;
        for (int q = 0; q < ns; q++) {
            if (!(w->qlb[q] <= lim))
                continue;
            const double *c = qs->bsph + 4 * w->qsel[q], *sl = qs->bslab + 4 * w->qsel[q];
            w->qsel[m] = w->qsel[q];
            scx[m] = c[0];
            scy[m] = c[1];
            scz[m] = c[2];
            scr[m] = c[3];
            snx[m] = sl[0];
            sny[m] = sl[1];
            snz[m] = sl[2];
            snh[m] = sl[3];
            m++;
        }
        ns = m;
        if (!ns)
            continue;
        int hint = -1;
        for (int pi = pps->bstart[pb]; pi < pps->bstart[pb + 1]; pi++) {
            int v = pps->bid[pi];
            double xb[3];
            XQ((pps->xv + 3 * v), xb);
            double rb = rbp + qcm, best = rb * rb, sb = rb, x0 = xb[0], x1 = xb[1], x2 = xb[2];
            int bv = -1, bh = hint;
            /* the previous vertex's block first (neighbouring vertices have
             * neighbouring feet): a tight bound early, then every selected
             * block whose sphere and slab reach within that bound */
            if (hint >= 0) {
                int u = pair_block_nearest(qs, hint, x0, x1, x2, &best);
                if (u >= 0) {
                    bv = u;
                    bh = hint;
                    sb = sqrt(best);
                }
            }
            long long *mk = w->qmk;
#pragma omp simd
            for (int q = 0; q < ns; q++) {
                double ex = scx[q] - x0, ey = scy[q] - x1, ez = scz[q] - x2, r = sb + scr[q];
                double hn = fabs(ex * snx[q] + ey * sny[q] + ez * snz[q]);
                mk[q] = (ex * ex + ey * ey + ez * ez < r * r) & (hn < sb * (1 + 1e-13) + snh[q]);
            }
            for (int q = 0; q < ns; q++) {
                int b = w->qsel[q];
                if (!mk[q] || b == hint)
                    continue;
                double ex = scx[q] - x0, ey = scy[q] - x1, ez = scz[q] - x2, r = sb + scr[q];
                if (ex * ex + ey * ey + ez * ez >= r * r ||
                    !(fabs(ex * snx[q] + ey * sny[q] + ez * snz[q]) < sb * (1 + 1e-13) + snh[q]))
                    continue;
                int u = pair_block_nearest(qs, b, x0, x1, x2, &best);
                if (u >= 0) {
                    bv = u;
                    bh = b;
                    sb = sqrt(best);
                }
            }
            hint = bh;
            if (bv < 0)
                continue;
            const double *y = qs->xv + 3 * bv, *nn = qs->nv + 3 * bv, *qf = qs->qf + 9 * bv;
            double dd[3] = {xb[0] - y[0], xb[1] - y[1], xb[2] - y[2]};
            /* distance to the osculating quadric at b: h - II(du)/2 */
            double dt = v3dot(qf, dd), dpp = v3dot(qf + 3, dd);
            w->val[v] = Q->pose.scale * (v3dot(dd, nn) - 0.5 * (qf[6] * dt * dt + qf[7] * dt * dpp + qf[8] * dpp * dpp));
            {
                /* gradient of the estimate in P's (theta, phi): its
                 * gradient in space (the quadric's normal at the foot)
                 * dotted with P's tangents mapped into Q's frame */
                double ct = qf[6] * dt + 0.5 * qf[7] * dpp, cp = 0.5 * qf[7] * dt + qf[8] * dpp, gx[3];
                for (int c = 0; c < 3; c++)
                    gx[c] = nn[c] - ct * qf[c] - cp * qf[3 + c];
                const double *tt = pps->tv + 6 * v;
                double g0 = 0, g1 = 0;
                for (int c = 0; c < 3; c++) {
                    double mt = M[3 * c] * tt[0] + M[3 * c + 1] * tt[1] + M[3 * c + 2] * tt[2];
                    double mp = M[3 * c] * tt[3] + M[3 * c + 1] * tt[4] + M[3 * c + 2] * tt[5];
                    g0 += gx[c] * mt;
                    g1 += gx[c] * mp;
                }
                w->gr[2 * v] = g0;
                w->gr[2 * v + 1] = g1;
            }
            w->nb[v] = bv;
            w->stamp[v] = gen;
            w->list[cnt++] = v;
        }
        }
    }
#undef XQ
    /* local minima, up to rtol:
     * the quadric estimate's error is third order in the vertex offset
     * (~ kappa' cover^3); rtol lets near-flat regions seed every basin */
    double rtol = 0.02 * P->pose.scale * P->ps->cover * Q->pose.scale * Q->ps->cover /
                  fmax(Q->radius, 1e-300);
    /* every listed vertex against its 8 neighbours (interior vertices by
     * fixed offsets; grid_nb across the seam and the poles) */
    static const int NDI[8] = {-1, -1, -1, 0, 0, 1, 1, 1}, NDJ[8] = {-1, 0, 1, -1, 1, -1, 0, 1};
    static const int NBO[8] = {-PG - 1, -PG, -PG + 1, -1, 1, PG - 1, PG, PG + 1};
    int ns = 0;
    for (int q = 0; q < cnt; q++) {
        int v = w->list[q], i = v / PG, j = v % PG, nbv[8];
        if (i >= 1 && i <= PG - 2 && j >= 1 && j <= PG - 2) {
            for (int k = 0; k < 8; k++)
                nbv[k] = v + NBO[k];
        } else {
            for (int k = 0; k < 8; k++)
                nbv[k] = grid_nb(i, j, NDI[k], NDJ[k]);
        }
        double hi = w->val[v] - rtol, lo = w->val[v] - NEARLOCAL_RT * rtol;
        int islocal = 1, nearlocal = 1;
        for (int k = 0; k < 8; k++) {
            int u = nbv[k];
            if (u < 0 || w->stamp[u] != gen)
                continue;
            if (w->val[u] < hi) islocal = 0;
            if (w->val[u] < lo) nearlocal = 0;
        }
        w->qcand[v] = !islocal && nearlocal ? gen : 0;
        if (islocal && ns < maxsd) {
            sd[ns].val = w->val[v];
            sd[ns].v = v;
            sd[ns].nb = w->nb[v];
            sd[ns].weak = 0;
            vertex_param(v, &sd[ns].t, &sd[ns].p);
            w->sstamp[v] = gen;
            ns++;
        }
    }
    /* Critical points between vertices: a shallow minimum next to a deeper
     * one (or on a slope) need not be a discrete minimum of the vertex
     * values, but the estimate's gradient field turns once around it.  A
     * grid cell whose four corner gradients wind by +1 (a minimum or a
     * maximum; saddles wind by -1) and which has no discrete-minimum seed at
     * a corner seeds Newton at its centre. */
    for (int q = 0; q < cnt && ns < maxsd; q++) {
        int v0 = w->list[q], i = v0 / PG, j = v0 % PG;
        if (i + 1 >= PG)
            continue;
        int cv[4] = {v0, (i + 1) * PG + j, (i + 1) * PG + (j + 1) % PG, i * PG + (j + 1) % PG};
        int ok = 1, seeded = 0, lo = v0;
        for (int c = 0; c < 4; c++) {
            if (w->stamp[cv[c]] != gen) { ok = 0; break; }
            if (w->sstamp[cv[c]] == gen) seeded = 1;
            if (w->val[cv[c]] < w->val[lo]) lo = cv[c];
        }
        if (!ok || seeded)
            continue;
        int qd[4], wind = 0;
        for (int c = 0; c < 4; c++) {
            double gx = w->gr[2 * cv[c]], gy = w->gr[2 * cv[c] + 1];
            qd[c] = gx >= 0 ? (gy >= 0 ? 0 : 3) : (gy >= 0 ? 1 : 2);
        }
        for (int c = 0; c < 4; c++) {
            int a = cv[c], b = cv[(c + 1) & 3], d = (qd[(c + 1) & 3] - qd[c] + 4) & 3;
            if (d == 1) wind++;
            else if (d == 3) wind--;
            else if (d == 2) {
                double cr = w->gr[2 * a] * w->gr[2 * b + 1] - w->gr[2 * a + 1] * w->gr[2 * b];
                wind += cr > 0 ? 2 : -2;
            }
        }
        if (wind != 4)
            continue;
        sd[ns].val = w->val[lo];
        sd[ns].v = lo;
        sd[ns].nb = w->nb[lo];
        sd[ns].weak = 0;
        sd[ns].t = (i + 1) * PDT;
        sd[ns].p = (j + 0.5) * PDP;
        ns++;
    }
    /* A narrow secondary basin next to a slope need not hold a discrete
     * minimum, nor make the gradient wind: its nearest vertex sits a little
     * above a downhill neighbour (2e-4 and 8e-4 in two of the misses).
     * A near-local vertex within the contact range whose 3 x 3 quadratic
     * interpolant is positive definite with its minimum inside the vertex's
     * cell (|offset| <= half a grid step) seeds Newton too; skipped next to a
     * seed and, like B's side, near a contact already found. */
    const double qlim = d0 + P->pose.scale * pps->cover + Q->pose.scale * qs->cover;
    for (int q = 0; q < cnt && ns < maxsd; q++) {
        int v = w->list[q], i = v / PG, j = v % PG;
        if (w->qcand[v] != gen || w->sstamp[v] == gen || w->val[v] > qlim)
            continue;
        double f[3][3];
        int ok = 1, nbseed = 0;
        for (int di = -1; di <= 1 && ok; di++)
            for (int dj = -1; dj <= 1 && ok; dj++) {
                int u = (di || dj) ? grid_nb(i, j, di, dj) : v;
                if (u < 0 || w->stamp[u] != gen) { ok = 0; break; }
                f[di + 1][dj + 1] = w->val[u];
                if (u != v && w->sstamp[u] == gen) nbseed = 1;
            }
        if (!ok || nbseed)
            continue;
        double gi = 0.5 * (f[2][1] - f[0][1]), gj = 0.5 * (f[1][2] - f[1][0]);
        double hii = f[2][1] - 2 * f[1][1] + f[0][1], hjj = f[1][2] - 2 * f[1][1] + f[1][0];
        double hij = 0.25 * (f[2][2] - f[2][0] - f[0][2] + f[0][0]), det = hii * hjj - hij * hij;
        if (!(hii > 0 && det > 0))
            continue;
        double ei = -(hjj * gi - hij * gj) / det, ej = -(hii * gj - hij * gi) / det;
        if (fabs(ei) > 0.5 || fabs(ej) > 0.5)
            continue;
        sd[ns].val = w->val[v];
        sd[ns].v = v;
        sd[ns].nb = w->nb[v];
        sd[ns].weak = 1;
        vertex_param(v, &sd[ns].t, &sd[ns].p);
        ns++;
    }
    qsort(sd, ns, sizeof *sd, seed_cmp);
    return ns;
}

static int same_contact(const sh_pair_contact *x, const sh_pair_contact *y, double tol)
{
    return v3dist(x->a, y->a) <= tol && v3dist(x->b, y->b) <= tol;
}

/* Newton from a seed: the signed common-normal system near contact (or
 * penetration), the distance minimisation when clearly separated, each
 * falling back on the other. */
/* Second-order type of a common-normal pair: a contact is a local minimum
 * over A of the signed distance from A's point to B, i.e. (with the foot a
 * local closest point, H_BB > 0) the Schur complement S = H_AA - H_AB
 * H_BB^-1 H_BA of the Hessian of f = |a - b|^2 / 2 is positive definite
 * when separated (distance minimum) and negative definite when penetrating
 * (deepest point).  Returns 1 for a contact. */
static int is_contact(const sh_pair_body *A, const sh_pair_body *B, nstate *s, double gap,
                      int fresh, sh_eval_ws *ew)
{
    /* fresh: s->A and s->B hold both points with second derivatives at
     * s->u (the end state of newton4 and newton5, which evaluate every
     * state they keep); else evaluated here */
    if (fresh)
        nstate_derive(s);
    else
        nstate_eval(A, B, s, ew);
    const double *H = s->H;
    double a = H[10], b = H[11], d = H[15], det = a * d - b * b;
    double sc = fabs(H[0]) + fabs(H[5]) + fabs(a) + fabs(d);
    if (!(a > 0 && det > 1e-300))
        return 0;
    /* S = H_AA - C H_BB^-1 C^T, C = H_AB (rows A, cols B) */
    double ia = d / det, ib = -b / det, id = a / det;
    double C[2][2] = {{H[2], H[3]}, {H[6], H[7]}}, S[3];
    double X0[2] = {C[0][0] * ia + C[0][1] * ib, C[0][0] * ib + C[0][1] * id};
    double X1[2] = {C[1][0] * ia + C[1][1] * ib, C[1][0] * ib + C[1][1] * id};
    S[0] = H[0] - (X0[0] * C[0][0] + X0[1] * C[0][1]);
    S[1] = H[1] - (X0[0] * C[1][0] + X0[1] * C[1][1]);
    S[2] = H[5] - (X1[0] * C[1][0] + X1[1] * C[1][1]);
    double eps = 1e-13 * sc, sdet = S[0] * S[2] - S[1] * S[1];
    if (gap >= 0)
        return S[0] > -eps && S[2] > -eps && sdet > -eps * sc;
    return S[0] < eps && S[2] < eps && sdet > -eps * sc;
}

/* Signed distance from A's surface point at (chart ca, t, p) to B's surface
 * (world units), the foot on B warm-started from (*cb, *tb, *pb) and
 * updated; g = its gradient in (t, p) by the envelope theorem,
 * n_B(foot) . dX_A/du, and *gn its length in length units (the tangential
 * part of n_B; -1 where A's metric is degenerate).  Returns 0 if the
 * projection failed. */
static int nest_eval(const sh_pair_body *A, const sh_pair_body *B, int ca, double t, double p,
                     int *cb, double *tb, double *pb, double *phi, double g[2], double *gn,
                     sh_pair_ws *w)
{
    wpt a;
    sh_pair_eval_world(A, ca, t, p, 1, &a, w->ew);
    sh_proj_opts po;
    sh_proj_opts_default(&po);
    po.basin_check = 0;
    po.sign_check = 0;
    po.tol = 1e-13;
    double xb[3];
    world_to_body(B, a.x, xb);
    sh_proj_result r;
    if (sh_project_point_from(B->shape, xb, *cb, *tb, *pb, &po, &r, w->pw) != SH_OK || !isfinite(r.dist))
        return 0;
    *cb = r.chart;
    *tb = r.theta;
    *pb = r.phi;
    *phi = B->pose.scale * r.dist;
    double nw[3];
    matvec(B->R, r.normal, nw);
    g[0] = v3dot(nw, a.xt);
    g[1] = v3dot(nw, a.xp);
    double E = v3dot(a.xt, a.xt), F = v3dot(a.xt, a.xp), G = v3dot(a.xp, a.xp), det = E * G - F * F;
    *gn = det > 0 ? sqrt(fmax(0.0, (G * g[0] * g[0] - 2 * F * g[0] * g[1] + E * g[1] * g[1]) / det)) : -1;
    return 1;
}

/* Deepest point of A inside B (or closest point of A to B) as a local
 * minimum of phi(u_A) = signed distance of X_A(u_A) to B: a trust-region
 * Newton on A's two parameters with the analytic gradient and a central-
 * difference Hessian of it, each evaluation a warm-started point projection
 * onto B.  Slower than the common-normal Newton (five projections per
 * iteration) but it cannot stall at a non-root of a merit function: phi
 * itself decreases.  Used when the common-normal Newton fails from a
 * penetrating seed.  Returns 1 with s at the solution (evaluated, order 1);
 * 0 with s's parameters at the last iterate and s->f its phi. */
static int nested_min(const sh_pair_body *A, const sh_pair_body *B, nstate *s, int max_iter,
                      double gtol, int *iters, sh_pair_ws *w)
{
    int ca = s->ca, cb = s->cb;
    double t = s->u[0], p = s->u[1], tb = s->u[2], pb = s->u[3], f, g[2], gn, gdummy;
    sh_pair_param_norm(&ca, &t, &p);
    sh_pair_param_norm(&cb, &tb, &pb);
    if (!nest_eval(A, B, ca, t, p, &cb, &tb, &pb, &f, g, &gn, w))
        return 0;
    double delta = 0.05, h = 1e-6, ftol = fmax(A->radius, B->radius);
    int conv = 0, it;
    for (it = 1; it <= max_iter; it++) {
        /* gradient in length units (from the last evaluation at t, p) */
        if (gn < 0)
            break;
        if (gn <= gtol) {
            conv = 1;
            break;
        }
        double H[4], gp[2], gm[2], fd;
        int c2 = cb;
        double t2 = tb, p2 = pb;
        if (!nest_eval(A, B, ca, t + h, p, &c2, &t2, &p2, &fd, gp, &gdummy, w)) break;
        c2 = cb; t2 = tb; p2 = pb;
        if (!nest_eval(A, B, ca, t - h, p, &c2, &t2, &p2, &fd, gm, &gdummy, w)) break;
        H[0] = (gp[0] - gm[0]) / (2 * h);
        H[1] = (gp[1] - gm[1]) / (2 * h);
        c2 = cb; t2 = tb; p2 = pb;
        if (!nest_eval(A, B, ca, t, p + h, &c2, &t2, &p2, &fd, gp, &gdummy, w)) break;
        c2 = cb; t2 = tb; p2 = pb;
        if (!nest_eval(A, B, ca, t, p - h, &c2, &t2, &p2, &fd, gm, &gdummy, w)) break;
        H[2] = (gp[0] - gm[0]) / (2 * h);
        H[3] = (gp[1] - gm[1]) / (2 * h);
        double Hs[4] = {H[0], 0.5 * (H[1] + H[2]), 0.5 * (H[1] + H[2]), H[3]}, d[2];
        /* Levenberg shift until positive definite (Cholesky) */
        double lam = 0;
        while (!sh_pair_chol_solve(2, Hs, lam, g, d)) {
            lam = lam ? 10 * lam : 1e-6 * (fabs(Hs[0]) + fabs(Hs[3]) + 1e-300);
            if (lam > 1e30) break;
        }
        if (lam > 1e30) break;
        double sn = fmax(fabs(d[0]), fabs(d[1]));
        if (!isfinite(sn)) break;
        int accepted = 0;
        for (int ls = 0; ls < 20; ls++) {
            double sc = sn > delta ? delta / sn : 1.0;
            int ca3 = ca, cb3 = cb;
            double t3 = t + sc * d[0], p3 = p + sc * d[1], tb3 = tb, pb3 = pb, f3, g3[2], gn3;
            /* the trial point in A's other chart when near a pole */
            sh_pair_param_norm(&ca3, &t3, &p3);
            /* accept a decrease, or no increase beyond the rounding of phi */
            if (nest_eval(A, B, ca3, t3, p3, &cb3, &tb3, &pb3, &f3, g3, &gn3, w) && f3 <= f + 1e-14 * ftol) {
                double step = sc * sn;
                ca = ca3; t = t3; p = p3; cb = cb3; tb = tb3; pb = pb3; f = f3;
                g[0] = g3[0]; g[1] = g3[1];
                gn = gn3;
                if (sc == 1.0) delta = fmin(0.5, fmax(delta, 4 * step));
                accepted = 1;
                if (step < 1e-14) conv = 1;
                break;
            }
            delta = 0.25 * fmin(delta, sn);
            if (delta < 1e-15) break;
        }
        if (!accepted || conv)
            break;
    }
    *iters = it > max_iter ? max_iter : it;
    /* the last iterate also on failure (kink_min starts there) */
    s->ca = ca; s->cb = cb;
    s->u[0] = t; s->u[1] = p; s->u[2] = tb; s->u[3] = pb;
    s->f = f;
    if (!conv)
        return 0;
    sh_pair_eval_world(A, ca, t, p, 1, &s->A, w->ew);
    sh_pair_eval_world(B, cb, tb, pb, 1, &s->B, w->ew);
    return 1;
}

/* ---- deep overlaps: the deepest point on B's medial axis ----------------
 * Inside B the signed distance is phi = -min_i d_i over B's local feet, a
 * max of smooth branches.  A penetration deeper than B's local thickness
 * has its deepest point of A where two branches meet (A's point on B's
 * medial axis, equidistant to two feet): no critical point of either
 * branch, so nested_min stalls next to it (gradient not zero, no descent
 * left) and the common-normal systems have no root there.  Found in the
 * brute-force check (bench_pair_check seed 99, pair 805: an 8.8 % overlap
 * reported as a touching contact).  kink_min solves the two-branch
 * optimality system, 0 in the convex hull of the branch gradients:
 *   lam g1(u) + (1 - lam) g2(u) = 0,   phi1(u) - phi2(u) = 0,
 * for A's parameters u and the weight lam in (0, 1), by Newton with
 * finite-difference branch Hessians (each branch a warm-started projection
 * onto B), and reports the point once per foot. */

#define KINK_MAXF 8

/* B's feet of world point x (local minima of the distance, within dmax): a
 * local projection from each of B's grid vertices within dmax + cover of x
 * (every foot at distance <= dmax has a vertex within cover of it, the
 * grid's covering radius; the two feet of a kink can lie a few cells apart
 * with no discrete distance minimum between them, so no vertex is skipped:
 * ~100 projections, on the rare deep-overlap path only).  Writes distinct
 * feet sorted by distance (at most KINK_MAXF, the nearest); returns their
 * number. */
static int kink_feet(const sh_pair_body *B, const double x[3], double dmax, int *fc, double *ft, double *fp,
                     double *fd, sh_pair_ws *w)
{
    double xb[3];
    world_to_body(B, x, xb);
    double is = 1.0 / B->pose.scale, r = is * dmax + B->ps->cover, r2 = r * r;
    const double *xv = B->ps->xv;
    double fw[3 * KINK_MAXF];   /* the feet, world */
    sh_proj_opts po;
    sh_proj_opts_default(&po);
    po.basin_check = 0;
    po.sign_check = 0;
    po.tol = 1e-13;
    int nf = 0;
    for (int v = 0; v < PNV; v++) {
        double dx = xv[3 * v] - xb[0], dy = xv[3 * v + 1] - xb[1], dz = xv[3 * v + 2] - xb[2];
        if (dx * dx + dy * dy + dz * dz > r2) continue;
        double t, p;
        vertex_param(v, &t, &p);
        sh_proj_result pr;
        if (sh_project_point_from(B->shape, xb, 0, t, p, &po, &pr, w->pw) != SH_OK || !isfinite(pr.dist))
            continue;
        double d = B->pose.scale * fabs(pr.dist), fx[3];
        if (!(d <= dmax)) continue;
        body_to_world(B, pr.foot, fx);
        int dup = 0;
        for (int q = 0; q < nf && !dup; q++)
            dup = v3dist(fw + 3 * q, fx) <= 1e-7 * B->radius;
        if (dup || (nf == KINK_MAXF && !(d < fd[nf - 1]))) continue;
        /* insert sorted by distance, keep the KINK_MAXF nearest */
        int q = nf < KINK_MAXF ? nf++ : KINK_MAXF - 1;
        while (q > 0 && fd[q - 1] > d) {
            fc[q] = fc[q - 1]; ft[q] = ft[q - 1]; fp[q] = fp[q - 1]; fd[q] = fd[q - 1];
            memcpy(fw + 3 * q, fw + 3 * (q - 1), 3 * sizeof(double));
            q--;
        }
        memcpy(fw + 3 * q, fx, sizeof fx);
        fc[q] = pr.chart; ft[q] = pr.theta; fp[q] = pr.phi; fd[q] = d;
    }
    return nf;
}

/* phi, its gradient and a central-difference Hessian (h = 1e-6 rad) of the
 * branch warm-started at foot (*cb, *tb, *pb), at A's (ca, t, p).
 * Returns 0 if a projection failed or the foot jumped by more than jump
 * (world length) between the samples (another branch). */
static int kink_branch(const sh_pair_body *A, const sh_pair_body *B, int ca, double t, double p, int *cb,
                       double *tb, double *pb, double jump, double *f, double g[2], double H[4], sh_pair_ws *w)
{
    double gn, gp[2], gm[2], fd;
    wpt f0, f1;
    if (!nest_eval(A, B, ca, t, p, cb, tb, pb, f, g, &gn, w)) return 0;
    sh_pair_eval_world(B, *cb, *tb, *pb, 0, &f0, w->ew);
    const double h = 1e-6;
    for (int k = 0; k < 2; k++) {
        int c2 = *cb;
        double t2 = *tb, p2 = *pb;
        if (!nest_eval(A, B, ca, t + (k ? 0 : h), p + (k ? h : 0), &c2, &t2, &p2, &fd, gp, &gn, w)) return 0;
        sh_pair_eval_world(B, c2, t2, p2, 0, &f1, w->ew);
        if (v3dist(f0.x, f1.x) > jump) return 0;
        c2 = *cb; t2 = *tb; p2 = *pb;
        if (!nest_eval(A, B, ca, t - (k ? 0 : h), p - (k ? h : 0), &c2, &t2, &p2, &fd, gm, &gn, w)) return 0;
        sh_pair_eval_world(B, c2, t2, p2, 0, &f1, w->ew);
        if (v3dist(f0.x, f1.x) > jump) return 0;
        H[2 * k] = (gp[0] - gm[0]) / (2 * h);
        H[2 * k + 1] = (gp[1] - gm[1]) / (2 * h);
    }
    double off = 0.5 * (H[1] + H[2]);
    H[1] = H[2] = off;
    return 1;
}

/* contact of A's point (ca, t, p) against B's foot (cb, tb, pb), normal
 * B's outward normal there (a kink contact: feature 1) */
static void kink_contact(const sh_pair_body *A, const sh_pair_body *B, int ca, double t, double p, int cb, double tb,
                         double pb, int iters, double res, sh_pair_contact *c, sh_pair_ws *w)
{
    wpt a, b;
    memset(c, 0, sizeof *c);
    sh_pair_eval_world(A, ca, t, p, 0, &a, w->ew);
    sh_pair_eval_world(B, cb, tb, pb, 1, &b, w->ew);   /* order 1: the normal */
    double ab[3], x[3];
    for (int k = 0; k < 3; k++) {
        c->a[k] = a.x[k];
        c->b[k] = b.x[k];
        c->n[k] = b.n[k];
        c->mid[k] = 0.5 * (a.x[k] + b.x[k]);
        ab[k] = a.x[k] - b.x[k];
    }
    c->gap = v3dot(ab, c->n);
    c->ta = t; c->pa = p; c->tb = tb; c->pb = pb;
    c->chart_a = ca; c->chart_b = cb;
    c->feature = 1;
    c->iter = iters;
    v3cross(ab, b.n, x);
    c->grad = fmax(v3norm(x), res);
    c->converged = 1;
}

/* From nested_min's stalled iterate s (A's parameters, phi = s->f < 0):
 * the deepest point where two of B's branches meet.  Returns 1 with the
 * two contacts (one per foot) in c[0], c[1]; 2 with one contact in c[0]
 * when the descent of the nearest branch ends at its smooth minimum (a
 * common-normal deepest point); 0 if there is no such point
 * (no second foot, lam leaving (0, 1): a smooth minimum, no convergence in
 * 30 iterations, a nearer third foot at the solution, or the point not a
 * minimum along the kink curve). */
__attribute__((cold, noinline)) static int kink_min(const sh_pair_body *A, const sh_pair_body *B, const nstate *s, sh_pair_contact c[2],
                    sh_pair_ws *w)
{
    double size = fmax(A->radius, B->radius);
    int ca = s->ca, fc[KINK_MAXF];
    double t = s->u[0], p = s->u[1], ft[KINK_MAXF], fp[KINK_MAXF], fd[KINK_MAXF];
    sh_pair_param_norm(&ca, &t, &p);
    wpt a;
    sh_pair_eval_world(A, ca, t, p, 0, &a, w->ew);
    double depth = fabs(s->f);
    /* the stalled iterate may lie past the kink on its branch: any foot
     * within its distance + 10 % counts */
    int nf = kink_feet(B, a.x, 1.1 * depth + 1e-9 * size, fc, ft, fp, fd, w);
    if (nf < 1)
        return 0;
    /* Phase 1: descend the nearest foot's branch (the true phi), checking
     * at each accepted step that no other foot has come nearer; the first
     * that has is the kink's second branch.  nested_min's own foot is no
     * start: it tracks its branch past the kink, to near B's focal surface
     * where that branch degenerates (its projection jumps). */
    int cb1 = fc[0], cb2 = 0;
    double tb1 = ft[0], pb1 = fp[0], tb2 = 0, pb2 = 0, sep = 0, delta = 0.05;
    int found2 = 0;
    for (int ph = 0; ph < 40 && !found2; ph++) {
        double f1, g1[2], H1[4], dstep[2], lamr = 0;
        if (!kink_branch(A, B, ca, t, p, &cb1, &tb1, &pb1, 0.01 * size, &f1, g1, H1, w))
            return 0;
        while (!sh_pair_chol_solve(2, H1, lamr, g1, dstep)) {
            lamr = lamr ? 10 * lamr : 1e-6 * (fabs(H1[0]) + fabs(H1[3]) + 1e-300);
            if (lamr > 1e30) return 0;
        }
        double sn = fmax(fabs(dstep[0]), fabs(dstep[1]));
        if (!(sn > 1e-12)) {
            /* a smooth minimum of the nearest branch: a deepest point that
             * is a common-normal pair after all (polished, type-checked) */
            nstate s4;
            memset(&s4, 0, sizeof s4);
            s4.ca = ca; s4.cb = cb1;
            s4.u[0] = t; s4.u[1] = p; s4.u[2] = tb1; s4.u[3] = pb1;
            nstate_eval(A, B, &s4, w->ew);
            fill_contact(&s4, ph, 1, &c[0]);
            return c[0].converged && c[0].gap < 0 && is_contact(A, B, &s4, c[0].gap, 1, w->ew) ? 2 : 0;
        }
        int moved = 0;
        for (int ls = 0; ls < 20 && !moved; ls++) {
            double sc = sn > delta ? delta / sn : 1.0;
            int ca3 = ca, cb3 = cb1;
            double t3 = t + sc * dstep[0], p3 = p + sc * dstep[1], tb3 = tb1, pb3 = pb1, f3, g3[2], gn3;
            sh_pair_param_norm(&ca3, &t3, &p3);
            if (!nest_eval(A, B, ca3, t3, p3, &cb3, &tb3, &pb3, &f3, g3, &gn3, w) || !(f3 < f1)) {
                delta = 0.25 * fmin(delta, sc * sn);
                if (delta < 1e-14) return 0;
                continue;
            }
            moved = 1;
            ca = ca3; t = t3; p = p3; cb1 = cb3; tb1 = tb3; pb1 = pb3;
            if (sc == 1.0) delta = fmin(0.2, fmax(delta, 4 * sn));
            sh_pair_eval_world(A, ca, t, p, 0, &a, w->ew);
            wpt e1, e2;
            sh_pair_eval_world(B, cb1, tb1, pb1, 0, &e1, w->ew);
            nf = kink_feet(B, a.x, fabs(f3), fc, ft, fp, fd, w);
            for (int q = 0; q < nf && !found2; q++) {
                sh_pair_eval_world(B, fc[q], ft[q], fp[q], 0, &e2, w->ew);
                if (fd[q] < fabs(f3) - 1e-12 * size && v3dist(e1.x, e2.x) > 1e-6 * size) {
                    cb2 = fc[q]; tb2 = ft[q]; pb2 = fp[q];
                    sep = v3dist(e1.x, e2.x);
                    found2 = 1;
                }
            }
        }
        if (!moved)
            return 0;
    }
    if (!found2)
        return 0;
    double jump = 0.25 * sep, lam = -1, res = INFINITY;
    int it, conv = 0;
    for (it = 1; it <= 30; it++) {
        double f1, f2, g1[2], g2[2], H1[4], H2[4];
        if (!kink_branch(A, B, ca, t, p, &cb1, &tb1, &pb1, jump, &f1, g1, H1, w) ||
            !kink_branch(A, B, ca, t, p, &cb2, &tb2, &pb2, jump, &f2, g2, H2, w))
            return 0;
        double d[2] = {g1[0] - g2[0], g1[1] - g2[1]}, dd = d[0] * d[0] + d[1] * d[1];
        if (!(dd > 0))
            return 0;
        if (lam < 0) /* least-squares weight of the first gradients */
            lam = fmin(1.0, fmax(0.0, -(g2[0] * d[0] + g2[1] * d[1]) / dd));
        double F[3] = {lam * g1[0] + (1 - lam) * g2[0], lam * g1[1] + (1 - lam) * g2[1], f1 - f2};
        /* residual in length units: the stationarity part through A's metric */
        wpt ap;
        sh_pair_eval_world(A, ca, t, p, 1, &ap, w->ew);
        double E = v3dot(ap.xt, ap.xt), Fm = v3dot(ap.xt, ap.xp), G = v3dot(ap.xp, ap.xp), det = E * G - Fm * Fm;
        if (!(det > 0))
            return 0;
        double rs = sqrt(fmax(0.0, (G * F[0] * F[0] - 2 * Fm * F[0] * F[1] + E * F[1] * F[1]) / det));
        res = fmax(rs, fabs(F[2]));
        double J[9] = {lam * H1[0] + (1 - lam) * H2[0], lam * H1[1] + (1 - lam) * H2[1], d[0],
                       lam * H1[2] + (1 - lam) * H2[2], lam * H1[3] + (1 - lam) * H2[3], d[1],
                       d[0], d[1], 0};
        double x[3];
        if (res <= 1e-11 * size) {
            /* a minimum along the kink curve: the Lagrangian's Hessian is
             * not negative along its tangent (perpendicular to d) */
            double v[2] = {-d[1], d[0]};
            double q = v[0] * (J[0] * v[0] + J[1] * v[1]) + v[1] * (J[3] * v[0] + J[4] * v[1]);
            double sc = (fabs(J[0]) + fabs(J[4])) * dd;
            conv = lam > 0 && lam < 1 && q > -1e-8 * sc;
            break;
        }
        if (!sh_pair_lu_solve(3, J, F, x))
            return 0;
        /* trust region on A's parameters: 0.05 rad */
        double sn = fmax(fabs(x[0]), fabs(x[1])), sc = sn > 0.05 ? 0.05 / sn : 1.0;
        t += sc * x[0];
        p += sc * x[1];
        lam += sc * x[2];
        if (!(lam > -0.5 && lam < 1.5))
            return 0; /* the minimum is a smooth point of one branch */
        sh_pair_param_norm(&ca, &t, &p);
    }
    if (!conv)
        return 0;
    /* the two branches are B's nearest feet at the solution */
    sh_pair_eval_world(A, ca, t, p, 0, &a, w->ew);
    double f1 = 0;
    {
        double g[2], gn;
        int c1 = cb1;
        double t1 = tb1, p1 = pb1;
        if (!nest_eval(A, B, ca, t, p, &c1, &t1, &p1, &f1, g, &gn, w)) return 0;
    }
    if (!(f1 < 0))
        return 0;
    nf = kink_feet(B, a.x, fabs(f1) + 1e-6 * size, fc, ft, fp, fd, w);
    for (int q = 0; q < nf; q++)
        if (fd[q] < fabs(f1) - 1e-10 * size)
            return 0;
    kink_contact(A, B, ca, t, p, cb1, tb1, pb1, it, res, &c[0], w);
    kink_contact(A, B, ca, t, p, cb2, tb2, pb2, it, res, &c[1], w);
    return 1;
}

/* kink_min from A's point (chart ca, t, p), depth estimate f < 0 (its
 * magnitude bounds the nearest foot's distance): on success c is its first
 * contact (and w->kink2 its second foot's, for a kink), both with iters
 * added; c untouched on failure.  Returns kink_min's result. */
static int kink_from(const sh_pair_body *A, const sh_pair_body *B, int ca, double t, double p, double f,
                     int iters, sh_pair_contact *c, sh_pair_ws *w)
{
    nstate s;
    memset(&s, 0, sizeof s);
    s.ca = ca;
    s.u[0] = t;
    s.u[1] = p;
    s.f = f;
    sh_pair_contact kc[2];
    int r = kink_min(A, B, &s, kc, w);
    if (!r)
        return 0;
    *c = kc[0];
    c->iter += iters;
    if (r == 1) {
        w->kink2 = kc[1];
        w->kink2.iter += iters;
        w->has_kink2 = 1;
    }
    return r;
}

/* Fallback for a seed the common-normal and distance Newtons both failed
 * on: minimise the signed distance phi itself (nested_min), then polish by
 * the common-normal Newton.  Returns 1 with a converged contact in c. */
static int nested_fallback(const sh_pair_body *A, const sh_pair_body *B, const nstate *s0, int it,
                           const sh_pair_opts *o, sh_pair_contact *c, sh_pair_ws *w)
{
    nstate s3 = *s0;
    int it3 = 0, conv;
    double size = fmax(A->radius, B->radius);
    if (!nested_min(A, B, &s3, 60, 1e-11 * size, &it3, w)) {
        /* stalled inside B: the deepest point may sit on B's medial axis */
        return s3.f < 0 && kink_from(A, B, s3.ca, s3.u[0], s3.u[1], s3.f, it + it3, c, w);
    }
    nstate s4 = s3;
    /* a polish of the nested minimum: no capture (a distinct root there
     * may lie within the capture radius of a known one) */
    int it4 = newton5(A, B, &s4, o, &conv, NULL, w->ew);
    fill_contact(&s4, it + it3 + it4, conv, c);
    if (c->converged && is_contact(A, B, &s4, c->gap, 1, w->ew))
        return 1;
    fill_contact(&s3, it + it3, 1, c);
    if (c->converged && is_contact(A, B, &s3, c->gap, 0, w->ew))
        return 1;
    c->converged = 0;
    return 0;
}

/* Newton from a seed: the signed common-normal system near contact or
 * penetration (val, the vertex estimate of the gap, below tnear), the
 * distance minimisation when clearly separated, each falling back on the
 * other; when both fail near contact (the common-normal Newton can stall at
 * a non-root minimum of its merit, and a poor vertex estimate can call a
 * penetration a gap), the nested minimisation of the signed distance. */
static void solve_seed1(const sh_pair_body *A, const sh_pair_body *B, nstate *s0, double val,
                        double tnear, const sh_pair_opts *o, sh_pair_contact *c, sh_pair_ws *w)
{
    nstate s = *s0;
    int conv, it = 0;
    if (val < tnear) {
        it = newton5(A, B, &s, o, &conv, w, w->ew);
        fill_contact(&s, it, conv, c);
        if (conv == 3) {
            w->was_captured = 1;
            c->converged = 0;
            return;
        }
        if (c->converged && is_contact(A, B, &s, c->gap, 1, w->ew))
            return;
        if (val < 0) {
            if (!nested_fallback(A, B, s0, it, o, c, w))
                c->converged = 0;
            return;
        }
        s = *s0;
    }
    int it2 = newton4(A, B, 0, &s, o, &conv, 0, w, w->ew);
    fill_contact(&s, it + it2, conv, c);
    if (conv == 3) {
        w->was_captured = 1;
        c->converged = 0;
        return;
    }
    if (c->gap < tnear) {
        nstate s2 = s;
        /* a polish of the distance Newton's end: no capture */
        int it3 = newton5(A, B, &s2, o, &conv, NULL, w->ew);
        sh_pair_contact c2;
        fill_contact(&s2, it + it2 + it3, conv, &c2);
        if (c2.converged && is_contact(A, B, &s2, c2.gap, 1, w->ew)) {
            *c = c2;
            return;
        }
    }
    if (c->converged && is_contact(A, B, &s, c->gap, 1, w->ew))
        return;
    c->converged = 0;
    /* only where the Newtons ended at touching (|gap| ~ 0: a crossing of the
     * surfaces, where a penetration may hide); elsewhere the fallback
     * (measured on bench_pair) only re-finds contacts of other seeds */
    if (fabs(c->gap) < 0.01 * tnear)
        nested_fallback(A, B, s0, it + it2, o, c, w);
}

static void solve_seed2(const sh_pair_body *A, const sh_pair_body *B, nstate *s0, double val,
                        double tnear, const sh_pair_opts *o, sh_pair_contact *c, sh_pair_ws *w)
{
    solve_seed1(A, B, s0, val, tnear, o, c, w);
    if (w->was_captured)
        return;
    if (c->converged && c->feature == 1)
        return; /* a kink (kink_min), no critical point by construction */
    /* A contact must be a local minimum over A of the signed distance phi
     * to B, so grad phi = 0 there.  Near touching, the common-normal
     * system also has degenerate roots where the surfaces cross (gap ~ 0,
     * facing but not opposite normals); one projection of A's point onto B
     * tells them apart, and the nested minimisation then finds the
     * penetration next to it. */
    if (!c->converged || !(fabs(c->gap) < tnear))
        return;
    /* a root at or above d_contact is not reported, and one above
     * 0.01 tnear (solve_seed1's "|gap| ~ 0") is no crossing: no
     * projection for it (on bench_pair the check
     * never found a crossing at gaps 1e-4, 1e-2, 0.1; 1/3 of its
     * projections were for such roots) */
    if (c->gap >= fmax(o->d_contact, 0.01 * tnear))
        return;
    double size = fmax(A->radius, B->radius), f, g[2], gn;
    int cb = c->chart_b;
    double tb = c->tb, pb = c->pb;
    if (!nest_eval(A, B, c->chart_a, c->ta, c->pa, &cb, &tb, &pb, &f, g, &gn, w))
        return;
    if (gn <= 1e-8 * size)
        return;
    nstate s1;
    memset(&s1, 0, sizeof s1);
    s1.ca = c->chart_a;
    s1.cb = c->chart_b;
    s1.u[0] = c->ta; s1.u[1] = c->pa; s1.u[2] = c->tb; s1.u[3] = c->pb;
    if (!nested_fallback(A, B, &s1, c->iter, o, c, w))
        c->converged = 0;
}

/* clears c->converged when c penetrates (gap < 0) but a point lies
 * outside the other body (radial inside test, one solve each) */
static void pen_check(const sh_pair_body *A, const sh_pair_body *B, sh_pair_contact *c, sh_pair_ws *w)
{
    if (!(c->converged && c->gap < 0))
        return;
    double xa[3], xb[3];
    world_to_body(B, c->a, xa);
    world_to_body(A, c->b, xb);
    if (sh_proj_inside_radial(B->shape, NULL, xa, w->pw) > 0 || sh_proj_inside_radial(A->shape, NULL, xb, w->pw) > 0)
        c->converged = 0;
}

/* A deep penetrating common-normal pair (depth > tnear / 4) is a deepest
 * point only if its foot b is a's nearest point of B: with the depth
 * comparable to B's local thickness the Newtons can end on a farther foot
 * (bench_pair_check --max-overlap 0.15, seed 4242 pair 464: gap -0.1416,
 * a's true depth 0.1363).  B's feet within the depth (kink_feet; a few
 * vertices for shallow depths, ~100 at 0.14); if one is nearer, the
 * contact is replaced by kink_min's result from a (the true deepest point
 * next to it: a kink, or the nearest branch's smooth minimum), or dropped.
 * Simulator overlaps (< 0.4 % r_min) lie far below tnear / 4. */
__attribute__((cold, noinline)) static void deep_check(const sh_pair_body *A, const sh_pair_body *B,
                                                       sh_pair_contact *c, sh_pair_ws *w)
{
    double size = fmax(A->radius, B->radius), depth = -c->gap;
    int fc[KINK_MAXF];
    double ft[KINK_MAXF], fp[KINK_MAXF], fd[KINK_MAXF];
    int nf = kink_feet(B, c->a, depth, fc, ft, fp, fd, w);
    if (!(nf > 0 && fd[0] < depth - 1e-10 * size))
        return;
    if (!kink_from(A, B, c->chart_a, c->ta, c->pa, -fd[0], c->iter, c, w))
        c->converged = 0;
}

/* A clearly penetrating seed (vertex estimate below -tnear) whose solvers
 * all failed: descend the true signed distance from its point of A
 * (kink_min: the nearest foot's branch, checked after every step, to its
 * smooth minimum or to a kink).  With the depth comparable to B's local
 * thickness the common-normal and nested solvers can run to farther feet
 * and be rejected (overlaps to 15 %, seed 4242 pair 529: the deepest point,
 * 0.1361, was lost that way).  dest: a (negative) depth estimate whose
 * magnitude bounds the nearest foot's distance. */
__attribute__((cold, noinline)) static void deep_seed(const sh_pair_body *A, const sh_pair_body *B,
                                                      const nstate *s0, double dest, sh_pair_contact *c,
                                                      sh_pair_ws *w)
{
    kink_from(A, B, s0->ca, s0->u[0], s0->u[1], dest, c->iter, c, w);
}

/* Every seed's Newton runs, then the certificate: the only way a contact
 * leaves the seed solver */
static void solve_seed(const sh_pair_body *A, const sh_pair_body *B, nstate *s0, double val,
                       double tnear, const sh_pair_opts *o, sh_pair_contact *c, sh_pair_ws *w)
{
    w->has_kink2 = 0;
    w->was_captured = 0;
    solve_seed2(A, B, s0, val, tnear, o, c, w);
    if (w->was_captured)
        return;
    cert_check(A, B, c);
    /* a penetrating common-normal pair must have each point inside the
     * other body: a run that wandered can end on a pair of opposite faces
     * (a on A's far side, outside B) whose second-order type looks like a
     * deepest point (gap -1.63 for grains 0.0047 apart, found by
     * sh_pair_closest's both-sides search in bench_pair_check's placement) */
    if (c->feature == 0)
        pen_check(A, B, c, w);
    if (c->converged && c->feature == 0 && -c->gap > 0.25 * tnear)
        deep_check(A, B, c, w);
    if (!c->converged && val < -tnear)
        deep_seed(A, B, s0, val - tnear, c, w);
    if (w->has_kink2) {
        cert_check(A, B, &w->kink2);
        if (!c->converged || !w->kink2.converged)
            w->has_kink2 = 0;
    }
}

/* capture radius (captured()), x (cover_A + cover_B): 0.3 lost a contact of
 * bench_pair, 0.1 and 0.02 none (docs/CONTACT-PAIRS.md) */
#define CAPTURE_RT 0.1
/* adds c to res (at most MAXRES) unless it duplicates one; returns 1 if added */
static int add_result(sh_pair_contact *res, int *nres, const sh_pair_contact *c, double dtol)
{
    for (int r = 0; r < *nres; r++)
        if (same_contact(c, &res[r], dtol))
            return 0;
    if (*nres >= MAXRES)
        return 0;
    res[(*nres)++] = *c;
    return 1;
}

int sh_pair_contacts(const sh_pair_body *A, const sh_pair_body *B,
                     const sh_pair_opts *o, int max_contacts,
                     sh_pair_contact *out, int *n, sh_pair_ws *w,
                     sh_status *st)
{
    if (!A || !B || !o || !n || !w || (max_contacts > 0 && !out))
        return sh_status_set(st, SH_EUSAGE, "missing argument");
    if (!(o->d_contact >= 0) || !(o->max_pen >= 0) || o->max_iter < 1)
        return sh_status_set(st, SH_EUSAGE, "bad pair options (d_contact %g, max_pen %g, max_iter %d)",
                             o->d_contact, o->max_pen, o->max_iter);
    if (A->shape->N > w->N || B->shape->N > w->N)
        return sh_status_set(st, SH_EUSAGE, "workspace degree %d below shape degree %d", w->N,
                             A->shape->N > B->shape->N ? A->shape->N : B->shape->N);
    *n = 0;
    w->warm_runs = w->warm_found = 0;
    if (!sh_pair_eob(A, B, o->d_contact, NULL))
        return SH_OK;
    double covA = A->pose.scale * A->ps->cover, covB = B->pose.scale * B->ps->cover;
    /* a vertex within cover of a contact point with gap < d_contact or of
     * a deepest point at depth <= max_pen has a vertex of the other body
     * within this distance (the distance is 1-Lipschitz) */
    double rho = fmax(o->d_contact, o->max_pen) + covA + covB;
    double size = fmax(A->radius, B->radius);
    double dtol = 1e-7 * size;     /* two Newton results closer: one contact */
    double tnear = covA + covB;    /* below: the vertex estimate cannot tell
                                      touching from penetrating */
    seed sd[MAXSEED];
    sh_pair_contact res[MAXRES];
    int nres = 0, noverlap = 0;
    double caprad = CAPTURE_RT * tnear;
    w->cap_r2 = caprad * caprad;
    for (int side = 0; side < (o->both_sides ? 2 : 1); side++) {
        const sh_pair_body *P = side ? B : A, *Q = side ? A : B;
        int ns = side_seeds(P, Q, rho, fmax(o->d_contact, o->max_pen), w, sd, MAXSEED);
        for (int k = 0; k < ns && nres < MAXRES; k++) {
            nstate s;
            s.ca = s.cb = 0;
            if (side) {
                vertex_param(sd[k].nb, &s.u[0], &s.u[1]);
                s.u[2] = sd[k].t;
                s.u[3] = sd[k].p;
            } else {
                s.u[0] = sd[k].t;
                s.u[1] = sd[k].p;
                vertex_param(sd[k].nb, &s.u[2], &s.u[3]);
            }
            if ((side || sd[k].weak) && nres) {
                /* B's side re-seeds almost every contact A's side found
                 * (97 % of its Newton runs ended on a duplicate in the
                 * 1000-grain drop): skip a seed whose two vertices both lie
                 * within 0.3 (cover_A + cover_B) of a contact's points, i.e.
                 * in its cell.  Minima that close are the narrow-basin case
                 * neither side resolves; the 1000-pair brute-force check
                 * finds the same contacts with and without the skip, and the
                 * drop's largest overlap is unchanged (a skip radius of
                 * 1.0 (cover_A + cover_B) lost contacts: 3x the overlap). */
                double xa[3], xb[3];
                body_to_world(A, A->ps->xv + 3 * (side ? sd[k].nb : sd[k].v), xa);
                body_to_world(B, B->ps->xv + 3 * (side ? sd[k].v : sd[k].nb), xb);
                int near = 0;
                for (int r = 0; r < nres && !near; r++)
                    near = res[r].converged && v3dist(xa, res[r].a) <= 0.3 * tnear &&
                           v3dist(xb, res[r].b) <= 0.3 * tnear;
                if (near)
                    continue;
            }
            sh_pair_contact c;
            w->cap = res;
            w->ncap = nres;
            solve_seed(A, B, &s, sd[k].val, tnear, o, &c, w);
            if (w->was_captured)
                continue;
            if (add_result(res, &nres, &c, dtol) && c.gap < 0 && c.converged)
                noverlap++;
            if (w->has_kink2 && add_result(res, &nres, &w->kink2, dtol))
                noverlap++;
        }
    }
    /* warm seeds: a contact of an earlier call whose two points (at the
     * current poses) lie in no found contact's cell (0.3 tnear, the skip
     * radius of B's side above) was lost by the vertex search, or has gone:
     * Newton from its parameters tells which */
    for (int k = 0; k < o->nwarm && o->warm && nres < MAXRES; k++) {
        const sh_pair_warm *ws = &o->warm[k];
        nstate s;
        memset(&s, 0, sizeof s);
        s.ca = ws->chart_a ? 1 : 0;
        s.cb = ws->chart_b ? 1 : 0;
        s.u[0] = ws->ta; s.u[1] = ws->pa; s.u[2] = ws->tb; s.u[3] = ws->pb;
        if (!(isfinite(s.u[0]) && isfinite(s.u[1]) && isfinite(s.u[2]) && isfinite(s.u[3])))
            continue;
        wpt xa, xb;
        sh_pair_eval_world(A, s.ca, s.u[0], s.u[1], 1, &xa, w->ew);
        sh_pair_eval_world(B, s.cb, s.u[2], s.u[3], 1, &xb, w->ew);
        int near = 0;
        for (int r = 0; r < nres && !near; r++)
            near = res[r].converged && v3dist(xa.x, res[r].a) <= 0.3 * tnear &&
                   v3dist(xb.x, res[r].b) <= 0.3 * tnear;
        if (near)
            continue;
        /* the seed's gap estimate along B's normal picks the Newton branch */
        double dx[3] = {xa.x[0] - xb.x[0], xa.x[1] - xb.x[1], xa.x[2] - xb.x[2]};
        double val = v3dot(dx, xb.n);
        if (!(val < o->d_contact + tnear))
            continue;   /* moved apart: no contact to find there */
        sh_pair_contact c;
        w->warm_runs++;
        w->cap = res;
        w->ncap = nres;
        solve_seed(A, B, &s, val, tnear, o, &c, w);
        if (!c.converged)
            continue;
        int kink2 = w->has_kink2;
        sh_pair_contact c2 = w->kink2;
        if (add_result(res, &nres, &c, dtol)) {
            if (c.gap < o->d_contact)
                w->warm_found++;
            if (c.gap < 0)
                noverlap++;
        }
        if (kink2 && add_result(res, &nres, &c2, dtol))
            noverlap++;
    }
    /* keep converged contacts below d_contact; drop intersection-curve
     * artefacts (a minimisation ending at ~zero distance next to a
     * penetrating contact) */
    int m = 0;
    for (int r = 0; r < nres; r++) {
        sh_pair_contact *c = &res[r];
        if (!c->converged || !(c->gap < o->d_contact))
            continue;
        if (noverlap && fabs(c->gap) <= o->d_overlap)
            continue;
        res[m++] = *c;
    }
    qsort(res, m, sizeof *res, contact_cmp);
    *n = m;
    for (int r = 0; r < m && r < max_contacts; r++)
        out[r] = res[r];
    w->cap = NULL;   /* res is gone */
    w->ncap = 0;
    return SH_OK;
}

/* ---- warm-started contacts ----------------------------------------------*/
void sh_pair_cache_reset(sh_pair_cache *c)
{
    if (c)
        memset(c, 0, sizeof *c);
}

static void rel_pose(const sh_pair_body *A, const sh_pair_body *B, double R[9], double t[3])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            R[3 * i + j] = A->R[i] * B->R[j] + A->R[3 + i] * B->R[3 + j] + A->R[6 + i] * B->R[6 + j];
    double d[3] = {B->pose.pos[0] - A->pose.pos[0], B->pose.pos[1] - A->pose.pos[1],
                   B->pose.pos[2] - A->pose.pos[2]};
    mattvec(A->R, d, t);
}

int sh_pair_contacts_cached(const sh_pair_body *A, const sh_pair_body *B,
                            const sh_pair_opts *o, double margin,
                            sh_pair_cache *cache, int max_contacts,
                            sh_pair_contact *out, int *n, int *nfull,
                            sh_pair_ws *w, sh_status *st)
{
    if (!A || !B || !o || !n || !w || !cache || (max_contacts > 0 && !out))
        return sh_status_set(st, SH_EUSAGE, "missing argument");
    if (nfull)
        *nfull = 0;
    double R[9], t[3];
    rel_pose(A, B, R, t);
    int full = !cache->valid || !(margin > 0) || cache->margin != margin;
    if (!full) {
        double dt = 0, dr = 0;
        for (int k = 0; k < 3; k++)
            dt += (t[k] - cache->trel[k]) * (t[k] - cache->trel[k]);
        for (int k = 0; k < 9; k++)
            dr += (R[k] - cache->Rrel[k]) * (R[k] - cache->Rrel[k]);
        if (sqrt(dt) + B->radius * sqrt(dr) > margin)
            full = 1;
    }
    if (!full) {
        double size = fmax(A->radius, B->radius), dtol = 1e-7 * size;
        double tnear = A->pose.scale * A->ps->cover + B->pose.scale * B->ps->cover;
        int m = 0;
        for (int r = 0; r < cache->n && !full; r++) {
            sh_pair_contact c = cache->c[r];
            nstate s;
            s.ca = c.chart_a;
            s.cb = c.chart_b;
            s.u[0] = c.ta;
            s.u[1] = c.pa;
            s.u[2] = c.tb;
            s.u[3] = c.pb;
            /* the stored gap decides the system as in the full search (each
             * cached contact is its own: no capture) */
            w->ncap = 0;
            solve_seed(A, B, &s, c.gap, tnear, o, &c, w);
            /* a kink yields two contacts per solve: the full search keeps both */
            if (!c.converged || c.feature == 1 || w->has_kink2) {
                full = 1;
                break;
            }
            int dup = 0;
            for (int q = 0; q < m && !dup; q++)
                dup = same_contact(&c, &cache->c[q], dtol);
            if (!dup)
                cache->c[m++] = c;
        }
        if (!full) {
            cache->n = m;
            int k = 0;
            for (int r = 0; r < m; r++)
                if (cache->c[r].gap < o->d_contact) {
                    if (k < max_contacts)
                        out[k] = cache->c[r];
                    k++;
                }
            /* smallest gaps first */
            if (k > 1 && max_contacts > 1)
                qsort(out, k < max_contacts ? k : max_contacts, sizeof *out, contact_cmp);
            *n = k;
            return SH_OK;
        }
    }
    if (nfull)
        *nfull = 1;
    sh_pair_opts o2 = *o;
    if (margin > 0)
        o2.d_contact += 2 * margin;
    int nn = 0;
    int rc = sh_pair_contacts(A, B, &o2, SH_PAIR_CACHE_MAX, cache->c, &nn, w, st);
    if (rc)
        return rc;
    cache->n = nn < SH_PAIR_CACHE_MAX ? nn : SH_PAIR_CACHE_MAX;
    cache->valid = margin > 0;
    cache->margin = margin;
    memcpy(cache->Rrel, R, sizeof R);
    memcpy(cache->trel, t, sizeof t);
    int k = 0;
    for (int r = 0; r < cache->n; r++)
        if (cache->c[r].gap < o->d_contact) {
            if (k < max_contacts)
                out[k] = cache->c[r];
            k++;
        }
    *n = k;
    return SH_OK;
}

/* ---- global closest points ----------------------------------------------*/
static int coarse_collect(const sh_pair_body *P, const double box[6], const double ctr[3],
                          double srad, double *xw, int *idx)
{
    int cnt = 0;
    double sr2 = srad * srad;
    for (int k = 0; k < CGT; k++)
        for (int l = 0; l < CGP; l++) {
            int v = (2 + 4 * k) * PG + 4 * l;
            double x[3];
            vertex_world(P, v, x);
            if (!in_box(box, x))
                continue;
            double dx = x[0] - ctr[0], dy = x[1] - ctr[1], dz = x[2] - ctr[2];
            if (dx * dx + dy * dy + dz * dz > sr2)
                continue;
            memcpy(xw + 3 * cnt, x, sizeof x);
            idx[cnt++] = k * CGP + l;
        }
    return cnt;
}

static inline int coarse_vertex(int ci) { return (2 + 4 * (ci / CGP)) * PG + 4 * (ci % CGP); }

/* Greedy descent of |x_a - x_b| over 5 x 5 grid patches, alternating. */
static void discrete_descent(const sh_pair_body *A, const sh_pair_body *B, int *va, int *vb)
{
    double xa[3], xb[3];
    vertex_world(A, *va, xa);
    vertex_world(B, *vb, xb);
    double best = v3dist(xa, xb);
    for (int round = 0; round < 64; round++) {
        int moved = 0;
        for (int side = 0; side < 2; side++) {
            const sh_pair_body *P = side ? B : A;
            int *pv = side ? vb : va;
            const double *other = side ? xa : xb;
            int i = *pv / PG, j = *pv % PG, bv = *pv;
            for (int di = -2; di <= 2; di++)
                for (int dj = -2; dj <= 2; dj++) {
                    int u = grid_nb(i, j, di, dj);
                    if (u < 0 || u == *pv) continue;
                    double x[3];
                    vertex_world(P, u, x);
                    double d = v3dist(x, other);
                    if (d < best) {
                        best = d;
                        bv = u;
                    }
                }
            if (bv != *pv) {
                *pv = bv;
                moved = 1;
                vertex_world(P, bv, side ? xb : xa);
            }
        }
        if (!moved)
            break;
    }
}

/* The paper's alternating projections from vertex pair (va, vb). */
static void altproj(const sh_pair_body *A, const sh_pair_body *B, int va, int vb,
                    const sh_pair_opts *o, sh_pair_contact *c, sh_pair_ws *w)
{
    (void)o;
    sh_proj_opts po;
    sh_proj_opts_paper(&po, SH_PROJ_HUWALLNER);
    int ca = 0, cb = 0;
    double ta, pa, tb, pb;
    vertex_param(va, &ta, &pa);
    vertex_param(vb, &tb, &pb);
    double P[3];
    vertex_world(A, va, P);
    int it, conv = 0;
    const double ptol = 1e-5; /* paper's increment rule, rad */
    for (it = 1; it <= 200; it++) {
        double xb[3], q[3], xa[3];
        sh_proj_result r;
        world_to_body(B, P, xb);
        sh_project_point_from(B->shape, xb, cb, tb, pb, &po, &r, w->pw);
        double dtb = fabs(r.theta - tb), dpb = fabs(remainder(r.phi - pb, 2 * M_PI));
        int chb = r.chart != cb;
        cb = r.chart;
        tb = r.theta;
        pb = r.phi;
        body_to_world(B, r.foot, q);
        world_to_body(A, q, xa);
        sh_project_point_from(A->shape, xa, ca, ta, pa, &po, &r, w->pw);
        double dta = fabs(r.theta - ta), dpa = fabs(remainder(r.phi - pa, 2 * M_PI));
        int cha = r.chart != ca;
        ca = r.chart;
        ta = r.theta;
        pa = r.phi;
        body_to_world(A, r.foot, P);
        if (!cha && !chb && dta <= ptol && dpa <= ptol && dtb <= ptol && dpb <= ptol) {
            conv = 1;
            break;
        }
    }
    if (it > 200)
        it = 200;
    nstate s;
    s.ca = ca;
    s.cb = cb;
    s.u[0] = ta;
    s.u[1] = pa;
    s.u[2] = tb;
    s.u[3] = pb;
    sh_pair_eval_world(A, ca, ta, pa, 1, &s.A, w->ew);
    sh_pair_eval_world(B, cb, tb, pb, 1, &s.B, w->ew);
    fill_contact(&s, it, conv, c);
}

int sh_pair_closest(const sh_pair_body *A, const sh_pair_body *B,
                    double d_max, const sh_pair_opts *o, sh_pair_contact *out,
                    int *found, sh_pair_ws *w, sh_status *st)
{
    if (!A || !B || !o || !out || !found || !w || !(d_max >= 0))
        return sh_status_set(st, SH_EUSAGE, "missing argument or bad d_max");
    if (A->shape->N > w->N || B->shape->N > w->N)
        return sh_status_set(st, SH_EUSAGE, "workspace degree %d below shape degree", w->N);
    *found = 0;
    if (!sh_pair_eob(A, B, d_max, NULL))
        return SH_OK;
    double cvA = A->pose.scale * A->ps->cover_c, cvB = B->pose.scale * B->ps->cover_c;
    double rho = d_max + cvA + cvB;
    double boxA[6], boxB[6];
    for (int k = 0; k < 3; k++) {
        boxA[2 * k] = fmax(A->box[2 * k], B->box[2 * k] - rho);
        boxA[2 * k + 1] = fmin(A->box[2 * k + 1], B->box[2 * k + 1] + rho);
        boxB[2 * k] = fmax(B->box[2 * k], A->box[2 * k] - rho);
        boxB[2 * k + 1] = fmin(B->box[2 * k + 1], A->box[2 * k + 1] + rho);
    }
    int na = coarse_collect(A, boxA, B->pose.pos, B->radius + rho, w->cxa, w->cia);
    int nb = coarse_collect(B, boxB, A->pose.pos, A->radius + rho, w->cxb, w->cib);
    if (!na || !nb)
        return SH_OK;
    double dmin = INFINITY;
    for (int i = 0; i < na; i++) {
        double best = INFINITY;
        int bj = 0;
        const double *x = w->cxa + 3 * i;
        for (int j = 0; j < nb; j++) {
            const double *y = w->cxb + 3 * j;
            double dx = x[0] - y[0], dy = x[1] - y[1], dz = x[2] - y[2];
            double e = dx * dx + dy * dy + dz * dz;
            if (e < best) {
                best = e;
                bj = j;
            }
        }
        w->cval[i] = sqrt(best);
        w->cnb[i] = bj;
        dmin = fmin(dmin, w->cval[i]);
    }
    if (dmin > rho)
        return SH_OK;
    /* slot map coarse index -> candidate */
    for (int c = 0; c < CNV; c++)
        w->cslot[c] = -1;
    for (int i = 0; i < na; i++)
        w->cslot[w->cia[i]] = i;
    seed sd[MAXSEED];
    int ns = 0;
    double lim = dmin + cvA + cvB;
    for (int i = 0; i < na && ns < MAXSEED; i++) {
        if (w->cval[i] > lim)
            continue;
        int ci = w->cia[i], k = ci / CGP, l = ci % CGP, local = 1;
        for (int dk = -1; dk <= 1 && local; dk++)
            for (int dl = -1; dl <= 1; dl++) {
                int kk = k + dk, ll = (l + dl + CGP) % CGP;
                if ((!dk && !dl) || kk < 0 || kk >= CGT) continue;
                int s2 = w->cslot[kk * CGP + ll];
                if (s2 >= 0 && w->cval[s2] < w->cval[i]) {
                    local = 0;
                    break;
                }
            }
        if (local) {
            sd[ns].val = w->cval[i];
            sd[ns].v = coarse_vertex(ci);
            sd[ns].nb = coarse_vertex(w->cib[w->cnb[i]]);
            sd[ns].weak = 0;
            ns++;
        }
    }
    qsort(sd, ns, sizeof *sd, seed_cmp);
    if (ns > 8)
        ns = 8;
    sh_pair_contact best;
    int have = 0;
    int pairs[8][2], np = 0;
    for (int k = 0; k < ns; k++) {
        int va = sd[k].v, vb = sd[k].nb;
        discrete_descent(A, B, &va, &vb);
        int dup = 0;
        for (int q = 0; q < np; q++)
            if (pairs[q][0] == va && pairs[q][1] == vb)
                dup = 1;
        if (dup)
            continue;
        pairs[np][0] = va;
        pairs[np][1] = vb;
        np++;
        sh_pair_contact c;
        if (o->method == SH_PAIR_ALTPROJ) {
            altproj(A, B, va, vb, o, &c, w);
        } else {
            nstate s;
            s.ca = s.cb = 0;
            vertex_param(va, &s.u[0], &s.u[1]);
            vertex_param(vb, &s.u[2], &s.u[3]);
            int conv, it = newton4(A, B, 0, &s, o, &conv, 1, NULL, w->ew);
            if (conv == 2) {
                /* linear phase (newton4): the common-normal Newton from
                 * here if its root is a local minimum with a valid
                 * certificate, else the distance Newton on to its end; the
                 * confirming search below finds every closer minimum */
                nstate s5 = s;
                int it5 = newton5(A, B, &s5, o, &conv, NULL, w->ew);
                fill_contact(&s5, it + it5, conv, &c);
                cert_check(A, B, &c);
                it += it5;
                if (!(c.converged && is_contact(A, B, &s5, c.gap, 1, w->ew))) {
                    it += newton4(A, B, 0, &s, o, &conv, 0, NULL, w->ew);
                    fill_contact(&s, it, conv, &c);
                }
            } else {
                fill_contact(&s, it, conv, &c);
            }
            pen_check(A, B, &c, w);
        }
        if (!have || c.gap < best.gap) {
            best = c;
            have = 1;
        }
    }
    if (have && o->method != SH_PAIR_ALTPROJ) {
        /* the fine-grid contact search below the coarse result: every
         * local minimum (and penetration) closer than it */
        sh_pair_opts o2 = *o;
        o2.d_contact = fmin(best.converged ? best.gap : d_max, d_max);
        if (o2.d_contact < 0)
            o2.d_contact = 0;
        o2.d_contact += 1e-9 * fmax(A->radius, B->radius);
        /* touching or crossing (a coarse run ending on the intersection
         * curve, |gap| ~ 0): a penetration hides next to it, and one side's
         * seeds can miss it (bench_pair_check seed 31337, pair 201: a 5.0e-4
         * overlap reported as gap -6e-17); seed from both bodies */
        if (best.converged && fabs(best.gap) <= 1e-9 * fmax(A->radius, B->radius))
            o2.both_sides = 1;
        sh_pair_contact cs[8];
        int n2 = 0;
        sh_pair_contacts(A, B, &o2, 8, cs, &n2, w, NULL);
        if (n2 > 0 && (cs[0].gap < best.gap || !best.converged))
            best = cs[0];
    }
    if (!have || !(best.gap < d_max))
        return SH_OK;
    *out = best;
    *found = 1;
    return SH_OK;
}
