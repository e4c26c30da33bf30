/* Contact force solvers for the DDA step (see lib/ccp.h).
 *
 * The problem is posed on end-of-step velocities (lib/ccp.h).
 * Default ("cone"): projected Gauss-Seidel on the exact Coulomb law with the
 * isotropic cone, one contact at a time: the normal force from the
 * end-of-step gap, then the tangential force projected onto the disc of
 * radius c + mu p_n.  Warm-started from the previous step's forces matched by
 * body pair and contact position, which makes resting contacts converge in a
 * few sweeps.
 *
 * Paper ("paper"): the fixed-tangent variational inequality of Eq. 35-39,
 * solved by the projection-contraction method of He & Liao (2002) with the
 * self-adaptive step, inside the compatibility iteration on
 * tau = c + mu p_n (Zheng et al. 2016).  Variables are scaled by the diagonal
 * of the Delassus operator so that the projection step is dimensionless.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "ccp.h"

struct ccp_ws {
    int cap, nb;
    double *ddf;        /* 6 nb: copy of the force-free increments */
    double *u, *ut, *Fu, *Fut, *e, *d, *tau, *s;   /* 2 per contact */
    double *tdir;       /* paper: 3 per contact, the fixed tangent */
    /* APGD: 3 per contact each (scaled forces z = r / sc, gradients) */
    double *x, *xo, *y, *gx, *gxo, *gy, *q0, *sc, *sfr;
    /* cone (PGS): per contact the rotational Jacobian rows and scaled
     * inverse-inertia columns of both bodies for n, t1, t2, CCP_JAC doubles
     * (lib/ccp.c, pgs_rows), and the wall's velocity term (3) */
    double *jac, *joff;
    double vwall[6];    /* stands in for a wall's velocity: stays zero */
};
#define CCP_JAC 38

ccp_ws *ccp_ws_alloc(int cap, int nb)
{
    ccp_ws *w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    w->cap = cap;
    w->nb = nb;
    w->ddf = malloc((6 * (size_t)nb + 19 * (size_t)cap + 27 * (size_t)cap + (CCP_JAC + 3) * (size_t)cap + 1) *
                    sizeof(double));
    if (!w->ddf) {
        free(w);
        return NULL;
    }
    w->u = w->ddf + 6 * (size_t)nb;
    w->ut = w->u + 2 * (size_t)cap;
    w->Fu = w->ut + 2 * (size_t)cap;
    w->Fut = w->Fu + 2 * (size_t)cap;
    w->e = w->Fut + 2 * (size_t)cap;
    w->d = w->e + 2 * (size_t)cap;
    w->tau = w->d + 2 * (size_t)cap;
    w->s = w->tau + 2 * (size_t)cap;
    w->tdir = w->s + 2 * (size_t)cap;
    w->x = w->tdir + 3 * (size_t)cap;
    w->xo = w->x + 3 * (size_t)cap;
    w->y = w->xo + 3 * (size_t)cap;
    w->gx = w->y + 3 * (size_t)cap;
    w->gxo = w->gx + 3 * (size_t)cap;
    w->gy = w->gxo + 3 * (size_t)cap;
    w->q0 = w->gy + 3 * (size_t)cap;
    w->sc = w->q0 + 3 * (size_t)cap;
    w->sfr = w->sc + 3 * (size_t)cap;
    w->jac = w->sfr + 3 * (size_t)cap;
    w->joff = w->jac + CCP_JAC * (size_t)cap;
    return w;
}

void ccp_ws_free(ccp_ws *w)
{
    if (!w)
        return;
    free(w->ddf);
    free(w);
}

static inline double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static inline void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}
static inline void matvec(const double *M, const double *x, double *y)
{
    for (int i = 0; i < 3; i++)
        y[i] = M[3 * i] * x[0] + M[3 * i + 1] * x[1] + M[3 * i + 2] * x[2];
}

/* relative displacement of A's point w.r.t. B's point along e */
static double rel_disp(const ccp_problem *pr, const dda_contact *c, const double *e)
{
    const double *da = pr->v + 6 * c->a;
    double t[3], ya, yb;
    cross3(da + 3, c->ra, t);
    ya = dot3(e, da) + dot3(e, t);
    if (c->b >= 0) {
        const double *db = pr->v + 6 * c->b;
        cross3(db + 3, c->rb, t);
        yb = dot3(e, db) + dot3(e, t);
    } else {
        yb = pr->wall_vel ? dot3(e, pr->wall_vel + 3 * (-1 - c->b)) : 0.0;
    }
    return ya - yb;
}

