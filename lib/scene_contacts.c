/* Contacts of a scene at its poses (shdda/scene.h, sh_scene_contacts): the
 * listing behind `sh-contact SCENE.h5` and `sh-contact A.h5 B.h5 --pose-b`.
 *
 * Broad phase: sort-and-sweep over the bodies' external boxes (EB, from the
 * support cube map) grown by d_contact; walls by the body's bounding sphere
 * (planes) or box (polygons).  Narrow phase: sh_pair_contacts /
 * sh_wall_contacts per candidate, in parallel (dynamic schedule); each
 * candidate's contacts land contiguously in its thread's buffer and are
 * merged in candidate order, so the list is the same at any thread count. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif
#include "shdda/scene.h"

#define SC_PER_PAIR 64      /* contacts kept per candidate (sh_pair_contacts
                               keeps at most 64 itself) */

void sh_scene_contacts_opts_default(sh_scene_contacts_opts *o)
{
    memset(o, 0, sizeof *o);
    o->d_contact = NAN;
    o->max_pen = NAN;
    o->one_sided = 0;
    o->walls = 1;
    o->nthreads = 0;
}

typedef struct cand {
    int a, b;       /* b < 0: wall -1 - b */
    int key;        /* ordering key of b: bodies first, then walls */
} cand;

static int cand_cmp(const void *x, const void *y)
{
    const cand *p = x, *q = y;
    if (p->a != q->a)
        return p->a < q->a ? -1 : 1;
    return p->key < q->key ? -1 : p->key > q->key;
}

static int cand_push(cand **cd, size_t *n, size_t *cap, cand c, sh_status *st)
{
    if (*n == *cap) {
        size_t nc = *cap ? 2 * *cap : 1024;
        cand *p = realloc(*cd, nc * sizeof *p);
        if (!p)
            return sh_status_set(st, SH_ENOMEM, "out of memory for candidate pairs");
        *cd = p;
        *cap = nc;
    }
    (*cd)[(*n)++] = c;
    return SH_OK;
}

static const double *g_box;   /* sort key (single-threaded, during the sort) */
static int box_cmp(const void *x, const void *y)
{
    int i = *(const int *)x, j = *(const int *)y;
    double a = g_box[6 * i], b = g_box[6 * j];
    if (a != b)
        return a < b ? -1 : 1;
    return i < j ? -1 : i > j;
}

/* Prefix st's message with "what N: " (keeps the code). */
static void prefix(sh_status *st, const char *what, int i)
{
    if (!st)
        return;
    char m[SH_STATUS_MSG_LEN];
    memcpy(m, st->msg, sizeof m);
    sh_status_set(st, st->code, "%s %d: %.480s", what, i, m);
}

typedef struct tbuf {
    sh_scene_contact *c;
    size_t n, cap;
    int fail;           /* first status != SH_OK */
} tbuf;

static int tbuf_push(tbuf *t, int a, int b, const sh_pair_contact *c)
{
    if (t->n == t->cap) {
        size_t nc = t->cap ? 2 * t->cap : 256;
        sh_scene_contact *p = realloc(t->c, nc * sizeof *p);
        if (!p)
            return SH_ENOMEM;
        t->c = p;
        t->cap = nc;
    }
    t->c[t->n].body_a = a;
    t->c[t->n].body_b = b;
    t->c[t->n].c = *c;
    t->n++;
    return SH_OK;
}

