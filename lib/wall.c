/* Contacts between a posed SH-body and a wall: a plane or a planar convex
 * polygon (triangle, box face, hourglass trapezoid).  Every local minimum
 * over the grain surface of the signed distance to the wall within
 * d_contact is a contact: seeds are the grid vertices that are discrete
 * local minima of the (exact) signed vertex distance, each polished by
 * Newton on the surface parameters.  See shdda/pair.h. */
#define _GNU_SOURCE
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "pair_internal.h"

static void perp_axes(const double n[3], double e1[3], double e2[3])
{
    double a[3] = {0, 0, 0};
    int k = fabs(n[0]) < fabs(n[1]) ? (fabs(n[0]) < fabs(n[2]) ? 0 : 2) : (fabs(n[1]) < fabs(n[2]) ? 1 : 2);
    a[k] = 1;
    double d = v3dot(a, n);
    for (int i = 0; i < 3; i++)
        e1[i] = a[i] - d * n[i];
    double l = v3norm(e1);
    for (int i = 0; i < 3; i++)
        e1[i] /= l;
    v3cross(n, e1, e2);
}

int sh_wall_plane(sh_wall *w, const double p[3], const double n[3], sh_status *st)
{
    if (!w || !p || !n)
        return sh_status_set(st, SH_EUSAGE, "missing wall argument");
    double l = v3norm(n);
    for (int k = 0; k < 3; k++)
        if (!isfinite(p[k]) || !isfinite(n[k]))
            return sh_status_set(st, SH_EINVAL, "wall plane point/normal component %c is not finite", "xyz"[k]);
    if (!(l > 0))
        return sh_status_set(st, SH_EINVAL, "wall plane normal is zero");
    memset(w, 0, sizeof *w);
    w->kind = SH_WALL_PLANE;
    for (int k = 0; k < 3; k++) {
        w->p[k] = p[k];
        w->n[k] = n[k] / l;
        w->box[2 * k] = -INFINITY;
        w->box[2 * k + 1] = INFINITY;
    }
    perp_axes(w->n, w->e1, w->e2);
    return SH_OK;
}

int sh_wall_polygon(sh_wall *w, int nv, const double *v, sh_status *st)
{
    if (!w || !v)
        return sh_status_set(st, SH_EUSAGE, "missing wall argument");
    if (nv < 3 || nv > SH_WALL_MAXV)
        return sh_status_set(st, SH_EUSAGE, "polygon with %d vertices (3..%d)", nv, SH_WALL_MAXV);
    for (int i = 0; i < 3 * nv; i++)
        if (!isfinite(v[i]))
            return sh_status_set(st, SH_EINVAL, "polygon vertex %d is not finite (%g)", i / 3, v[i]);
    memset(w, 0, sizeof *w);
    w->kind = SH_WALL_POLYGON;
    w->nv = nv;
    double c[3] = {0, 0, 0}, nn[3] = {0, 0, 0}, size = 0;
    for (int k = 0; k < nv; k++)
        for (int i = 0; i < 3; i++) {
            w->v[k][i] = v[3 * k + i];
            c[i] += v[3 * k + i] / nv;
        }
    for (int k = 0; k < nv; k++) { /* Newell */
        const double *a = w->v[k], *b = w->v[(k + 1) % nv];
        nn[0] += (a[1] - b[1]) * (a[2] + b[2]);
        nn[1] += (a[2] - b[2]) * (a[0] + b[0]);
        nn[2] += (a[0] - b[0]) * (a[1] + b[1]);
        size = fmax(size, v3dist(a, c));
    }
    double l = v3norm(nn);
    if (!(l > 1e-12 * size * size))
        return sh_status_set(st, SH_EINVAL, "degenerate polygon (area %g)", 0.5 * l);
    for (int i = 0; i < 3; i++) {
        w->n[i] = nn[i] / l;
        w->p[i] = c[i];
    }
    for (int k = 0; k < nv; k++) {
        double d[3] = {w->v[k][0] - c[0], w->v[k][1] - c[1], w->v[k][2] - c[2]};
        double off = v3dot(d, w->n);
        if (fabs(off) > 1e-9 * size)
            return sh_status_set(st, SH_EINVAL, "polygon vertex %d is off the plane by %g", k, off);
    }
    /* e1 along the first edge */
    double e[3] = {w->v[1][0] - w->v[0][0], w->v[1][1] - w->v[0][1], w->v[1][2] - w->v[0][2]};
    double ed = v3dot(e, w->n);
    for (int i = 0; i < 3; i++)
        e[i] -= ed * w->n[i];
    double el = v3norm(e);
    if (!(el > 0))
        return sh_status_set(st, SH_EINVAL, "polygon has a zero-length edge");
    for (int i = 0; i < 3; i++)
        w->e1[i] = e[i] / el;
    v3cross(w->n, w->e1, w->e2);
    for (int k = 0; k < nv; k++) {
        double d[3] = {w->v[k][0] - c[0], w->v[k][1] - c[1], w->v[k][2] - c[2]};
        w->v2[k][0] = v3dot(d, w->e1);
        w->v2[k][1] = v3dot(d, w->e2);
    }
    for (int k = 0; k < nv; k++) {
        const double *a = w->v2[k], *b = w->v2[(k + 1) % nv], *cc = w->v2[(k + 2) % nv];
        double cr = (b[0] - a[0]) * (cc[1] - b[1]) - (b[1] - a[1]) * (cc[0] - b[0]);
        if (!(cr > -1e-12 * size * size))
            return sh_status_set(st, SH_EINVAL, "polygon is not convex at vertex %d", (k + 1) % nv);
        if (v3dist(w->v[k], w->v[(k + 1) % nv]) <= 1e-12 * size)
            return sh_status_set(st, SH_EINVAL, "polygon has a zero-length edge at vertex %d", k);
    }
    for (int i = 0; i < 3; i++) {
        w->box[2 * i] = INFINITY;
        w->box[2 * i + 1] = -INFINITY;
        for (int k = 0; k < nv; k++) {
            w->box[2 * i] = fmin(w->box[2 * i], w->v[k][i]);
            w->box[2 * i + 1] = fmax(w->box[2 * i + 1], w->v[k][i]);
        }
    }
    return SH_OK;
}