/* apply force F (world, on A) to the body increments */
static void apply_force(ccp_problem *pr, const dda_contact *c, const double *F)
{
    double tq[3], dr[3];
    int a = c->a;
    double f = pr->h * pr->inv_mass[a];
    if (f > 0) {
        double *da = pr->v + 6 * a;
        cross3(c->ra, F, tq);
        matvec(pr->Iw_inv + 9 * a, tq, dr);
        for (int k = 0; k < 3; k++) {
            da[k] += f * F[k];
            da[3 + k] += pr->h * dr[k];
        }
    }
    if (c->b >= 0 && pr->inv_mass[c->b] > 0) {
        int b = c->b;
        double *db = pr->v + 6 * b;
        double g = pr->h * pr->inv_mass[b];
        cross3(c->rb, F, tq);
        matvec(pr->Iw_inv + 9 * b, tq, dr);
        for (int k = 0; k < 3; k++) {
            db[k] -= g * F[k];
            db[3 + k] -= pr->h * dr[k];
        }
    }
}

/* diagonal Delassus entry along e (m/N) */
static double delassus(const ccp_problem *pr, const dda_contact *c, const double *e)
{
    double rx[3], t[3], w = 0;
    if (pr->inv_mass[c->a] > 0) {
        cross3(c->ra, e, rx);
        matvec(pr->Iw_inv + 9 * c->a, rx, t);
        w += pr->inv_mass[c->a] + dot3(rx, t);
    }
    if (c->b >= 0 && pr->inv_mass[c->b] > 0) {
        cross3(c->rb, e, rx);
        matvec(pr->Iw_inv + 9 * c->b, rx, t);
        w += pr->inv_mass[c->b] + dot3(rx, t);
    }
    return pr->h * w;
}

static void world_force(const dda_contact *c, const double *p, double *F)
{
    for (int k = 0; k < 3; k++)
        F[k] = p[0] * c->n[k] + p[1] * c->t1[k] + p[2] * c->t2[k];
}

/* warm start: cached world force of the nearest cached contact of the same
 * pair within match_dist (cache and contacts are both in (a, b) order) */
static void warm_start(ccp_problem *pr)
{
    int j0 = 0;
    for (int k = 0; k < pr->nc; k++) {
        dda_contact *c = &pr->c[k];
        c->p[0] = c->p[1] = c->p[2] = 0.0;
        while (j0 < pr->ncache && (pr->cache[j0].a < c->a ||
                                   (pr->cache[j0].a == c->a && pr->cache[j0].b < c->b)))
            j0++;
        double best = pr->match_dist * pr->match_dist;
        int jb = -1;
        double mid[3];
        for (int q = 0; q < 3; q++) mid[q] = 0.5 * (c->pa[q] + c->pb[q]);
        for (int j = j0; j < pr->ncache && pr->cache[j].a == c->a && pr->cache[j].b == c->b; j++) {
            double d2 = 0;
            for (int q = 0; q < 3; q++) {
                double t = pr->cache[j].mid[q] - mid[q];
                d2 += t * t;
            }
            if (d2 < best) {
                best = d2;
                jb = j;
            }
        }
        if (jb < 0)
            continue;
        const double *F = pr->cache[jb].p;
        double pn = dot3(F, c->n);
        if (pn <= 0)
            continue;
        c->p[0] = pn;
        if (c->rows == 3) {
            double pt1 = dot3(F, c->t1), pt2 = dot3(F, c->t2), lim = c->coh + c->mu * pn;
            double l = sqrt(pt1 * pt1 + pt2 * pt2);
            if (l > lim && l > 0) {
                pt1 *= lim / l;
                pt2 *= lim / l;
            }
            c->p[1] = pt1;
            c->p[2] = pt2;
        }
        double Fw[3];
        world_force(c, c->p, Fw);
        apply_force(pr, c, Fw);
    }
}

static void work_terms(ccp_problem *pr, const ccp_ws *w, ccp_result *res)
{
    /* y evaluated on the final increments: friction dissipation -p_t . y_t,
     * normal work p_n y_n, work of moving walls on the bodies F . d_wall */
    (void)w;
    res->friction_work = 0;
    res->normal_work = 0;
    res->wall_work = 0;
    res->n_active = 0;
    for (int k = 0; k < pr->nc; k++) {
        dda_contact *c = &pr->c[k];
        if (c->p[0] > 0)
            res->n_active++;
        double yn = rel_disp(pr, c, c->n);
        res->normal_work += pr->dt * c->p[0] * yn;
        if (c->rows == 3)
            res->friction_work -= pr->dt * (c->p[1] * rel_disp(pr, c, c->t1) + c->p[2] * rel_disp(pr, c, c->t2));
        if (c->b < 0 && pr->wall_vel) {
            double F[3];
            world_force(c, c->p, F);
            res->wall_work -= pr->dt * dot3(F, pr->wall_vel + 3 * (-1 - c->b));
        }
    }
}