int sh_scene_contacts(const sh_scene *sc, const sh_scene_contacts_opts *o,
                      sh_scene_contact **out, size_t *n, double *d_used,
                      sh_status *st)
{
    if (!sc || !o || !out || !n)
        return sh_status_set(st, SH_EUSAGE, "missing argument to sh_scene_contacts");
    *out = NULL;
    *n = 0;
    if (!(isnan(o->d_contact) || (o->d_contact > 0 && isfinite(o->d_contact))))
        return sh_status_set(st, SH_EUSAGE, "d_contact must be > 0 (%g)", o->d_contact);
    if (!(isnan(o->max_pen) || (o->max_pen >= 0 && isfinite(o->max_pen))))
        return sh_status_set(st, SH_EUSAGE, "max_pen must be >= 0 (%g)", o->max_pen);
    const int nb = sc->n_bodies, nw = o->walls ? sc->n_walls : 0;
    int rc = SH_OK, Nmax = 0;
    sh_pair_shape **ps = calloc(sc->n_shapes ? sc->n_shapes : 1, sizeof *ps);
    sh_pair_body *pb = malloc((nb ? nb : 1) * sizeof *pb);
    sh_wall *wl = malloc((nw ? nw : 1) * sizeof *wl);
    double *box = malloc((nb ? nb : 1) * 6 * sizeof(double));
    int *order = malloc((nb ? nb : 1) * sizeof(int));
    cand *cd = NULL;
    size_t ncd = 0, capcd = 0;
    tbuf *tb = NULL;
    size_t *cstart = NULL, *ccount = NULL;
    int *cthread = NULL, T = 1;
    if (!ps || !pb || !wl || !box || !order) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory for %d bodies", nb);
        goto done;
    }
    /* per-shape contact data for the shapes bodies use */
    for (int i = 0; i < nb; i++) {
        int s = sc->bodies[i].shape;
        if (s < 0 || s >= sc->n_shapes) {
            rc = sh_status_set(st, SH_EINVAL, "body %d: shape index %d out of range", i, s);
            goto done;
        }
        if (!ps[s] && !(ps[s] = sh_pair_shape_alloc(sc->shapes[s], st))) {
            rc = SH_ENOMEM;
            goto done;
        }
        if (sc->shapes[s]->N > Nmax)
            Nmax = sc->shapes[s]->N;
    }
    double smin = INFINITY;
    for (int i = 0; i < nb; i++) {
        const sh_body *b = &sc->bodies[i];
        if ((rc = sh_pair_body_set(&pb[i], sc->shapes[b->shape], ps[b->shape], &b->pose, st))) {
            prefix(st, "body", i);
            goto done;
        }
        double size = b->pose.scale * sc->shapes[b->shape]->mass.r_max;
        smin = fmin(smin, size);
    }
    double d = o->d_contact;
    if (isnan(d))
        d = isfinite(sc->run.d_contact) && sc->run.d_contact > 0 ? sc->run.d_contact : 0.01 * smin;
    if (d_used)
        *d_used = nb ? d : NAN;
    for (int k = 0; k < nw; k++) {
        const sh_scene_wall *w = &sc->walls[k];
        if (w->kind == SH_SCENE_WALL_PLANE)
            rc = sh_wall_plane(&wl[k], w->point, w->normal, st);
        else if (w->kind == SH_SCENE_WALL_POLYGON && w->nvert <= SH_WALL_MAXV)
            rc = sh_wall_polygon(&wl[k], w->nvert, w->vert, st);
        else
            rc = sh_status_set(st, SH_EINVAL, "kind %d with %d vertices is not supported",
                               w->kind, w->nvert);
        if (rc) {
            prefix(st, "wall", k);
            goto done;
        }
    }
    if (!nb)
        goto done;
    /* broad phase: bodies */
    for (int i = 0; i < nb; i++) {
        for (int k = 0; k < 3; k++) {
            box[6 * i + 2 * k] = pb[i].box[2 * k] - d;
            box[6 * i + 2 * k + 1] = pb[i].box[2 * k + 1] + d;
        }
        order[i] = i;
    }
    g_box = box;
    qsort(order, nb, sizeof(int), box_cmp);
    for (int oi = 0; oi < nb; oi++) {
        int i = order[oi];
        const double *bi = box + 6 * i;
        for (int oj = oi + 1; oj < nb; oj++) {
            int j = order[oj];
            const double *bj = box + 6 * j;
            if (bj[0] > bi[1])
                break;
            if (bj[2] > bi[3] || bj[3] < bi[2] || bj[4] > bi[5] || bj[5] < bi[4])
                continue;
            int a = i < j ? i : j, b = i < j ? j : i;
            if ((rc = cand_push(&cd, &ncd, &capcd, (cand){a, b, b}, st)))
                goto done;
        }
    }
    /* broad phase: walls */
    for (int i = 0; i < nb; i++)
        for (int k = 0; k < nw; k++) {
            const sh_wall *w = &wl[k];
            double h = 0;
            for (int c = 0; c < 3; c++)
                h += w->n[c] * (pb[i].pose.pos[c] - w->p[c]);
            if (h - pb[i].radius > d)
                continue;
            const double *bi = box + 6 * i;
            if (w->kind == SH_WALL_POLYGON &&
                (w->box[0] > bi[1] || w->box[1] < bi[0] || w->box[2] > bi[3] ||
                 w->box[3] < bi[2] || w->box[4] > bi[5] || w->box[5] < bi[4]))
                continue;
            if ((rc = cand_push(&cd, &ncd, &capcd, (cand){i, -1 - k, nb + k}, st)))
                goto done;
        }
    if (!ncd)
        goto done;
    qsort(cd, ncd, sizeof *cd, cand_cmp);
    /* narrow phase */