double sh_wall_distance(const sh_wall *wall, const double x[3], double q[3], int *feature)
{
    double d[3] = {x[0] - wall->p[0], x[1] - wall->p[1], x[2] - wall->p[2]};
    double h = v3dot(d, wall->n);
    if (wall->kind == SH_WALL_PLANE) {
        if (q)
            for (int i = 0; i < 3; i++)
                q[i] = x[i] - h * wall->n[i];
        if (feature)
            *feature = 0;
        return h;
    }
    double X = v3dot(d, wall->e1), Y = v3dot(d, wall->e2);
    int nv = wall->nv, inside = 1;
    for (int k = 0; k < nv && inside; k++) {
        const double *a = wall->v2[k], *b = wall->v2[(k + 1) % nv];
        if ((b[0] - a[0]) * (Y - a[1]) - (b[1] - a[1]) * (X - a[0]) < 0)
            inside = 0;
    }
    if (inside) {
        if (q)
            for (int i = 0; i < 3; i++)
                q[i] = x[i] - h * wall->n[i];
        if (feature)
            *feature = 0;
        return h;
    }
    double best = INFINITY, bx = 0, by = 0;
    int bf = 0;
    for (int k = 0; k < nv; k++) {
        const double *a = wall->v2[k], *b = wall->v2[(k + 1) % nv];
        double ex = b[0] - a[0], ey = b[1] - a[1];
        double t = ((X - a[0]) * ex + (Y - a[1]) * ey) / (ex * ex + ey * ey);
        int f = 1 + k;
        if (t <= 0) {
            t = 0;
            f = -1 - k;
        } else if (t >= 1) {
            t = 1;
            f = -1 - (k + 1) % nv;
        }
        double px = a[0] + t * ex, py = a[1] + t * ey;
        double e2 = (X - px) * (X - px) + (Y - py) * (Y - py);
        if (e2 < best) {
            best = e2;
            bx = px;
            by = py;
            bf = f;
        }
    }
    if (q)
        for (int i = 0; i < 3; i++)
            q[i] = wall->p[i] + bx * wall->e1[i] + by * wall->e2[i];
    if (feature)
        *feature = bf;
    return sqrt(best + h * h);
}