/* The rows of contact c for PGS, CCP_JAC doubles: J[0], J[1] = h m_A^-1,
 * h m_B^-1 (0 for a wall or a body of infinite mass), then per direction e
 * in (n, t1, t2) twelve: r_A x e, h I_A^-1 (r_A x e), r_B x e,
 * h I_B^-1 (r_B x e) (zero for a wall).  The relative displacement along e
 * is e . (v_A - v_B) + (r_A x e) . w_A - (r_B x e) . w_B + off_e (off_e:
 * minus the wall's velocity along e); a force increment dp along e adds
 * dp (h m_A^-1 e, h I_A^-1 (r_A x e)) to body A and subtracts the same of
 * B; the diagonal Delassus entry is h m_A^-1 + (r_A x e) . h I_A^-1
 * (r_A x e) + the same of B.  This is the arithmetic of rel_disp,
 * apply_force and delassus above, with the cross products and the 3x3
 * products done once per step instead of in every sweep. */
/* one body's rows for direction e: rx = r x e, wx = h I^-1 rx (zero when
 * the body's mass is infinite, f = h m^-1 <= 0) */
static void pgs_body_rows(const double *r, const double *e, double f, const double *Iw_inv, double h,
                          double *rx, double *wx)
{
    cross3(r, e, rx);
    if (f > 0) {
        matvec(Iw_inv, rx, wx);
        for (int k = 0; k < 3; k++) wx[k] *= h;
    } else {
        wx[0] = wx[1] = wx[2] = 0.0;
    }
}

static void pgs_rows(const ccp_problem *pr, const dda_contact *c, double *J, double *off)
{
    const double *dir[3] = {c->n, c->t1, c->t2};
    double fa = pr->h * pr->inv_mass[c->a], fb = c->b >= 0 ? pr->h * pr->inv_mass[c->b] : 0.0;
    J[0] = fa > 0 ? fa : 0.0;
    J[1] = fb > 0 ? fb : 0.0;
    for (int d = 0; d < 3; d++) {
        const double *e = dir[d];
        double *ra = J + 2 + 12 * d, *rb = ra + 6;
        pgs_body_rows(c->ra, e, fa, pr->Iw_inv + 9 * c->a, pr->h, ra, ra + 3);
        off[d] = 0;
        if (c->b >= 0) {
            pgs_body_rows(c->rb, e, fb, pr->Iw_inv + 9 * c->b, pr->h, rb, rb + 3);
        } else {
            memset(rb, 0, 6 * sizeof *rb);
            if (pr->wall_vel)
                off[d] = -dot3(e, pr->wall_vel + 3 * (-1 - c->b));
        }
    }
}

/* relative displacement along e from the rows R (12 doubles) of e */
static inline double pgs_y(const double *e, const double *R, const double *va, const double *vb)
{
    return (e[0] * (va[0] - vb[0]) + e[1] * (va[1] - vb[1]) + e[2] * (va[2] - vb[2])) +
           (R[0] * va[3] + R[1] * va[4] + R[2] * va[5]) - (R[6] * vb[3] + R[7] * vb[4] + R[8] * vb[5]);
}

static inline double pgs_w(const double *J, const double *R)
{
    return J[0] + J[1] + dot3(R, R + 3) + dot3(R + 6, R + 9);
}