#ifdef _OPENMP
    T = o->nthreads > 0 ? o->nthreads : omp_get_max_threads();
#endif
    if (ncd < 16)
        T = 1;
    tb = calloc(T, sizeof *tb);
    cstart = malloc(ncd * sizeof *cstart);
    ccount = malloc(ncd * sizeof *ccount);
    cthread = malloc(ncd * sizeof *cthread);
    if (!tb || !cstart || !ccount || !cthread) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory for %zu candidate pairs", ncd);
        goto done;
    }
#pragma omp parallel num_threads(T) if (T > 1)
    {
#ifdef _OPENMP
        int t = omp_get_thread_num();
#else
        int t = 0;
#endif
        tbuf *me = &tb[t];
        sh_pair_ws *w = sh_pair_ws_alloc(Nmax);
        sh_pair_contact buf[SC_PER_PAIR];
        if (!w)
            me->fail = SH_ENOMEM;
#pragma omp for schedule(dynamic, 4)
        for (size_t q = 0; q < ncd; q++) {
            cthread[q] = t;
            cstart[q] = me->n;
            ccount[q] = 0;
            if (me->fail)
                continue;
            int a = cd[q].a, b = cd[q].b, m = 0, r;
            double size = b >= 0 ? fmax(pb[a].pose.scale * pb[a].shape->mass.r_max,
                                        pb[b].pose.scale * pb[b].shape->mass.r_max)
                                 : pb[a].pose.scale * pb[a].shape->mass.r_max;
            sh_pair_opts po;
            sh_pair_opts_default(&po, size);
            po.d_contact = d;
            if (!isnan(o->max_pen))
                po.max_pen = o->max_pen;
            po.both_sides = !o->one_sided;
            if (b >= 0)
                r = sh_pair_contacts(&pb[a], &pb[b], &po, SC_PER_PAIR, buf, &m, w, NULL);
            else
                r = sh_wall_contacts(&pb[a], &wl[-1 - b], &po, SC_PER_PAIR, buf, &m, w, NULL);
            if (r) {
                me->fail = r;
                continue;
            }
            if (m > SC_PER_PAIR)
                m = SC_PER_PAIR;
            for (int k = 0; k < m && !me->fail; k++)
                me->fail = tbuf_push(me, a, b, &buf[k]);
            ccount[q] = me->fail ? 0 : (size_t)m;
        }
        sh_pair_ws_free(w);
    }
    size_t total = 0;
    for (int t = 0; t < T; t++) {
        if (tb[t].fail) {
            rc = sh_status_set(st, tb[t].fail == SH_ENOMEM ? SH_ENOMEM : SH_EINVAL,
                               tb[t].fail == SH_ENOMEM ? "out of memory for contacts"
                                                       : "contact detection failed");
            goto done;
        }
        total += tb[t].n;
    }
    if (total) {
        sh_scene_contact *res = malloc(total * sizeof *res);
        if (!res) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory for %zu contacts", total);
            goto done;
        }
        size_t k = 0;
        for (size_t q = 0; q < ncd; q++) {
            memcpy(res + k, tb[cthread[q]].c + cstart[q], ccount[q] * sizeof *res);
            k += ccount[q];
        }
        *out = res;
        *n = total;
    }
done:
    if (tb)
        for (int t = 0; t < T; t++)
            free(tb[t].c);
    free(tb);
    free(cstart);
    free(ccount);
    free(cthread);
    free(cd);
    if (ps)
        for (int s = 0; s < sc->n_shapes; s++)
            sh_pair_shape_free(ps[s]);
    free(ps);
    free(pb);
    free(wl);
    free(box);
    free(order);
    return rc;
}
