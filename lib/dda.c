/* DDA time stepping for rigid SH-bodies (see shdda/dda.h for the method).
 *
 * One step (SPEC §2.5):
 *  1. force-free increments dd_f per body (inertia, gravity, prescribed);
 *  2. broad phase: sweep-and-prune over the external boxes grown by each
 *     body's predicted motion; walls by plane distance / box overlap;
 *  3. narrow phase (shdda/pair.h) at the start-of-step configuration for
 *     candidate pairs, in parallel over a static partition of the pair list
 *     (so the contact list is the same at any thread count);
 *  4. contact forces (lib/ccp.c);
 *  5. Newmark update, rigid motion by the exact rotation, angular momentum
 *     carried through the rotated inertia;
 *  6. statistics (largest overlap = deepest initial gap of this step's
 *     contacts, i.e. the overlap left by the previous step).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <hdf5.h>
#ifdef _OPENMP
#include <omp.h>
#endif
#include "shdda/pair.h"
#include "dda_internal.h"
#include "ccp.h"

#ifndef SOR_OMEGA
#define SOR_OMEGA 1.0
#endif

/* ---- small vector helpers ------------------------------------------------*/
static inline double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static inline void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}
static inline double norm3(const double *a) { return sqrt(dot3(a, a)); }
static void matvec(const double *M, const double *x, double *y)
{
    for (int i = 0; i < 3; i++)
        y[i] = M[3 * i] * x[0] + M[3 * i + 1] * x[1] + M[3 * i + 2] * x[2];
}
/* C = R A R^T */
static void rotate_tensor(const double *R, const double *A, double *C)
{
    double T[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            T[3 * i + j] = R[3 * i] * A[j] + R[3 * i + 1] * A[3 + j] + R[3 * i + 2] * A[6 + j];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = T[3 * i] * R[3 * j] + T[3 * i + 1] * R[3 * j + 1] + T[3 * i + 2] * R[3 * j + 2];
}
/* q <- exp(r) * q (rotation vector r, world frame), renormalised */
static void quat_rotate(double *q, const double *r)
{
    double th = norm3(r), e[4];
    if (th < 1e-300) return;
    double s = sin(0.5 * th) / th;
    e[0] = cos(0.5 * th);
    e[1] = r[0] * s;
    e[2] = r[1] * s;
    e[3] = r[2] * s;
    double w = e[0] * q[0] - e[1] * q[1] - e[2] * q[2] - e[3] * q[3];
    double x = e[0] * q[1] + e[1] * q[0] + e[2] * q[3] - e[3] * q[2];
    double y = e[0] * q[2] - e[1] * q[3] + e[2] * q[0] + e[3] * q[1];
    double z = e[0] * q[3] + e[1] * q[2] - e[2] * q[1] + e[3] * q[0];
    double n = sqrt(w * w + x * x + y * y + z * z);
    q[0] = w / n; q[1] = x / n; q[2] = y / n; q[3] = z / n;
}

/* ---- workspace -----------------------------------------------------------*/
struct sh_dda_ws {
    sh_pair_body *pb;
    sh_wall *pw;
    double *ddf, *dd, *grow, *Rw, *Iw_inv, *Iw, *box, *vv;  /* vv: 6 per body end velocities */
    int *order, *pairs, cap_pairs, npairs;   /* pairs: (a, b) interleaved */
    sh_pair_ws **pws;
    int nthreads;
    dda_contact **tbuf;         /* per thread contact buffers */
    int *tcount, tcap;
    sh_pair_contact *pbuf;      /* per thread scratch, DDA_PER_PAIR each */
    int *pthread, *pstart, *pcount; /* per candidate pair: thread, first
                                   index and number of its contacts (one
                                   allocation, at pthread) */
    int nc;
    dda_contact *c;
    ccp_ws *solver;
    int overflow;
    double *wvel;               /* 3 per wall: prescribed wall velocity */
    ccp_problem last_pr;        /* the last step's contact problem */
    sh_dda_solve_info info;     /* and its solver details */
};

int dda_model_alloc_parts(sh_dda_model *m, sh_status *st)
{
    m->ps = calloc(m->nshapes, sizeof *m->ps);
    if (!m->ps)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    for (int i = 0; i < m->nshapes; i++)
        if (!(m->ps[i] = sh_pair_shape_alloc(m->shapes[i], st)))
            return st && st->code ? st->code : sh_status_set(st, SH_ENOMEM, "contact data for shape %d", i);
    return SH_OK;
}

void sh_dda_model_free(sh_dda_model *m)
{
    if (!m)
        return;
    for (int i = 0; i < m->nshapes; i++) {
        if (m->shapes) sh_shape_free(m->shapes[i]);
        if (m->ps) sh_pair_shape_free(m->ps[i]);
    }
    free(m->shapes);
    free(m->ps);
    free(m->shape);
    free(m->scale);
    free(m->mu);
    free(m->walls);
    free(m);
}

int sh_dda_model_nbodies(const sh_dda_model *m) { return m->nb; }
double sh_dda_model_dt(const sh_dda_model *m) { return m->dt; }
long sh_dda_model_nsteps(const sh_dda_model *m) { return m->nsteps; }
double sh_dda_model_d_overlap(const sh_dda_model *m) { return m->d_overlap; }

int dda_state_alloc(const sh_dda_model *m, sh_dda_state **out)
{
    sh_dda_state *s = calloc(1, sizeof *s);
    if (!s)
        return -1;
    s->pos = calloc(19 * (size_t)m->nb, sizeof(double));
    s->cache = calloc(m->max_contacts, sizeof *s->cache);
    s->seed_ab = calloc(2 * (size_t)m->max_contacts, sizeof *s->seed_ab);
    s->seed = calloc(m->max_contacts, sizeof *s->seed);
    if (!s->pos || !s->cache || !s->seed_ab || !s->seed) {
        sh_dda_state_free(s);
        return -1;
    }
    s->q = s->pos + 3 * (size_t)m->nb;
    s->vel = s->q + 4 * (size_t)m->nb;
    s->omega = s->vel + 3 * (size_t)m->nb;
    s->acc = s->omega + 3 * (size_t)m->nb;
    s->alpha = s->acc + 3 * (size_t)m->nb;
    *out = s;
    return 0;
}

void sh_dda_state_free(sh_dda_state *s)
{
    if (!s)
        return;
    free(s->pos);
    free(s->cache);
    free(s->seed_ab);
    free(s->seed);
    free(s);
}

long sh_dda_state_step(const sh_dda_state *s) { return s->step; }
double sh_dda_state_time(const sh_dda_state *s) { return s->time; }
const double *sh_dda_state_pos(const sh_dda_state *s) { return s->pos; }
const double *sh_dda_state_quat(const sh_dda_state *s) { return s->q; }
const double *sh_dda_state_vel(const sh_dda_state *s) { return s->vel; }
const double *sh_dda_state_omega(const sh_dda_state *s) { return s->omega; }

void sh_dda_state_energy(const sh_dda_model *m, const sh_dda_state *s, sh_energy *e)
{
    *e = s->work;
    e->kinetic = 0;
    e->potential = 0;
    for (int i = 0; i < m->nb; i++) {
        if (m->inv_mass[i] == 0)
            continue;
        double R[9], Iw[9], L[3];
        sh_quat_to_mat(s->q + 4 * i, R);
        rotate_tensor(R, m->Ib + 9 * i, Iw);
        matvec(Iw, s->omega + 3 * i, L);
        e->kinetic += 0.5 * m->mass[i] * dot3(s->vel + 3 * i, s->vel + 3 * i) +
                      0.5 * dot3(s->omega + 3 * i, L);
        if (m->has_gravity)
            e->potential -= m->mass[i] * dot3(m->g, s->pos + 3 * i);
    }
}

sh_dda_ws *sh_dda_ws_alloc(const sh_dda_model *m)
{
    sh_dda_ws *w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    int nb = m->nb, nw = m->nw;
    int Nmax = 0;
    for (int i = 0; i < m->nshapes; i++)
        if (m->shapes[i]->N > Nmax) Nmax = m->shapes[i]->N;
    w->nthreads = m->nthreads;
    w->pb = calloc(nb, sizeof *w->pb);
    w->pw = calloc(nw ? nw : 1, sizeof *w->pw);
    w->ddf = calloc((size_t)nb * (6 + 6 + 1 + 9 + 9 + 9 + 6 + 6), sizeof(double));
    w->cap_pairs = 24 * nb + 8 * nb * (nw < 8 ? nw : 8) + 64;
    w->order = calloc((size_t)nb + 2 * (size_t)w->cap_pairs, sizeof(int));
    w->pws = calloc(w->nthreads, sizeof *w->pws);
    w->tbuf = calloc(w->nthreads, sizeof *w->tbuf);
    w->tcount = calloc(w->nthreads, sizeof(int));
    w->tcap = m->max_contacts;
    w->pbuf = calloc((size_t)w->nthreads * DDA_PER_PAIR, sizeof *w->pbuf);
    w->c = calloc(m->max_contacts, sizeof *w->c);
    w->pthread = calloc(3 * (size_t)w->cap_pairs, sizeof(int));
    if (!w->pthread) {
        free(w->c);
        w->c = NULL;
    }
    w->solver = ccp_ws_alloc(m->max_contacts, nb);
    w->wvel = calloc(3 * (size_t)(nw ? nw : 1), sizeof(double));
    if (!w->wvel || !w->pb || !w->pw || !w->ddf || !w->order || !w->pws || !w->tbuf || !w->tcount ||
        !w->pbuf || !w->c || !w->solver) {
        sh_dda_ws_free(w);
        return NULL;
    }
    for (int t = 0; t < w->nthreads; t++) {
        w->pws[t] = sh_pair_ws_alloc(Nmax);
        w->tbuf[t] = calloc(w->tcap, sizeof(dda_contact));
        if (!w->pws[t] || !w->tbuf[t]) {
            sh_dda_ws_free(w);
            return NULL;
        }
    }
    w->dd = w->ddf + 6 * (size_t)nb;
    w->grow = w->dd + 6 * (size_t)nb;
    w->Rw = w->grow + nb;
    w->Iw_inv = w->Rw + 9 * (size_t)nb;
    w->Iw = w->Iw_inv + 9 * (size_t)nb;
    w->box = w->Iw + 9 * (size_t)nb;
    w->vv = w->box + 6 * (size_t)nb;
    w->pairs = w->order + nb;
    w->pstart = w->pthread + w->cap_pairs;
    w->pcount = w->pstart + w->cap_pairs;
    return w;
}

void sh_dda_ws_free(sh_dda_ws *w)
{
    if (!w)
        return;
    for (int t = 0; t < w->nthreads; t++) {
        if (w->pws) sh_pair_ws_free(w->pws[t]);
        if (w->tbuf) free(w->tbuf[t]);
    }
    free(w->pws);
    free(w->tbuf);
    free(w->tcount);
    free(w->pbuf);
    free(w->pb);
    free(w->pw);
    free(w->ddf);
    free(w->order);
    free(w->c);
    free(w->pthread);
    ccp_ws_free(w->solver);
    free(w->wvel);
    free(w);
}

void sh_dda_last_solve(const sh_dda_ws *w, sh_dda_solve_info *info)
{
    *info = w->info;
    info->cone_residual = NAN;
    if (w->last_pr.c && w->info.cone_residual == 0) /* cone law: measured on demand */
        info->cone_residual = ccp_cone_residual(&w->last_pr);
}

void sh_dda_state_copy(const sh_dda_model *m, sh_dda_state *dst, const sh_dda_state *src)
{
    dst->step = src->step;
    dst->time = src->time;
    memcpy(dst->pos, src->pos, 19 * (size_t)m->nb * sizeof(double));
    dst->ncache = src->ncache;
    memcpy(dst->cache, src->cache, (size_t)m->max_contacts * sizeof *dst->cache);
    dst->nseed = src->nseed;
    memcpy(dst->seed_ab, src->seed_ab, 2 * (size_t)m->max_contacts * sizeof *dst->seed_ab);
    memcpy(dst->seed, src->seed, (size_t)m->max_contacts * sizeof *dst->seed);
    dst->work = src->work;
}

/* ---- contact frame --------------------------------------------------------*/
static void tangent_basis(const double *n, double *t1, double *t2)
{
    double a[3] = {0, 0, 0};
    int k = fabs(n[0]) <= fabs(n[1]) ? (fabs(n[0]) <= fabs(n[2]) ? 0 : 2) : (fabs(n[1]) <= fabs(n[2]) ? 1 : 2);
    a[k] = 1.0;
    cross3(a, n, t1);
    double l = norm3(t1);
    for (int i = 0; i < 3; i++) t1[i] /= l;
    cross3(n, t1, t2);
}

/* sort key for sweep-and-prune: xmin, ties by index (deterministic) */
static const double *sap_key;
static int sap_cmp(const void *pa, const void *pb)
{
    int a = *(const int *)pa, b = *(const int *)pb;
    double xa = sap_key[6 * a], xb = sap_key[6 * b];
    if (xa < xb) return -1;
    if (xa > xb) return 1;
    return (a > b) - (a < b);
}
static int pair_cmp(const void *pa, const void *pb)
{
    const int *a = pa, *b = pb;
    if (a[0] != b[0]) return a[0] - b[0];
    return a[1] - b[1];
}

/* contact parameters for materials ma, mb */
static void contact_params(const sh_dda_model *m, int ma, int mb, double r_small, double *mu, double *coh)
{
    *mu = m->mu[ma * m->nmat + mb];
    /* cohesion (Pa) acts over a nominal contact area pi (0.1 r)^2, r the
     * smaller body's inner radius (documented in docs/DDA.md) */
    double c = m->coh[ma * m->nmat + mb];
    *coh = c > 0 ? c * M_PI * (0.1 * r_small) * (0.1 * r_small) : 0.0;
}

/* first warm seed of pair (a, b) or later (seeds are in (a, b) order) */
static int seed_lower(const sh_dda_state *s, int a, int b)
{
    int lo = 0, hi = s->nseed;
    while (lo < hi) {
        int mid = lo + (hi - lo) / 2, ma = s->seed_ab[2 * mid], mb = s->seed_ab[2 * mid + 1];
        if (ma < a || (ma == a && mb < b))
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

/* fill a dda_contact from a pair/wall contact */
static void make_contact(const sh_dda_model *m, const sh_dda_state *s, const sh_dda_ws *w,
                         int a, int b, const sh_pair_contact *pc, dda_contact *c)
{
    memset(c, 0, sizeof *c);
    c->a = a;
    c->b = b;
    memcpy(c->pa, pc->a, sizeof c->pa);
    memcpy(c->pb, pc->b, sizeof c->pb);
    memcpy(c->n, pc->n, sizeof c->n);
    c->g0 = pc->gap;
    for (int k = 0; k < 3; k++) {
        c->ra[k] = pc->a[k] - s->pos[3 * a + k];
        c->rb[k] = b >= 0 ? pc->b[k] - s->pos[3 * b + k] : 0.0;
    }
    c->ta = pc->ta; c->pha = pc->pa; c->ca = pc->chart_a;
    c->tb = pc->tb; c->phb = pc->pb; c->cb = pc->chart_b;
    int mb = b >= 0 ? m->material[b] : m->walls[-1 - b].material;
    double rs = b >= 0 ? fmin(m->r_in[a], m->r_in[b]) : m->r_in[a];
    contact_params(m, m->material[a], mb, rs, &c->mu, &c->coh);
    c->rows = (c->mu > 0 || c->coh > 0) ? 3 : 1;
    tangent_basis(c->n, c->t1, c->t2);
    (void)w;
}

/* start-of-step relative normal velocity of A's point w.r.t. B's (walls:
 * their prescribed velocity) */
static double rel_normal_velocity(const sh_dda_state *s, const dda_contact *c)
{
    double w[3], va[3], vb[3] = {0, 0, 0};
    cross3(s->omega + 3 * c->a, c->ra, w);
    for (int k = 0; k < 3; k++) va[k] = s->vel[3 * c->a + k] + w[k];
    if (c->b >= 0) {
        cross3(s->omega + 3 * c->b, c->rb, w);
        for (int k = 0; k < 3; k++) vb[k] = s->vel[3 * c->b + k] + w[k];
    }
    return dot3(c->n, va) - dot3(c->n, vb);
}

/* linearised end-of-step gap g0 + J dd of contact c (walls: their
 * prescribed motion in the step) */
static double end_gap(const ccp_problem *pr, const double *dd, const dda_contact *c)
{
    const double *da = dd + 6 * c->a;
    double t[3], ya, yb = 0;
    cross3(da + 3, c->ra, t);
    ya = dot3(c->n, da) + dot3(c->n, t);
    if (c->b >= 0) {
        const double *db = dd + 6 * c->b;
        cross3(db + 3, c->rb, t);
        yb = dot3(c->n, db) + dot3(c->n, t);
    } else if (pr->wall_vel) {
        yb = pr->dt * dot3(c->n, pr->wall_vel + 3 * (-1 - c->b));
    }
    return c->g0 + ya - yb;
}

/* The paper's separation-based scheme (Sec. 4.2, Fig. 15): while a pair of
 * bodies overlaps at the end of the step, move both back by -k dd_last (each
 * free body of an overlapping contact, once per cycle; k = overlap_k, 0.4),
 * at most back to the start of the step.  The overlap check is the
 * linearised end gap of this step's contacts (see docs/DDA.md).  Positions
 * only: the velocities are left as the step computed them.  Returns the
 * number of cycles. */
static int separate(const sh_dda_model *m, const ccp_problem *pr, sh_dda_ws *w, double tol)
{
    const double k = m->overlap_k;
    int ncyc = 0;
    /* w->grow (the predicted motion, no longer needed) holds each body's
     * fraction of dd already taken back */
    for (int i = 0; i < m->nb; i++) w->grow[i] = 0;
    for (int cyc = 0; cyc < 8; cyc++) {
        int any = 0;
        for (int q = 0; q < pr->nc; q++) {
            const dda_contact *c = &pr->c[q];
            if (end_gap(pr, w->dd, c) >= -tol)
                continue;
            int bs[2] = {c->a, c->b};
            for (int j = 0; j < 2; j++) {
                int i = bs[j];
                if (i < 0 || m->inv_mass[i] == 0 || w->grow[i] >= 1.0 || w->grow[i] < 0)
                    continue;
                w->grow[i] = -1 - w->grow[i]; /* mark: taken back this cycle */
                any = 1;
            }
        }
        if (!any)
            break;
        ncyc++;
        for (int i = 0; i < m->nb; i++) {
            if (w->grow[i] >= 0)
                continue;
            double done = -1 - w->grow[i], next = fmin(done + k, 1.0);
            /* dd_now = (1 - done) dd_orig  ->  (1 - next) dd_orig */
            double f = done < 1.0 ? (1.0 - next) / (1.0 - done) : 0.0;
            for (int j = 0; j < 6; j++) w->dd[6 * i + j] *= f;
            w->grow[i] = next;
        }
    }
    return ncyc;
}

/* ---- one step --------------------------------------------------------------*/
int sh_dda_step(const sh_dda_model *m, sh_dda_state *s, sh_dda_ws *w,
                sh_step_stats *stats, sh_status *st)
{
    const int nb = m->nb;
    const double dt = m->dt, beta = m->beta, gamma = m->gamma, bdt2 = beta * dt * dt;
    const double a0c = dt * dt * (0.5 - beta), h = gamma * dt;
    memset(stats, 0, sizeof *stats);

    /* 1. force-free increments and posed bodies */
    for (int i = 0; i < nb; i++) {
        double *f = w->ddf + 6 * i;
        double R[9];
        sh_quat_to_mat(s->q + 4 * i, R);
        memcpy(w->Rw + 9 * i, R, sizeof R);
        rotate_tensor(R, m->Ib + 9 * i, w->Iw + 9 * i);
        if (m->inv_mass[i] > 0) {
            rotate_tensor(R, m->Ib_inv + 9 * i, w->Iw_inv + 9 * i);
            for (int k = 0; k < 3; k++) {
                f[k] = dt * s->vel[3 * i + k] + a0c * s->acc[3 * i + k] + bdt2 * m->g[k];
                f[3 + k] = dt * s->omega[3 * i + k] + a0c * s->alpha[3 * i + k];
                w->vv[6 * i + k] = s->vel[3 * i + k] + dt * (1 - gamma) * s->acc[3 * i + k] + h * m->g[k];
                w->vv[6 * i + 3 + k] = s->omega[3 * i + k] + dt * (1 - gamma) * s->alpha[3 * i + k];
            }
        } else {
            memset(w->Iw_inv + 9 * i, 0, 9 * sizeof(double));
            for (int k = 0; k < 3; k++) {
                f[k] = m->motion[i] == 2 ? dt * m->presc_vel[3 * i + k] : 0.0;
                f[3 + k] = m->motion[i] == 2 ? dt * m->presc_omega[3 * i + k] : 0.0;
                w->vv[6 * i + k] = f[k] / dt;
                w->vv[6 * i + 3 + k] = f[3 + k] / dt;
            }
        }
        for (int k = 0; k < 6; k++)
            if (!isfinite(f[k]) || !isfinite(s->pos[3 * i + k % 3]))
                return sh_status_set(st, SH_EINVAL, "step %ld: body %d: state is not finite", s->step, i);
        double mv = norm3(f) + norm3(f + 3) * m->r_out[i];
        w->grow[i] = mv;
        if (m->inv_mass[i] > 0 && mv > m->max_move * m->r_in[i])
            return sh_status_set(st, SH_EINVAL,
                                 "step %ld: body %d would move %.3g m in one step, more than %.2g of its "
                                 "inner radius %.3g m: the time step dt = %g s is too large for this scene",
                                 s->step, i, mv, m->max_move, m->r_in[i], dt);
        sh_pose p;
        memcpy(p.pos, s->pos + 3 * i, sizeof p.pos);
        memcpy(p.q, s->q + 4 * i, sizeof p.q);
        p.scale = m->scale[i];
        int rc = sh_pair_body_set(&w->pb[i], m->shapes[m->shape[i]], m->ps[m->shape[i]], &p, st);
        if (rc)
            return rc;
    }
    for (int k = 0; k < m->nw; k++) {
        const dda_wall *d = &m->walls[k];
        double sh[3] = {0, 0, 0};
        if (d->moving)
            for (int j = 0; j < 3; j++) sh[j] = d->vel[j] * s->time;
        int rc;
        if (d->kind == 0) {
            double p[3] = {d->p[0] + sh[0], d->p[1] + sh[1], d->p[2] + sh[2]};
            rc = sh_wall_plane(&w->pw[k], p, d->n, st);
        } else {
            double v[3 * DDA_MAXV];
            for (int j = 0; j < d->nv; j++)
                for (int c = 0; c < 3; c++) v[3 * j + c] = d->v[j][c] + sh[c];
            rc = sh_wall_polygon(&w->pw[k], d->nv, v, st);
        }
        if (rc)
            return rc;
    }

    /* 2. broad phase: boxes grown by predicted motion + a floor */
    double floor_d = isfinite(m->d_contact) ? m->d_contact : 0.01 * m->size_min;
    for (int i = 0; i < nb; i++) {
        double g = 2.0 * w->grow[i] + floor_d;
        for (int k = 0; k < 3; k++) {
            w->box[6 * i + 2 * k] = w->pb[i].box[2 * k] - g;
            w->box[6 * i + 2 * k + 1] = w->pb[i].box[2 * k + 1] + g;
        }
        w->order[i] = i;
    }
    sap_key = w->box;
    qsort(w->order, nb, sizeof(int), sap_cmp);
    int np = 0;
    w->overflow = 0;
    for (int oi = 0; oi < nb; oi++) {
        int i = w->order[oi];
        const double *bi = w->box + 6 * i;
        for (int oj = oi + 1; oj < nb; oj++) {
            int j = w->order[oj];
            const double *bj = w->box + 6 * j;
            if (bj[0] > bi[1])
                break;
            if (bj[2] > bi[3] || bj[3] < bi[2] || bj[4] > bi[5] || bj[5] < bi[4])
                continue;
            if (m->inv_mass[i] == 0 && m->inv_mass[j] == 0)
                continue;
            if (np >= w->cap_pairs) { w->overflow = 1; break; }
            w->pairs[2 * np] = i < j ? i : j;
            w->pairs[2 * np + 1] = i < j ? j : i;
            np++;
        }
    }
    /* canonical order of body pairs (then walls): (a, b) ascending */
    qsort(w->pairs, np, 2 * sizeof(int), pair_cmp);
    for (int i = 0; i < nb && !w->overflow; i++) {
        if (m->inv_mass[i] == 0)
            continue;
        const double *bi = w->box + 6 * i;
        double reach = 2.0 * w->grow[i] + floor_d;
        for (int k = 0; k < m->nw; k++) {
            const sh_wall *wl = &w->pw[k];
            double dist = dot3(wl->n, s->pos + 3 * i) - dot3(wl->n, wl->p);
            if (dist - m->r_out[i] > reach + (m->walls[k].moving ? norm3(m->walls[k].vel) * dt * 2 : 0))
                continue;
            if (wl->kind == SH_WALL_POLYGON &&
                (wl->box[0] > bi[1] + reach || wl->box[1] < bi[0] - reach || wl->box[2] > bi[3] + reach ||
                 wl->box[3] < bi[2] - reach || wl->box[4] > bi[5] + reach || wl->box[5] < bi[4] - reach))
                continue;
            if (np >= w->cap_pairs) { w->overflow = 1; break; }
            w->pairs[2 * np] = i;
            w->pairs[2 * np + 1] = -1 - k;
            np++;
        }
    }
    if (w->overflow)
        return sh_status_set(st, SH_ERANGE, "step %ld: more than %d candidate pairs", s->step, w->cap_pairs);
    w->npairs = np;

    /* 3. narrow phase over the candidate pairs (dynamic schedule below):
     * the full search for every pair every step; no per-pair cache is kept
     * (docs/DDA.md) */
    int T = w->nthreads;
    int fail = 0, warm_runs = 0, warm_found = 0;
    /* dynamic schedule (a pair in contact costs far more than one found
     * apart, so a static split leaves a thread idle); each pair's contacts land
     * contiguously in its thread's buffer, and are merged below in pair
     * order: the contact list is the same at any thread count and schedule.
     * Few pairs: one thread (a parallel region costs more than they do). */
#pragma omp parallel num_threads(T) if (T > 1 && np >= 64)
    {
#ifdef _OPENMP
        int t = omp_get_thread_num();
#else
        int t = 0;
#endif
        int cnt = 0, tfail = 0, truns = 0, tfound = 0;
        sh_pair_contact *buf = w->pbuf + (size_t)t * DDA_PER_PAIR;
#pragma omp for schedule(dynamic, 4) nowait
        for (int k = 0; k < np; k++) {
            int a = w->pairs[2 * k], b = w->pairs[2 * k + 1];
            w->pthread[k] = t;
            w->pstart[k] = cnt;
            w->pcount[k] = 0;
            sh_pair_opts o;
            double size = b >= 0 ? fmax(m->r_out[a], m->r_out[b]) : m->r_out[a];
            sh_pair_opts_default(&o, size);
            double rel;
            if (b >= 0) {
                double du[3];
                for (int c = 0; c < 3; c++) du[c] = w->ddf[6 * a + c] - w->ddf[6 * b + c];
                rel = norm3(du) + norm3(w->ddf + 6 * a + 3) * m->r_out[a] + norm3(w->ddf + 6 * b + 3) * m->r_out[b];
            } else {
                const dda_wall *d = &m->walls[-1 - b];
                double du[3];
                for (int c = 0; c < 3; c++) du[c] = w->ddf[6 * a + c] - (d->moving ? d->vel[c] * dt : 0.0);
                rel = norm3(du) + norm3(w->ddf + 6 * a + 3) * m->r_out[a];
            }
            /* detection distance: twice the predicted relative motion plus
             * the broad phase's floor (1 % of the smallest inner radius, for
             * what the force-free prediction misses); searched penetration:
             * 2 % of the pair's size, at least 20 x the overlap warning
             * threshold (the deepest overlap of any bench drop is 1.3 % of
             * r_min).  Both were 5 % until 2026-12-19: the same contacts
             * that matter and the same largest overlaps, at 1.25-1.7x the cost
             * (docs/DDA.md, "Detection distance"). */
            o.d_contact = isfinite(m->d_contact) ? fmax(m->d_contact, 2.0 * rel) : 2.0 * rel + floor_d;
            o.max_pen = fmax(0.02 * size, 20 * m->d_overlap);
            o.both_sides = m->both_sides;
            int n = 0, rc;
            /* the full search every step, at this step's d_contact.  The
             * warm-started sh_pair_contacts_cached is not used: its margin
             * follows the step's motion, so it never hit and only widened
             * the search by 2 margins (1000 grains x 1000 steps: 38.7 s
             * with it, 32 s without, same contacts and overlaps; refining
             * stored contacts without a search misses minima born between
             * searches, docs/DDA.md).  No per-pair cache is kept. */
            if (b >= 0) {
                /* warm seeds: this pair's contacts of the last step */
                int j0 = seed_lower(s, a, b), j1 = j0;
                while (j1 < s->nseed && s->seed_ab[2 * j1] == a && s->seed_ab[2 * j1 + 1] == b)
                    j1++;
                o.warm = s->seed + j0;
                o.nwarm = j1 - j0;
                rc = sh_pair_contacts(&w->pb[a], &w->pb[b], &o, DDA_PER_PAIR, buf, &n, w->pws[t], NULL);
                int wr, wf;
                sh_pair_ws_warm_stats(w->pws[t], &wr, &wf);
                truns += wr;
                tfound += wf;
            } else {
                rc = sh_wall_contacts(&w->pb[a], &w->pw[-1 - b], &o, DDA_PER_PAIR, buf, &n, w->pws[t], NULL);
            }
            if (rc) { tfail |= 1; continue; }
            if (n > DDA_PER_PAIR) n = DDA_PER_PAIR;
            for (int q = 0; q < n; q++) {
                if (cnt >= w->tcap) { tfail |= 2; break; }
                make_contact(m, s, w, a, b, &buf[q], &w->tbuf[t][cnt++]);
                w->pcount[k]++;
            }
        }
        w->tcount[t] = cnt;
#pragma omp atomic
        warm_runs += truns;
#pragma omp atomic
        warm_found += tfound;
        if (tfail) {
#pragma omp atomic
            fail |= tfail;
        }
    }
    if (fail & 2)
        return sh_status_set(st, SH_ERANGE, "step %ld: more than %d contacts (raise --max-contacts)", s->step, w->tcap);
    if (fail & 1)
        return sh_status_set(st, SH_EUSAGE, "step %ld: contact detection failed", s->step);
    int nc = 0;
    for (int k = 0; k < np; k++) {
        int q = w->pcount[k];
        if (!q)
            continue;
        if (nc + q > m->max_contacts)
            return sh_status_set(st, SH_ERANGE, "step %ld: more than %d contacts (raise --max-contacts)", s->step, m->max_contacts);
        memcpy(w->c + nc, w->tbuf[w->pthread[k]] + w->pstart[k], q * sizeof(dda_contact));
        nc += q;
    }
    w->nc = nc;
    double max_ov = 0;
    for (int k = 0; k < nc; k++)
        if (-w->c[k].g0 > max_ov) max_ov = -w->c[k].g0;

    /* 4. contact forces on end-of-step velocities.  Normal condition
     * bias + y_n >= 0 on the end relative normal velocity y_n:
     *  default (Moreau-Jean style): bias = max(g0, 0)/dt -- a speculative
     *    contact may close its gap within the step, a closed one ends the
     *    step at rest relative to the other body (plastic impact), or
     *    rebounds with -e v0n when the scene sets a restitution e;
     *  paper: the paper's position-level condition on the end gap,
     *    g0 + dt (v0n + y_n)/2 >= 0 with the trapezoidal positions of
     *    Newmark gamma = 1, beta = 1/2, i.e. bias = 2 g0/dt + v0n (this
     *    makes impacts elastic: see docs/DDA.md). */
    for (int k = 0; k < nc; k++) {
        dda_contact *c = &w->c[k];
        double v0n = rel_normal_velocity(s, c);
        if (m->solver == SH_SOLVER_PAPER) {
            c->bias = 2.0 * c->g0 / dt + v0n;
        } else {
            c->bias = c->g0 > 0 ? c->g0 / dt : 0.0;
            if (m->restitution > 0 && v0n < 0 && c->g0 + dt * v0n < 0)
                c->bias = fmin(c->bias, m->restitution * v0n);
        }
    }
    ccp_problem pr = {
        .nb = nb, .nc = nc, .c = w->c, .v = w->vv, .inv_mass = m->inv_mass, .Iw_inv = w->Iw_inv,
        .h = h, .dt = dt, .tol = m->tol / dt, .max_iter = m->max_iter, .omega = SOR_OMEGA, .cache = s->cache,
        .ncache = s->ncache, .match_dist = 0.05 * m->size_min, .wall_vel = NULL,
    };
    for (int k = 0; k < m->nw; k++)
        for (int c = 0; c < 3; c++) w->wvel[3 * k + c] = m->walls[k].moving ? m->walls[k].vel[c] : 0.0;
    pr.wall_vel = w->wvel;
    ccp_result res;
    int rc_solve = m->solver == SH_SOLVER_PAPER         ? ccp_solve_paper(&pr, w->solver, &res)
                   : m->cone_method == SH_SOLVER_APGD ? ccp_solve_apgd(&pr, w->solver, &res)
                                                      : ccp_solve_cone(&pr, w->solver, &res);

    /* 5. Newmark: a1 from the end velocity, increments dd from a1 */
    for (int i = 0; i < nb; i++) {
        double *d = w->dd + 6 * i;
        const double *v1 = w->vv + 6 * i;
        if (m->inv_mass[i] > 0) {
            for (int k = 0; k < 3; k++) {
                double a1 = (v1[k] - s->vel[3 * i + k] - dt * (1 - gamma) * s->acc[3 * i + k]) / h;
                d[k] = dt * s->vel[3 * i + k] + a0c * s->acc[3 * i + k] + bdt2 * a1;
                s->acc[3 * i + k] = a1;
                double al1 = (v1[3 + k] - s->omega[3 * i + k] - dt * (1 - gamma) * s->alpha[3 * i + k]) / h;
                d[3 + k] = dt * s->omega[3 * i + k] + a0c * s->alpha[3 * i + k] + bdt2 * al1;
                s->alpha[3 * i + k] = al1;
            }
        } else {
            memcpy(d, w->ddf + 6 * i, 6 * sizeof(double));
        }
    }
    /* default mode: the rotation increment by the midpoint rule on the
     * angular momentum, dr = dt I(R_1/2)^-1 (L0 + L1)/2 with R_1/2 =
     * exp(dr/2) R0 (fixed point, 3 passes: contraction ~ |dr|), instead of
     * Newmark's dt I0^-1 (L0 + L1)/2 with the start-of-step inertia: second
     * order and time-symmetric for the free rigid body, so the rotational
     * energy no longer drifts at O(dt).  The paper mode keeps Eq. 16/18. */
    if (m->solver != SH_SOLVER_PAPER)
        for (int i = 0; i < nb; i++) {
            if (!(m->inv_mass[i] > 0))
                continue;
            double *d = w->dd + 6 * i, Lm[3], L1[3], base[3], t[3];
            matvec(w->Iw + 9 * i, s->omega + 3 * i, Lm);
            matvec(w->Iw + 9 * i, w->vv + 6 * i + 3, L1);
            for (int k = 0; k < 3; k++) Lm[k] = 0.5 * (Lm[k] + L1[k]);
            if (Lm[0] == 0 && Lm[1] == 0 && Lm[2] == 0)
                continue;
            matvec(w->Iw_inv + 9 * i, Lm, t);
            for (int k = 0; k < 3; k++) base[k] = d[3 + k] - dt * t[k]; /* the non-inertial part */
            for (int pass = 0; pass < 3; pass++) {
                double hr[3] = {0.5 * d[3], 0.5 * d[4], 0.5 * d[5]}, q[4] = {1, 0, 0, 0}, Rh[9], Im[9];
                quat_rotate(q, hr);
                sh_quat_to_mat(q, Rh);
                rotate_tensor(Rh, w->Iw_inv + 9 * i, Im);
                matvec(Im, Lm, t);
                for (int k = 0; k < 3; k++) d[3 + k] = base[k] + dt * t[k];
            }
        }
    /* position correction of what the step leaves overlapping (no velocity
     * change, so no kinetic energy is added) */
    int nproj = (nc && m->solver != SH_SOLVER_PAPER) ? ccp_project(&pr, w->dd, 1e-3 * m->d_overlap, 200) : 0;
    int nsep = 0;
    if (nc && (m->solver == SH_SOLVER_PAPER || m->correct_overlap))
        nsep = separate(m, &pr, w, 1e-3 * m->d_overlap);
    memset(&w->info, 0, sizeof w->info);
    w->info.iterations = res.iterations;
    w->info.outer = res.outer;
    w->info.residual = res.residual;
    w->info.cone_residual = m->solver == SH_SOLVER_PAPER ? 1.0 : 0.0; /* flag: see sh_dda_last_solve */
    w->info.proj_sweeps = nproj;
    w->info.separations = nsep;
    w->info.end_overlap = 0;
    for (int k = 0; k < nc; k++) {
        double g = end_gap(&pr, w->dd, &w->c[k]);
        if (-g > w->info.end_overlap) w->info.end_overlap = -g;
    }
    w->last_pr = pr;
    for (int i = 0; i < nb; i++) {
        const double *d = w->dd + 6 * i;
        if (m->inv_mass[i] > 0) {
            double L[3];
            /* angular momentum with the start-of-step inertia, carried to
             * the rotated body: omega1 = I1^-1 I0 omega1 */
            matvec(w->Iw + 9 * i, w->vv + 6 * i + 3, L);
            for (int k = 0; k < 3; k++) {
                s->pos[3 * i + k] += d[k];
                s->vel[3 * i + k] = w->vv[6 * i + k];
            }
            quat_rotate(s->q + 4 * i, d + 3);
            double R1[9], I1inv[9];
            sh_quat_to_mat(s->q + 4 * i, R1);
            rotate_tensor(R1, m->Ib_inv + 9 * i, I1inv);
            matvec(I1inv, L, s->omega + 3 * i);
        } else if (m->motion[i] == 2) {
            for (int k = 0; k < 3; k++) s->pos[3 * i + k] += d[k];
            quat_rotate(s->q + 4 * i, d + 3);
        }
    }
    s->work.friction_work += res.friction_work;
    s->work.contact_work += res.normal_work;
    s->work.wall_work += res.wall_work;
    /* warm-start cache for the next step */
    s->ncache = ccp_store_cache(&pr, s->cache, m->max_contacts);
    /* the narrow phase's warm seeds for the next step: every body-body
     * contact of this step (in (a, b) order), with or without force */
    s->nseed = 0;
    for (int k = 0; k < nc; k++) {
        const dda_contact *c = &w->c[k];
        if (c->b < 0)
            continue;
        int j = s->nseed++;
        s->seed_ab[2 * j] = c->a;
        s->seed_ab[2 * j + 1] = c->b;
        s->seed[j] = (sh_pair_warm){.chart_a = c->ca, .chart_b = c->cb,
                                    .ta = c->ta, .pa = c->pha, .tb = c->tb, .pb = c->phb};
    }
    s->step++;
    s->time = s->step * dt;

    stats->n_contacts = nc;
    stats->n_active = res.n_active;
    stats->iterations = res.iterations;
    stats->residual = res.residual;
    stats->max_overlap = max_ov;
    stats->warm_runs = warm_runs;
    stats->warm_found = warm_found;
    for (int k = 0; k < nb; k++)
        if (!isfinite(s->pos[3 * k]) || !isfinite(s->vel[3 * k]))
            return sh_status_set(st, SH_EINVAL, "step %ld: body %d: state became non-finite", s->step, k);
    /* a solver stopped by its iteration cap is accepted while its residual
     * is below 1e-4 of the smallest grain radius per step (the step is
     * taken; stats show the residual); beyond that the step fails */
    if (rc_solve && res.residual * dt > 1e-4 * m->size_min)
        return sh_status_set(st, SH_ENOCONV,
                             "step %ld: contact solver did not converge in %d iterations (residual %.3g m per "
                             "step, more than 1e-4 of the smallest grain radius %.3g m)",
                             s->step, res.iterations, res.residual * dt, m->size_min);
    return SH_OK;
}

int sh_dda_last_contacts(const sh_dda_ws *w, const sh_dda_state *s, sh_traj_contact *out, int max)
{
    (void)s;
    int n = w->nc < max ? w->nc : max;
    for (int k = 0; k < n; k++) {
        const dda_contact *c = &w->c[k];
        out[k].body_a = c->a;
        out[k].body_b = c->b;
        for (int j = 0; j < 3; j++) {
            out[k].point[j] = 0.5 * (c->pa[j] + c->pb[j]);
            out[k].normal[j] = c->n[j];
            out[k].force[j] = c->p[0] * c->n[j] + c->p[1] * c->t1[j] + c->p[2] * c->t2[j];
        }
        out[k].gap = c->g0;
    }
    return n;
}