int ccp_solve_cone(ccp_problem *pr, ccp_ws *w, ccp_result *res)
{
    memset(res, 0, sizeof *res);
    memset(w->vwall, 0, sizeof w->vwall);
    for (int k = 0; k < pr->nc; k++) {
        dda_contact *c = &pr->c[k];
        double *J = w->jac + CCP_JAC * (size_t)k;
        pgs_rows(pr, c, J, w->joff + 3 * (size_t)k);
        c->Wn = pgs_w(J, J + 2);
        c->Wt = c->rows == 3 ? 0.5 * (pgs_w(J, J + 14) + pgs_w(J, J + 26)) : 0.0;
    }
    warm_start(pr);
    int it = 0, conv = pr->nc == 0;
    double resid = 0;
    while (!conv && it < pr->max_iter) {
        it++;
        resid = 0;
        for (int k = 0; k < pr->nc; k++) {
            dda_contact *c = &pr->c[k];
            if (!(c->Wn > 0))
                continue;
            const double *J = w->jac + CCP_JAC * (size_t)k, *off = w->joff + 3 * (size_t)k;
            double *va = pr->v + 6 * c->a, *vb = c->b >= 0 ? pr->v + 6 * c->b : w->vwall;
            const double *Rn = J + 2;
            double gn = c->bias + (pgs_y(c->n, Rn, va, vb) + off[0]);
            double pn = c->p[0] - pr->omega * gn / c->Wn;
            if (pn < 0) pn = 0;
            double dpn = pn - c->p[0];
            double r = fabs(dpn) * c->Wn;
            if (dpn != 0) {
                double sa = dpn * J[0], sb = dpn * J[1];
                for (int j = 0; j < 3; j++) {
                    va[j] += sa * c->n[j];
                    va[3 + j] += dpn * Rn[3 + j];
                    vb[j] -= sb * c->n[j];
                    vb[3 + j] -= dpn * Rn[9 + j];
                }
                c->p[0] = pn;
            }
            /* without normal force, cohesion or tangential force the disc
             * has radius 0 and the update below is exactly zero: skip it
             * (an open speculative contact, half of a pile's contacts) */
            if (c->rows == 3 && c->Wt > 0 && (c->p[0] > 0 || c->coh > 0 || c->p[1] != 0 || c->p[2] != 0)) {
                const double *R1 = J + 14, *R2 = J + 26;
                double y1 = pgs_y(c->t1, R1, va, vb) + off[1];
                double y2 = pgs_y(c->t2, R2, va, vb) + off[2];
                double q1 = c->p[1] - y1 / c->Wt, q2 = c->p[2] - y2 / c->Wt;
                double lim = c->coh + c->mu * c->p[0], l = sqrt(q1 * q1 + q2 * q2);
                if (l > lim) {
                    double f = l > 0 ? lim / l : 0.0;
                    q1 *= f;
                    q2 *= f;
                }
                double d1 = q1 - c->p[1], d2 = q2 - c->p[2];
                if (d1 != 0 || d2 != 0) {
                    for (int j = 0; j < 3; j++) {
                        double F = d1 * c->t1[j] + d2 * c->t2[j];
                        va[j] += J[0] * F;
                        va[3 + j] += d1 * R1[3 + j] + d2 * R2[3 + j];
                        vb[j] -= J[1] * F;
                        vb[3 + j] -= d1 * R1[9 + j] + d2 * R2[9 + j];
                    }
                    c->p[1] = q1;
                    c->p[2] = q2;
                }
                double rt = sqrt(d1 * d1 + d2 * d2) * c->Wt;
                if (rt > r) r = rt;
            }
            if (r > resid) resid = r;
        }
        if (resid <= pr->tol)
            conv = 1;
    }
    res->iterations = it;
    res->residual = resid;
    work_terms(pr, w, res);
    return conv ? 0 : 1;
}

/* ---- paper mode -------------------------------------------------------------*/
/* F(u) for u = (p_n, p_t) per contact: relative displacements (g0 + y_n, y_t)
 * scaled by 1/W (force units), from scratch on the force-free increments. */
static void paper_F(ccp_problem *pr, ccp_ws *w, const double *u, double *F)
{
    memcpy(pr->v, w->ddf, 6 * (size_t)pr->nb * sizeof(double));
    for (int k = 0; k < pr->nc; k++) {
        const dda_contact *c = &pr->c[k];
        const double *t = w->tdir + 3 * k;
        double Fw[3];
        for (int j = 0; j < 3; j++) Fw[j] = u[2 * k] * c->n[j] + u[2 * k + 1] * t[j];
        apply_force(pr, c, Fw);
    }
    for (int k = 0; k < pr->nc; k++) {
        const dda_contact *c = &pr->c[k];
        F[2 * k] = (c->bias + rel_disp(pr, c, c->n)) / w->s[2 * k];
        F[2 * k + 1] = c->rows == 3 ? rel_disp(pr, c, w->tdir + 3 * k) / w->s[2 * k + 1] : 0.0;
    }
}

static void paper_project(const ccp_problem *pr, const ccp_ws *w, double *u)
{
    for (int k = 0; k < pr->nc; k++) {
        if (u[2 * k] < 0) u[2 * k] = 0;
        double t = w->tau[k];
        if (u[2 * k + 1] > t) u[2 * k + 1] = t;
        if (u[2 * k + 1] < -t) u[2 * k + 1] = -t;
    }
}