/* F(u) = signed wall distance of X(u); gradient and Hessian in (theta,phi). */
typedef struct wstate {
    int chart;
    double t, p;
    wpt X;
    double q[3];
    int feat;
    double F, g[2], H[4];
} wstate;

static void wstate_eval(const sh_pair_body *A, const sh_wall *wall, wstate *s, sh_eval_ws *ew)
{
    sh_pair_eval_world(A, s->chart, s->t, s->p, 2, &s->X, ew);
    s->F = sh_wall_distance(wall, s->X.x, s->q, &s->feat);
    const double *J[2] = {s->X.xt, s->X.xp};
    const double *XX[3] = {s->X.xtt, s->X.xtp, s->X.xpp};
    if (s->feat == 0) {
        const double *n = wall->n;
        s->g[0] = v3dot(n, J[0]);
        s->g[1] = v3dot(n, J[1]);
        s->H[0] = v3dot(n, XX[0]);
        s->H[1] = s->H[2] = v3dot(n, XX[1]);
        s->H[3] = v3dot(n, XX[2]);
        return;
    }
    double r[3] = {s->X.x[0] - s->q[0], s->X.x[1] - s->q[1], s->X.x[2] - s->q[2]};
    double d = fmax(s->F, 1e-300), m[3] = {r[0] / d, r[1] / d, r[2] / d};
    double e[3] = {0, 0, 0};
    if (s->feat > 0) {
        int k = s->feat - 1;
        const double *a = wall->v[k], *b = wall->v[(k + 1) % wall->nv];
        double l = v3dist(a, b);
        for (int i = 0; i < 3; i++)
            e[i] = (b[i] - a[i]) / l;
    }
    double gm[2], PJ[2][3];
    for (int a = 0; a < 2; a++) {
        gm[a] = v3dot(J[a], m);
        double je = v3dot(J[a], e);
        for (int i = 0; i < 3; i++)
            PJ[a][i] = J[a][i] - je * e[i];
    }
    s->g[0] = gm[0];
    s->g[1] = gm[1];
    s->H[0] = (v3dot(J[0], PJ[0]) + v3dot(r, XX[0]) - gm[0] * gm[0]) / d;
    s->H[1] = s->H[2] = (v3dot(J[0], PJ[1]) + v3dot(r, XX[1]) - gm[0] * gm[1]) / d;
    s->H[3] = (v3dot(J[1], PJ[1]) + v3dot(r, XX[2]) - gm[1] * gm[1]) / d;
}

static int wall_newton(const sh_pair_body *A, const sh_wall *wall, wstate *s,
                       const sh_pair_opts *o, int *conv, sh_eval_ws *ew)
{
    sh_pair_param_norm(&s->chart, &s->t, &s->p);
    wstate_eval(A, wall, s, ew);
    double delta = 0.5;
    int it;
    *conv = 0;
    for (it = 1; it <= o->max_iter; it++) {
        double d[2], tr = fabs(s->H[0]) + fabs(s->H[3]);
        double lam = 0;
        int ok = 0;
        for (int k = 0; k < 30 && !ok; k++) {
            ok = sh_pair_chol_solve(2, s->H, lam, s->g, d);
            lam = lam ? lam * 10 : 1e-10 * tr + 1e-300;
        }
        if (!ok) {
            double gn = fmax(fabs(s->g[0]), fabs(s->g[1])) + 1e-300;
            d[0] = -s->g[0] / gn * 0.01;
            d[1] = -s->g[1] / gn * 0.01;
        }
        double sn = fmax(fabs(d[0]), fabs(d[1]));
        if (!isfinite(sn))
            break;
        if (sn > delta) {
            d[0] *= delta / sn;
            d[1] *= delta / sn;
            sn = delta;
        }
        wstate t = *s;
        t.t += d[0];
        t.p += d[1];
        sh_pair_param_norm(&t.chart, &t.t, &t.p);
        wstate_eval(A, wall, &t, ew);
        double gd = s->g[0] * d[0] + s->g[1] * d[1];
        double slack = 1e-15 * (fabs(s->F) + A->radius);
        int accept = t.F <= s->F + 1e-4 * fmin(gd, 0.0) || (sn <= o->tol && t.F <= s->F + slack);
        if (accept) {
            *s = t;
            if (sn <= o->tol) {
                *conv = 1;
                break;
            }
            delta = fmin(1.0, fmax(delta, 4 * sn));
        } else {
            delta = 0.25 * sn;
            if (delta < 1e-3 * o->tol) {
                *conv = sn <= o->tol;
                break;
            }
        }
    }
    if (it > o->max_iter)
        it = o->max_iter;
    return it;
}