int ccp_solve_paper(ccp_problem *pr, ccp_ws *w, ccp_result *res)
{
    memset(res, 0, sizeof *res);
    const int n2 = 2 * pr->nc;
    memcpy(w->ddf, pr->v, 6 * (size_t)pr->nb * sizeof(double));
    /* fixed tangent from the force-free relative motion (paper Sec. 3.2) */
    for (int k = 0; k < pr->nc; k++) {
        dda_contact *c = &pr->c[k];
        double *t = w->tdir + 3 * k;
        double y1 = rel_disp(pr, c, c->t1), y2 = rel_disp(pr, c, c->t2), l = sqrt(y1 * y1 + y2 * y2);
        for (int j = 0; j < 3; j++)
            t[j] = l > 1e-300 ? (y1 * c->t1[j] + y2 * c->t2[j]) / l : c->t1[j];
        c->Wn = delassus(pr, c, c->n);
        c->Wt = c->rows == 3 ? delassus(pr, c, t) : 1.0;
        w->s[2 * k] = c->Wn > 0 ? c->Wn : 1.0;
        w->s[2 * k + 1] = c->Wt > 0 ? c->Wt : 1.0;
        w->u[2 * k] = w->u[2 * k + 1] = 0.0;
        w->tau[k] = c->coh; /* first compatibility pass: p_n = 0 */
    }
    double beta = 1.0, resid = 0;
    int it = 0, outer = 0, conv = pr->nc == 0;
    while (!conv && outer < 100 && it < pr->max_iter) {
        outer++;
        /* inner: projection-contraction for the VI with fixed tau */
        int inner_conv = 0;
        paper_F(pr, w, w->u, w->Fu);
        while (it < pr->max_iter) {
            it++;
            for (int i = 0; i < n2; i++) w->ut[i] = w->u[i] - beta * w->Fu[i];
            paper_project(pr, w, w->ut);
            paper_F(pr, w, w->ut, w->Fut);
            double ee = 0, dd = 0, ed = 0, fdiff = 0, emax = 0;
            for (int i = 0; i < n2; i++) {
                w->e[i] = w->u[i] - w->ut[i];
                double df = beta * (w->Fu[i] - w->Fut[i]);
                w->d[i] = w->e[i] - df;
                ee += w->e[i] * w->e[i];
                fdiff += df * df;
                double sc = w->s[i] * fabs(w->e[i]) / beta;
                if (sc > emax) emax = sc;
            }
            resid = emax;
            if (emax <= pr->tol) {
                inner_conv = 1;
                break;
            }
            double r = sqrt(fdiff / (ee > 0 ? ee : 1e-300));
            if (r > 0.9) { /* step too long: shrink and retry */
                beta *= 0.7 / r;
                continue;
            }
            for (int i = 0; i < n2; i++) {
                dd += w->d[i] * w->d[i];
                ed += w->e[i] * w->d[i];
            }
            double alpha = dd > 0 ? 1.8 * ed / dd : 0.0;
            for (int i = 0; i < n2; i++) w->u[i] -= alpha * w->d[i];
            paper_F(pr, w, w->u, w->Fu);
            if (r < 0.3)
                beta *= 1.5;
        }
        /* compatibility: tau = c + mu p_n */
        double dtau = 0;
        for (int k = 0; k < pr->nc; k++) {
            const dda_contact *c = &pr->c[k];
            double pn = w->u[2 * k] * 1.0;
            double tn = c->rows == 3 ? c->coh + c->mu * (pn > 0 ? pn : 0) : 0.0;
            double dlt = fabs(tn - w->tau[k]) * w->s[2 * k + 1];
            if (dlt > dtau) dtau = dlt;
            w->tau[k] = tn;
        }
        if (inner_conv && dtau <= pr->tol)
            conv = 1;
    }
    /* final forces and increments */
    paper_project(pr, w, w->u);
    paper_F(pr, w, w->u, w->Fu);
    for (int k = 0; k < pr->nc; k++) {
        dda_contact *c = &pr->c[k];
        const double *t = w->tdir + 3 * k;
        double Fw[3];
        for (int j = 0; j < 3; j++) Fw[j] = w->u[2 * k] * c->n[j] + w->u[2 * k + 1] * t[j];
        c->p[0] = dot3(Fw, c->n);
        c->p[1] = dot3(Fw, c->t1);
        c->p[2] = dot3(Fw, c->t2);
    }
    res->iterations = it;
    res->outer = outer;
    res->residual = resid;
    work_terms(pr, w, res);
    return conv ? 0 : 1;
}

/* ---- APGD (default cone method) -------------------------------------------*/
/* The exact Coulomb law as the fixed point of convex cone complementarity
 * problems (De Saxce's modified velocity u + mu |u_t| e_n): for a frozen
 * s = mu |u_t| each one is min 1/2 r.N r + (q + s e_n).r over the cone K,
 * solved by Nesterov-accelerated projected gradient descent with adaptive
 * step and gradient restart (Mazhar, Heyn, Negrut & Tasora 2015, Alg. 2),
 * Jacobi-scaled (z = r / sc, sc = 1/sqrt(W_nn): unit diagonal).  s is updated
 * from the current velocities whenever the residual of the frozen problem
 * has fallen below half of the Coulomb residual (the mismatch of s is then
 * what is left).  The gradient is affine in z, so the extrapolated point's
 * gradient is combined from the last two (one operator evaluation per
 * iteration, plus any backtracking).  Iterations are counted in operator
 * evaluations, each costing about one Gauss-Seidel sweep. */

/* relative velocity of A's point w.r.t. B's along (n, t1, t2) */
static void rel_vel3(const ccp_problem *pr, const dda_contact *c, double *u)
{
    const double *da = pr->v + 6 * c->a;
    double t[3], y[3];
    cross3(da + 3, c->ra, t);
    for (int j = 0; j < 3; j++) y[j] = da[j] + t[j];
    if (c->b >= 0) {
        const double *db = pr->v + 6 * c->b;
        cross3(db + 3, c->rb, t);
        for (int j = 0; j < 3; j++) y[j] -= db[j] + t[j];
    } else if (pr->wall_vel) {
        const double *wv = pr->wall_vel + 3 * (-1 - c->b);
        for (int j = 0; j < 3; j++) y[j] -= wv[j];
    }
    u[0] = dot3(c->n, y);
    u[1] = dot3(c->t1, y);
    u[2] = dot3(c->t2, y);
}

/* Euclidean projection of p = (p_n, p_t1, p_t2) onto the admissible set
 * {p_n >= 0, |p_t| <= coh + mu p_n} (a cone truncated by p_n >= 0 when
 * coh > 0): in the half-plane (p_n, s = |p_t|) the nearest of the slanted
 * edge and the face p_n = 0. */
static void proj_set(double mu, double coh, int rows, double *p)
{
    if (rows != 3) {
        if (p[0] < 0) p[0] = 0;
        p[1] = p[2] = 0;
        return;
    }
    double n = p[0], s = sqrt(p[1] * p[1] + p[2] * p[2]);
    if (n >= 0 && s <= coh + mu * n)
        return;
    double n1 = (n + mu * (s - coh)) / (1 + mu * mu);
    if (n1 < 0) n1 = 0;
    double s1 = coh + mu * n1;
    double d1 = (n - n1) * (n - n1) + (s - s1) * (s - s1);
    double s2 = s < coh ? s : coh;
    double d2 = n * n + (s - s2) * (s - s2);
    double bn = n1, bs = s1;
    if (d2 < d1) {
        bn = 0;
        bs = s2;
    }
    p[0] = bn;
    if (s > 0) {
        p[1] *= bs / s;
        p[2] *= bs / s;
    } else {
        p[1] = p[2] = 0;
    }
}

/* g = sc (bias e_n + J v(r) + s e_n), r = sc z; pr->v = v(r) on return */
static void apgd_eval(ccp_problem *pr, ccp_ws *w, const double *z, double *g)
{
    memcpy(pr->v, w->ddf, 6 * (size_t)pr->nb * sizeof(double));
    for (int k = 0; k < pr->nc; k++) {
        const dda_contact *c = &pr->c[k];
        double sc = w->sc[k];
        if (!(sc > 0))
            continue;
        double r[3] = {sc * z[3 * k], sc * z[3 * k + 1], sc * z[3 * k + 2]}, F[3];
        if (r[0] == 0 && r[1] == 0 && r[2] == 0)
            continue;
        world_force(c, r, F);
        apply_force(pr, c, F);
    }
    for (int k = 0; k < pr->nc; k++) {
        const dda_contact *c = &pr->c[k];
        double sc = w->sc[k], u[3];
        if (!(sc > 0)) {
            g[3 * k] = g[3 * k + 1] = g[3 * k + 2] = 0;
            continue;
        }
        rel_vel3(pr, c, u);
        g[3 * k] = sc * (u[0] + c->bias + w->sfr[k]);
        g[3 * k + 1] = c->rows == 3 ? sc * u[1] : 0.0;
        g[3 * k + 2] = c->rows == 3 ? sc * u[2] : 0.0;
    }
}

/* natural-map residuals (m/s) at z with gradient g: of the frozen problem
 * (*r_in) and of the Coulomb law itself (returned):
 * max_k W_nn |r - P(r - u'/W_nn)|, u' the (modified) relative velocity */
static double apgd_resid(const ccp_problem *pr, const ccp_ws *w, const double *z, const double *g,
                         double *r_in)
{
    double worst = 0, wi = 0;
    for (int k = 0; k < pr->nc; k++) {
        const dda_contact *c = &pr->c[k];
        double sc = w->sc[k];
        if (!(sc > 0))
            continue;
        double r[3], u[3], p[3];
        for (int j = 0; j < 3; j++) {
            r[j] = sc * z[3 * k + j];
            u[j] = g[3 * k + j] / sc;
        }
        double sc2 = sc * sc;
        for (int pass = 0; pass < 2; pass++) {
            double un = u[0];
            if (pass == 1 && c->rows == 3)
                un += c->mu * sqrt(u[1] * u[1] + u[2] * u[2]) - w->sfr[k];
            p[0] = r[0] - sc2 * un;
            p[1] = r[1] - sc2 * u[1];
            p[2] = r[2] - sc2 * u[2];
            proj_set(c->mu, c->coh, c->rows, p);
            double e = sqrt((r[0] - p[0]) * (r[0] - p[0]) + (r[1] - p[1]) * (r[1] - p[1]) +
                            (r[2] - p[2]) * (r[2] - p[2])) / sc2;
            if (pass == 0 && e > wi) wi = e;
            if (pass == 1 && e > worst) worst = e;
        }
    }
    *r_in = wi;
    return worst;
}