static int cmp_gap(const void *a, const void *b)
{
    const sh_pair_contact *x = a, *y = b;
    return (x->gap > y->gap) - (x->gap < y->gap);
}

int sh_wall_contacts(const sh_pair_body *A, const sh_wall *wall,
                     const sh_pair_opts *o, int max_contacts,
                     sh_pair_contact *out, int *n, sh_pair_ws *w,
                     sh_status *st)
{
    if (!A || !wall || !o || !n || !w || (max_contacts > 0 && !out))
        return sh_status_set(st, SH_EUSAGE, "missing argument");
    if (!(o->d_contact >= 0) || o->max_iter < 1)
        return sh_status_set(st, SH_EUSAGE, "bad options (d_contact %g, max_iter %d)", o->d_contact, o->max_iter);
    if (A->shape->N > w->N)
        return sh_status_set(st, SH_EUSAGE, "workspace degree %d below shape degree %d", w->N, A->shape->N);
    *n = 0;
    double cov = A->pose.scale * A->ps->cover;
    double thr = o->d_contact + cov;
    /* broad phase: bounding sphere */
    double dc = sh_wall_distance(wall, A->pose.pos, NULL, NULL);
    if (wall->kind == SH_WALL_PLANE ? dc - A->radius > thr : fabs(dc) - A->radius > thr)
        return SH_OK;
    /* vertex heights in the body frame: h_v = s (R^T n).(x_v - c) + h(pos) */
    double nb[3], h0;
    mattvec(A->R, wall->n, nb);
    {
        double d[3] = {A->pose.pos[0] - wall->p[0], A->pose.pos[1] - wall->p[1], A->pose.pos[2] - wall->p[2]};
        h0 = v3dot(d, wall->n);
    }
    const sh_pair_shape *ps = A->ps;
    const double s = A->pose.scale, *c = ps->c;
    double k0 = h0 - s * v3dot(nb, c);
    unsigned gen = ++w->gen;
    if (gen == 0) {
        memset(w->stamp, 0, sizeof w->stamp);
        gen = w->gen = 1;
    }
    int cnt = 0;
    for (int v = 0; v < PNV; v++) {
        const double *x = ps->xv + 3 * v;
        double h = k0 + s * (nb[0] * x[0] + nb[1] * x[1] + nb[2] * x[2]);
        if (h > thr)
            continue;
        double val = h;
        if (wall->kind == SH_WALL_POLYGON) {
            double xw[3];
            vertex_world(A, v, xw);
            val = sh_wall_distance(wall, xw, NULL, NULL);
            if (val > thr)
                continue;
        }
        w->val[v] = val;
        w->stamp[v] = gen;
        w->list[cnt++] = v;
    }
    /* seeds: discrete local minima (8-neighbourhood, across the poles) */
    int seeds[MAXSEED];
    int ns = 0, nloc = 0;
    for (int q = 0; q < cnt; q++) {
        int v = w->list[q], i = v / PG, j = v % PG, local = 1;
        for (int di = -1; di <= 1 && local; di++)
            for (int dj = -1; dj <= 1; dj++) {
                if (!di && !dj) continue;
                int u = grid_nb(i, j, di, dj);
                if (u >= 0 && w->stamp[u] == gen &&
                    (w->val[u] < w->val[v] || (w->val[u] == w->val[v] && u < v))) {
                    local = 0;
                    break;
                }
            }
        if (local)
            w->stack[nloc++] = v;
    }
    /* the MAXSEED lowest local minima, ascending (selection) */
    for (int k = 0; k < nloc && ns < MAXSEED; k++) {
        int bi = k;
        for (int q = k + 1; q < nloc; q++)
            if (w->val[w->stack[q]] < w->val[w->stack[bi]])
                bi = q;
        int t = w->stack[k];
        w->stack[k] = w->stack[bi];
        w->stack[bi] = t;
        seeds[ns++] = w->stack[k];
    }
    sh_pair_contact res[MAXSEED];
    int nres = 0;
    double dtol = 1e-7 * A->radius;
    for (int k = 0; k < ns; k++) {
        wstate st2;
        st2.chart = 0;
        vertex_param(seeds[k], &st2.t, &st2.p);
        int conv, it = wall_newton(A, wall, &st2, o, &conv, w->ew);
        sh_pair_contact cc;
        memset(&cc, 0, sizeof cc);
        memcpy(cc.a, st2.X.x, sizeof cc.a);
        memcpy(cc.b, st2.q, sizeof cc.b);
        if (st2.feat == 0)
            memcpy(cc.n, wall->n, sizeof cc.n);
        else {
            double r[3] = {cc.a[0] - cc.b[0], cc.a[1] - cc.b[1], cc.a[2] - cc.b[2]};
            double l = v3norm(r);
            for (int i = 0; i < 3; i++)
                cc.n[i] = l > 0 ? r[i] / l : wall->n[i];
        }
        cc.gap = st2.F;
        for (int i = 0; i < 3; i++)
            cc.mid[i] = 0.5 * (cc.a[i] + cc.b[i]);
        cc.ta = st2.t;
        cc.pa = st2.p;
        cc.chart_a = st2.chart;
        double db[3] = {cc.b[0] - wall->p[0], cc.b[1] - wall->p[1], cc.b[2] - wall->p[2]};
        cc.tb = v3dot(db, wall->e1);
        cc.pb = v3dot(db, wall->e2);
        cc.chart_b = 0;
        cc.feature = st2.feat;
        /* A finite polygon is a thin plate: a grain point behind its plane
         * by more than its projection's distance to the rim has come round
         * the rim (a grain through the hourglass's bottom opening), not
         * through the face.  It is an edge contact then, at the distance
         * from the point to the rim, with the normal from the rim to it. */
        if (wall->kind == SH_WALL_POLYGON && st2.feat == 0 && cc.gap < 0) {
            double best = INFINITY, bx = 0, by = 0;
            int bf = 0, nvw = wall->nv;
            for (int e = 0; e < nvw; e++) {
                const double *va = wall->v2[e], *vb = wall->v2[(e + 1) % nvw];
                double ex = vb[0] - va[0], ey = vb[1] - va[1];
                double t = ((cc.tb - va[0]) * ex + (cc.pb - va[1]) * ey) / (ex * ex + ey * ey);
                t = t < 0 ? 0 : t > 1 ? 1 : t;
                double px = va[0] + t * ex, py = va[1] + t * ey;
                double d2 = (cc.tb - px) * (cc.tb - px) + (cc.pb - py) * (cc.pb - py);
                if (d2 < best) { best = d2; bx = px; by = py; bf = 1 + e; }
            }
            if (sqrt(best) < -cc.gap) {
                double q[3], r[3];
                for (int i = 0; i < 3; i++) {
                    q[i] = wall->p[i] + bx * wall->e1[i] + by * wall->e2[i];
                    r[i] = cc.a[i] - q[i];
                }
                double l = v3norm(r);
                memcpy(cc.b, q, sizeof cc.b);
                for (int i = 0; i < 3; i++) {
                    cc.n[i] = l > 0 ? r[i] / l : wall->n[i];
                    cc.mid[i] = 0.5 * (cc.a[i] + cc.b[i]);
                }
                cc.gap = l;
                cc.tb = bx;
                cc.pb = by;
                cc.feature = bf;
            }
        }
        cc.iter = it;
        double x1[3];
        v3cross(cc.n, st2.X.n, x1);
        cc.grad = v3norm(x1);
        /* at a contact the grain's outward normal faces the wall */
        cc.converged = conv && v3dot(cc.n, st2.X.n) < -0.5;
        if (!cc.converged || !(cc.gap < o->d_contact))
            continue;
        int dup = 0;
        for (int r = 0; r < nres && !dup; r++)
            if (v3dist(cc.a, res[r].a) <= dtol)
                dup = 1;
        if (!dup)
            res[nres++] = cc;
    }
    qsort(res, nres, sizeof *res, cmp_gap);
    *n = nres;
    for (int r = 0; r < nres && r < max_contacts; r++)
        out[r] = res[r];
    return SH_OK;
}