int ccp_solve_apgd(ccp_problem *pr, ccp_ws *w, ccp_result *res)
{
    memset(res, 0, sizeof *res);
    const int nc = pr->nc, n3 = 3 * nc;
    memcpy(w->ddf, pr->v, 6 * (size_t)pr->nb * sizeof(double));
    for (int k = 0; k < nc; k++) {
        dda_contact *c = &pr->c[k];
        c->Wn = delassus(pr, c, c->n);
        c->Wt = c->rows == 3 ? 0.5 * (delassus(pr, c, c->t1) + delassus(pr, c, c->t2)) : 0.0;
        w->sc[k] = c->Wn > 0 ? 1.0 / sqrt(c->Wn) : 0.0;
    }
    if (nc == 0) {
        work_terms(pr, w, res);
        return 0;
    }
    warm_start(pr); /* c->p and pr->v = v(warm start) */
    for (int k = 0; k < nc; k++) {
        dda_contact *c = &pr->c[k];
        double sc = w->sc[k], u[3];
        for (int j = 0; j < 3; j++) w->x[3 * k + j] = sc > 0 ? c->p[j] / sc : 0.0;
        w->sfr[k] = 0;
        if (c->rows == 3) {
            rel_vel3(pr, c, u);
            w->sfr[k] = c->mu * sqrt(u[1] * u[1] + u[2] * u[2]);
        }
    }
    double *x = w->x, *xo = w->xo, *y = w->y, *gx = w->gx, *gxo = w->gxo, *gy = w->gy;
    apgd_eval(pr, w, x, gx);
    int nev = 1, outer = 0, conv = 0;
    double r_in, resid = apgd_resid(pr, w, x, gx, &r_in);
    if (resid <= pr->tol)
        conv = 1;
    memcpy(y, x, n3 * sizeof(double));
    memcpy(gy, gx, n3 * sizeof(double));
    double L = 1.0, theta = 1.0;
    while (!conv && nev < pr->max_iter) {
        memcpy(xo, x, n3 * sizeof(double));
        memcpy(gxo, gx, n3 * sizeof(double));
        for (;;) { /* projected step from y, backtracking on L */
            for (int k = 0; k < nc; k++) {
                const dda_contact *c = &pr->c[k];
                double *xk = x + 3 * k;
                for (int j = 0; j < 3; j++) xk[j] = y[3 * k + j] - gy[3 * k + j] / L;
                double sc = w->sc[k];
                if (sc > 0) {
                    /* the admissible set scales with z = r / sc */
                    double p[3] = {sc * xk[0], sc * xk[1], sc * xk[2]};
                    proj_set(c->mu, c->coh, c->rows, p);
                    for (int j = 0; j < 3; j++) xk[j] = p[j] / sc;
                } else {
                    xk[0] = xk[1] = xk[2] = 0;
                }
            }
            apgd_eval(pr, w, x, gx);
            nev++;
            /* f quadratic: f(x) <= f(y) + gy.(x-y) + L/2 |x-y|^2 is
             * (x-y).(gx-gy) <= L |x-y|^2 (no cancellation) */
            double dg = 0, d2 = 0;
            for (int i = 0; i < n3; i++) {
                double d = x[i] - y[i];
                dg += d * (gx[i] - gy[i]);
                d2 += d * d;
            }
            if (dg <= L * d2 * (1 + 1e-12) || nev >= pr->max_iter)
                break;
            L *= 2;
        }
        resid = apgd_resid(pr, w, x, gx, &r_in);
        if (resid <= pr->tol) {
            conv = 1;
            break;
        }
        if (r_in <= 0.5 * resid) {
            /* the frozen s is what is left: update it, restart */
            outer++;
            for (int k = 0; k < nc; k++) {
                const dda_contact *c = &pr->c[k];
                double sc = w->sc[k];
                if (c->rows != 3 || !(sc > 0))
                    continue;
                double u1 = gx[3 * k + 1] / sc, u2 = gx[3 * k + 2] / sc;
                double sn = c->mu * sqrt(u1 * u1 + u2 * u2);
                gx[3 * k] += sc * (sn - w->sfr[k]);
                w->sfr[k] = sn;
            }
            memcpy(y, x, n3 * sizeof(double));
            memcpy(gy, gx, n3 * sizeof(double));
            theta = 1.0;
            continue;
        }
        double th2 = 0.5 * (-theta * theta + theta * sqrt(theta * theta + 4));
        double bet = theta * (1 - theta) / (theta * theta + th2);
        double gd = 0;
        for (int i = 0; i < n3; i++) gd += gy[i] * (x[i] - xo[i]);
        if (gd > 0) { /* gradient restart */
            memcpy(y, x, n3 * sizeof(double));
            memcpy(gy, gx, n3 * sizeof(double));
            theta = 1.0;
        } else {
            for (int i = 0; i < n3; i++) {
                y[i] = x[i] + bet * (x[i] - xo[i]);
                gy[i] = gx[i] + bet * (gx[i] - gxo[i]);
            }
            theta = th2;
        }
        L *= 0.9;
    }
    /* pr->v = v(x) from the last evaluation */
    for (int k = 0; k < nc; k++) {
        dda_contact *c = &pr->c[k];
        for (int j = 0; j < 3; j++) c->p[j] = w->sc[k] * x[3 * k + j];
    }
    res->iterations = nev;
    res->outer = outer;
    res->residual = resid;
    work_terms(pr, w, res);
    return conv ? 0 : 1;
}

/* natural-map residual (m/s) of the exact Coulomb law at the current forces
 * and velocities pr->v: max_k W_nn |p - P(p - (u + mu |u_t| e_n)/W_nn)|,
 * u = bias e_n + y the relative velocity.  The same measure for every
 * solver (the paper mode's fixed-tangent law is not this one). */
double ccp_cone_residual(const ccp_problem *pr)
{
    double worst = 0;
    for (int k = 0; k < pr->nc; k++) {
        const dda_contact *c = &pr->c[k];
        double W = delassus(pr, c, c->n);
        if (!(W > 0))
            continue;
        double u[3], p[3];
        rel_vel3(pr, c, u);
        u[0] += c->bias;
        if (c->rows == 3)
            u[0] += c->mu * sqrt(u[1] * u[1] + u[2] * u[2]);
        else
            u[1] = u[2] = 0;
        for (int j = 0; j < 3; j++) p[j] = c->p[j] - u[j] / W;
        proj_set(c->mu, c->coh, c->rows, p);
        double e = W * sqrt((c->p[0] - p[0]) * (c->p[0] - p[0]) + (c->p[1] - p[1]) * (c->p[1] - p[1]) +
                            (c->p[2] - p[2]) * (c->p[2] - p[2]));
        if (e > worst) worst = e;
    }
    return worst;
}

/* relative displacement of A's point w.r.t. B's along e for increments dd */
static double rel_inc(const ccp_problem *pr, const double *dd, const dda_contact *c, const double *e)
{
    const double *da = dd + 6 * c->a;
    double t[3], ya, yb;
    cross3(da + 3, c->ra, t);
    ya = dot3(e, da) + dot3(e, t);
    if (c->b >= 0) {
        const double *db = dd + 6 * c->b;
        cross3(db + 3, c->rb, t);
        yb = dot3(e, db) + dot3(e, t);
    } else {
        yb = pr->wall_vel ? pr->dt * dot3(e, pr->wall_vel + 3 * (-1 - c->b)) : 0.0;
    }
    return ya - yb;
}

int ccp_project(ccp_problem *pr, double *dd, double tol_pos, int max_iter)
{
    /* mass-weighted projection: dd += M^-1 J^T lambda, lambda >= 0, so that
     * g0 + J dd >= 0 (Gauss-Seidel on the normal rows only) */
    int it = 0, any = 0;
    for (int k = 0; k < pr->nc; k++) {
        dda_contact *c = &pr->c[k];
        if (c->g0 + rel_inc(pr, dd, c, c->n) < -tol_pos) any = 1;
        c->Wn = delassus(pr, c, c->n) / pr->h; /* M^-1 part only */
    }
    if (!any)
        return 0;
    double *save = pr->v;
    pr->v = dd; /* apply_force acts on pr->v with factor h: use h = 1 */
    double hsave = pr->h;
    pr->h = 1.0;
    for (it = 1; it <= max_iter; it++) {
        double worst = 0;
        for (int k = 0; k < pr->nc; k++) {
            dda_contact *c = &pr->c[k];
            double g = c->g0 + rel_inc(pr, dd, c, c->n);
            if (g >= 0 || !(c->Wn > 0))
                continue;
            double lam = -g / c->Wn;
            double F[3] = {lam * c->n[0], lam * c->n[1], lam * c->n[2]};
            apply_force(pr, c, F);
            if (-g > worst) worst = -g;
        }
        if (worst <= tol_pos)
            break;
    }
    pr->v = save;
    pr->h = hsave;
    return it;
}

int ccp_store_cache(const ccp_problem *pr, dda_cache *cache, int cap)
{
    int n = 0;
    for (int k = 0; k < pr->nc && n < cap; k++) {
        const dda_contact *c = &pr->c[k];
        if (!(c->p[0] > 0))
            continue;
        dda_cache *e = &cache[n++];
        e->a = c->a;
        e->b = c->b;
        for (int j = 0; j < 3; j++) {
            e->mid[j] = 0.5 * (c->pa[j] + c->pb[j]);
            e->n[j] = c->n[j];
        }
        world_force(c, c->p, e->p);
    }
    return n;
}
