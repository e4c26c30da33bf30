/* lib/meshio.c -- triangle meshes: building, clean-up (weld, orient, keep
 * the largest piece, fill holes), properties, native STL/PLY/OBJ/OFF
 * readers, the meshio helper stream, and writers (see shdda/fit.h). */
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/wait.h>
#include <unistd.h>
#include "shdda/fit.h"

sh_mesh *sh_mesh_alloc(int nv, int nt)
{
    sh_mesh *m = calloc(1, sizeof *m);
    if (!m)
        return NULL;
    m->cap_v = nv > 16 ? nv : 16;
    m->cap_t = nt > 16 ? nt : 16;
    m->v = malloc(3 * (size_t)m->cap_v * sizeof *m->v);
    m->t = malloc(3 * (size_t)m->cap_t * sizeof *m->t);
    if (!m->v || !m->t) {
        sh_mesh_free(m);
        return NULL;
    }
    return m;
}

void sh_mesh_free(sh_mesh *m)
{
    if (!m)
        return;
    free(m->v);
    free(m->t);
    free(m);
}

int sh_mesh_add_vertex(sh_mesh *m, double x, double y, double z)
{
    if (m->nv == m->cap_v) {
        int nc = m->cap_v * 2;
        double *nv = realloc(m->v, 3 * (size_t)nc * sizeof *nv);
        if (!nv)
            return -1;
        m->v = nv;
        m->cap_v = nc;
    }
    m->v[3 * (size_t)m->nv] = x;
    m->v[3 * (size_t)m->nv + 1] = y;
    m->v[3 * (size_t)m->nv + 2] = z;
    return m->nv++;
}

int sh_mesh_add_tri(sh_mesh *m, int a, int b, int c)
{
    if (m->nt == m->cap_t) {
        int nc = m->cap_t * 2;
        int *nt = realloc(m->t, 3 * (size_t)nc * sizeof *nt);
        if (!nt)
            return -1;
        m->t = nt;
        m->cap_t = nc;
    }
    m->t[3 * (size_t)m->nt] = a;
    m->t[3 * (size_t)m->nt + 1] = b;
    m->t[3 * (size_t)m->nt + 2] = c;
    m->nt++;
    return 0;
}

void sh_mesh_props(const sh_mesh *m, double *volume, double *area,
                   double centroid[3])
{
    double V = 0, A = 0, C[3] = {0, 0, 0};
    /* reference point: the first vertex (reduces cancellation) */
    const double *o = m->nv ? m->v : (const double[3]){0, 0, 0};
    for (int t = 0; t < m->nt; t++) {
        const double *a = m->v + 3 * (size_t)m->t[3 * t], *b = m->v + 3 * (size_t)m->t[3 * t + 1],
                     *c = m->v + 3 * (size_t)m->t[3 * t + 2];
        double p[3], q[3], r[3];
        for (int e = 0; e < 3; e++) {
            p[e] = a[e] - o[e];
            q[e] = b[e] - o[e];
            r[e] = c[e] - o[e];
        }
        double cx = q[1] * r[2] - q[2] * r[1], cy = q[2] * r[0] - q[0] * r[2],
               cz = q[0] * r[1] - q[1] * r[0];
        double v6 = p[0] * cx + p[1] * cy + p[2] * cz; /* 6 x tet volume */
        V += v6;
        for (int e = 0; e < 3; e++)
            C[e] += v6 * (p[e] + q[e] + r[e]) / 4.0;
        double u[3], w[3];
        for (int e = 0; e < 3; e++) {
            u[e] = b[e] - a[e];
            w[e] = c[e] - a[e];
        }
        double nx = u[1] * w[2] - u[2] * w[1], ny = u[2] * w[0] - u[0] * w[2],
               nz = u[0] * w[1] - u[1] * w[0];
        A += 0.5 * sqrt(nx * nx + ny * ny + nz * nz);
    }
    if (volume)
        *volume = V / 6.0;
    if (area)
        *area = A;
    if (centroid)
        for (int e = 0; e < 3; e++)
            centroid[e] = (V != 0 ? C[e] / V : 0) + o[e];
}

/* ---- clean-up ----------------------------------------------------------------*/

static const double *g_v;
static int cmp_vert(const void *a, const void *b)
{
    int i = *(const int *)a, j = *(const int *)b;
    for (int e = 0; e < 3; e++) {
        double x = g_v[3 * (size_t)i + e], y = g_v[3 * (size_t)j + e];
        if (x < y) return -1;
        if (x > y) return 1;
    }
    return (i > j) - (i < j);
}

typedef struct edge { int a, b, t, dir; } edge; /* a < b; dir 1: a->b in t */
static int cmp_edge(const void *x, const void *y)
{
    const edge *p = x, *q = y;
    if (p->a != q->a) return p->a < q->a ? -1 : 1;
    if (p->b != q->b) return p->b < q->b ? -1 : 1;
    return (p->t > q->t) - (p->t < q->t);
}

typedef struct tkey { int v[3]; int t; } tkey;
static int cmp_tkey(const void *x, const void *y)
{
    const tkey *p = x, *q = y;
    for (int e = 0; e < 3; e++)
        if (p->v[e] != q->v[e])
            return p->v[e] < q->v[e] ? -1 : 1;
    return (p->t > q->t) - (p->t < q->t);
}

static double tri_area(const sh_mesh *m, int t)
{
    const double *a = m->v + 3 * (size_t)m->t[3 * t], *b = m->v + 3 * (size_t)m->t[3 * t + 1],
                 *c = m->v + 3 * (size_t)m->t[3 * t + 2];
    double u[3], w[3];
    for (int e = 0; e < 3; e++) {
        u[e] = b[e] - a[e];
        w[e] = c[e] - a[e];
    }
    double nx = u[1] * w[2] - u[2] * w[1], ny = u[2] * w[0] - u[0] * w[2],
           nz = u[0] * w[1] - u[1] * w[0];
    return 0.5 * sqrt(nx * nx + ny * ny + nz * nz);
}

static int find_root(int *p, int x)
{
    while (p[x] != x) {
        p[x] = p[p[x]];
        x = p[x];
    }
    return x;
}

/* Build the sorted edge list of m. */
static edge *edges_of(const sh_mesh *m)
{
    edge *E = malloc(3 * (size_t)(m->nt ? m->nt : 1) * sizeof *E);
    if (!E)
        return NULL;
    for (int t = 0; t < m->nt; t++)
        for (int k = 0; k < 3; k++) {
            int a = m->t[3 * t + k], b = m->t[3 * t + (k + 1) % 3];
            edge *e = &E[3 * (size_t)t + k];
            e->a = a < b ? a : b;
            e->b = a < b ? b : a;
            e->t = t;
            e->dir = a < b;
        }
    qsort(E, 3 * (size_t)m->nt, sizeof *E, cmp_edge);
    return E;
}

int sh_mesh_clean(sh_mesh *m, sh_mesh_report *rep, sh_status *st)
{
    sh_mesh_report r;
    memset(&r, 0, sizeof r);
    int rc = SH_OK;
    int *perm = NULL, *map = NULL, *par = NULL, *flip = NULL, *queue = NULL;
    edge *E = NULL;
    tkey *TK = NULL;
    if (!m || m->nt == 0 || m->nv == 0)
        return sh_status_set(st, SH_EINVAL, "empty mesh (no triangles)");
    for (int i = 0; i < 3 * m->nv; i++)
        if (!isfinite(m->v[i]))
            return sh_status_set(st, SH_EINVAL, "vertex %d has a non-finite "
                                 "coordinate", i / 3);
    for (int i = 0; i < 3 * m->nt; i++)
        if (m->t[i] < 0 || m->t[i] >= m->nv)
            return sh_status_set(st, SH_EINVAL, "triangle %d refers to vertex "
                                 "%d of %d", i / 3, m->t[i], m->nv);
    /* 1. weld identical vertices */
    perm = malloc((size_t)m->nv * sizeof *perm);
    map = malloc((size_t)m->nv * sizeof *map);
    if (!perm || !map)
        goto nomem;
    for (int i = 0; i < m->nv; i++)
        perm[i] = i;
    g_v = m->v;
    qsort(perm, (size_t)m->nv, sizeof *perm, cmp_vert);
    int nv = 0;
    {
        double *nvv = malloc(3 * (size_t)m->nv * sizeof *nvv);
        if (!nvv)
            goto nomem;
        for (int k = 0; k < m->nv; k++) {
            int i = perm[k];
            if (k > 0 && memcmp(m->v + 3 * (size_t)i, m->v + 3 * (size_t)perm[k - 1],
                                3 * sizeof(double)) == 0) {
                map[i] = nv - 1;
                r.welded++;
                continue;
            }
            memcpy(nvv + 3 * (size_t)nv, m->v + 3 * (size_t)i, 3 * sizeof(double));
            map[i] = nv++;
        }
        free(m->v);
        m->v = nvv;
        m->cap_v = m->nv;
        m->nv = nv;
    }
    for (int i = 0; i < 3 * m->nt; i++)
        m->t[i] = map[m->t[i]];
    /* 2. degenerate triangles */
    {
        int nt = 0;
        for (int t = 0; t < m->nt; t++) {
            int a = m->t[3 * t], b = m->t[3 * t + 1], c = m->t[3 * t + 2];
            if (a == b || b == c || a == c || tri_area(m, t) == 0) {
                r.degenerate++;
                continue;
            }
            memmove(m->t + 3 * (size_t)nt, m->t + 3 * (size_t)t, 3 * sizeof(int));
            nt++;
        }
        m->nt = nt;
    }
    if (m->nt == 0) {
        rc = sh_status_set(st, SH_EINVAL, "mesh has no non-degenerate "
                           "triangle");
        goto done;
    }
    /* 3. duplicate triangles (same vertex set) */
    TK = malloc((size_t)m->nt * sizeof *TK);
    if (!TK)
        goto nomem;
    for (int t = 0; t < m->nt; t++) {
        int *v = TK[t].v;
        memcpy(v, m->t + 3 * (size_t)t, 3 * sizeof(int));
        for (int i = 0; i < 2; i++)
            for (int j = 0; j < 2 - i; j++)
                if (v[j] > v[j + 1]) {
                    int x = v[j];
                    v[j] = v[j + 1];
                    v[j + 1] = x;
                }
        TK[t].t = t;
    }
    qsort(TK, (size_t)m->nt, sizeof *TK, cmp_tkey);
    {
        char *drop = calloc((size_t)m->nt, 1);
        if (!drop)
            goto nomem;
        for (int k = 1; k < m->nt; k++)
            if (memcmp(TK[k].v, TK[k - 1].v, sizeof TK[k].v) == 0) {
                drop[TK[k].t] = 1;
                r.duplicates++;
            }
        int nt = 0;
        for (int t = 0; t < m->nt; t++)
            if (!drop[t]) {
                memmove(m->t + 3 * (size_t)nt, m->t + 3 * (size_t)t, 3 * sizeof(int));
                nt++;
            }
        m->nt = nt;
        free(drop);
    }
    /* 4. edges, components, orientation */
    E = edges_of(m);
    par = malloc((size_t)m->nt * sizeof *par);
    flip = calloc((size_t)m->nt, sizeof *flip);
    queue = malloc((size_t)m->nt * sizeof *queue);
    if (!E || !par || !flip || !queue)
        goto nomem;
    for (int t = 0; t < m->nt; t++)
        par[t] = t;
    size_t ne = 3 * (size_t)m->nt;
    for (size_t i = 0; i < ne;) {
        size_t j = i + 1;
        while (j < ne && E[j].a == E[i].a && E[j].b == E[i].b)
            j++;
        if (j - i > 2)
            r.nonmanifold_edges++;
        for (size_t k = i + 1; k < j; k++) {
            int x = find_root(par, E[i].t), y = find_root(par, E[k].t);
            if (x != y)
                par[x] = y;
        }
        i = j;
    }
    /* orientation by BFS over manifold edges */
    {
        /* adjacency through the sorted edge list: for each triangle, its
         * three edge positions */
        size_t *epos = malloc(ne * sizeof *epos);
        char *seen = calloc((size_t)m->nt, 1);
        if (!epos || !seen) {
            free(epos);
            free(seen);
            goto nomem;
        }
        for (size_t i = 0; i < ne; i++)
            epos[i] = 0;
        int *cntk = calloc((size_t)m->nt, sizeof *cntk);
        if (!cntk) {
            free(epos);
            free(seen);
            goto nomem;
        }
        for (size_t i = 0; i < ne; i++) {
            int t = E[i].t;
            epos[3 * (size_t)t + cntk[t]++] = i;
        }
        free(cntk);
        for (int s = 0; s < m->nt; s++) {
            if (seen[s])
                continue;
            int qh = 0, qt = 0;
            queue[qt++] = s;
            seen[s] = 1;
            while (qh < qt) {
                int t = queue[qh++];
                for (int k = 0; k < 3; k++) {
                    size_t i = epos[3 * (size_t)t + k];
                    size_t lo = i, hi = i;
                    while (lo > 0 && E[lo - 1].a == E[i].a && E[lo - 1].b == E[i].b)
                        lo--;
                    while (hi + 1 < ne && E[hi + 1].a == E[i].a && E[hi + 1].b == E[i].b)
                        hi++;
                    if (hi - lo != 1)
                        continue; /* boundary or non-manifold */
                    size_t o = lo == i ? hi : lo;
                    int u = E[o].t;
                    if (seen[u])
                        continue;
                    /* consistent: the shared edge runs opposite ways */
                    int dt = E[i].dir ^ flip[t], du = E[o].dir;
                    flip[u] = (dt == du); /* same direction: flip u */
                    seen[u] = 1;
                    queue[qt++] = u;
                }
            }
        }
        free(epos);
        free(seen);
        for (int t = 0; t < m->nt; t++)
            if (flip[t]) {
                int x = m->t[3 * t + 1];
                m->t[3 * t + 1] = m->t[3 * t + 2];
                m->t[3 * t + 2] = x;
                r.reoriented++;
            }
    }
    /* components: keep the largest by area */
    {
        double *carea = calloc((size_t)m->nt, sizeof *carea);
        double *cvol = calloc((size_t)m->nt, sizeof *cvol);
        if (!carea || !cvol) {
            free(carea);
            free(cvol);
            goto nomem;
        }
        const double *o = m->v;
        for (int t = 0; t < m->nt; t++) {
            int root = find_root(par, t);
            carea[root] += tri_area(m, t);
            const double *a = m->v + 3 * (size_t)m->t[3 * t], *b = m->v + 3 * (size_t)m->t[3 * t + 1],
                         *c = m->v + 3 * (size_t)m->t[3 * t + 2];
            double p[3], q[3], w[3];
            for (int e = 0; e < 3; e++) {
                p[e] = a[e] - o[e];
                q[e] = b[e] - o[e];
                w[e] = c[e] - o[e];
            }
            cvol[root] += (p[0] * (q[1] * w[2] - q[2] * w[1]) +
                           p[1] * (q[2] * w[0] - q[0] * w[2]) +
                           p[2] * (q[0] * w[1] - q[1] * w[0])) / 6.0;
        }
        int best = -1;
        for (int t = 0; t < m->nt; t++)
            if (par[t] == t) {
                r.components++;
                if (best < 0 || carea[t] > carea[best])
                    best = t;
            }
        int nt = 0;
        for (int t = 0; t < m->nt; t++)
            if (par[t] == t && t != best) {
                r.removed_components++;
                r.removed_area += carea[t];
                r.removed_volume += fabs(cvol[t]);
            }
        for (int t = 0; t < m->nt; t++)
            if (find_root(par, t) == best) {
                memmove(m->t + 3 * (size_t)nt, m->t + 3 * (size_t)t, 3 * sizeof(int));
                nt++;
            }
        m->nt = nt;
        free(carea);
        free(cvol);
    }
    /* 5. holes: boundary edges of the kept piece, followed as loops */
    free(E);
    E = edges_of(m);
    if (!E)
        goto nomem;
    ne = 3 * (size_t)m->nt;
    {
        int *next = malloc((size_t)m->nv * sizeof *next);
        if (!next)
            goto nomem;
        for (int i = 0; i < m->nv; i++)
            next[i] = -1;
        int nb = 0;
        for (size_t i = 0; i < ne;) {
            size_t j = i + 1;
            while (j < ne && E[j].a == E[i].a && E[j].b == E[i].b)
                j++;
            if (j - i == 1) {
                int t = E[i].t, from = -1, to = -1;
                for (int k = 0; k < 3; k++) {
                    int a = m->t[3 * t + k], b = m->t[3 * t + (k + 1) % 3];
                    if ((a == E[i].a && b == E[i].b) || (a == E[i].b && b == E[i].a)) {
                        from = a;
                        to = b;
                    }
                }
                if (next[from] >= 0) {
                    free(next);
                    rc = sh_status_set(st, SH_EINVAL, "open mesh whose boundary "
                                       "is not a set of simple loops (vertex %d "
                                       "starts two boundary edges): cannot close "
                                       "it", from);
                    goto done;
                }
                next[from] = to;
                nb++;
            }
            i = j;
        }
        r.hole_edges = nb;
        const int nv0 = m->nv; /* fan centres are appended after these */
        for (int s = 0; s < nv0 && nb > 0; s++) {
            if (next[s] < 0)
                continue;
            /* follow the loop from s */
            double cc[3] = {0, 0, 0};
            int len = 0, v = s;
            do {
                for (int e = 0; e < 3; e++)
                    cc[e] += m->v[3 * (size_t)v + e];
                len++;
                v = next[v];
            } while (v >= 0 && v != s && len <= nv0);
            if (v != s) {
                free(next);
                rc = sh_status_set(st, SH_EINVAL, "open mesh with a boundary "
                                   "that does not close into a loop (at vertex "
                                   "%d): cannot close it", s);
                goto done;
            }
            int cidx = sh_mesh_add_vertex(m, cc[0] / len, cc[1] / len, cc[2] / len);
            if (cidx < 0) {
                free(next);
                goto nomem;
            }
            v = s;
            do {
                int w = next[v];
                /* existing triangle has v -> w; the fan runs w -> v */
                if (sh_mesh_add_tri(m, w, v, cidx)) {
                    free(next);
                    goto nomem;
                }
                next[v] = -1;
                v = w;
            } while (v != s);
            r.holes_filled++;
        }
        free(next);
    }
    /* 6. outward */
    {
        double V;
        sh_mesh_props(m, &V, NULL, NULL);
        if (V < 0) {
            r.inverted = 1;
            for (int t = 0; t < m->nt; t++) {
                int x = m->t[3 * t + 1];
                m->t[3 * t + 1] = m->t[3 * t + 2];
                m->t[3 * t + 2] = x;
            }
        }
    }
    sh_status_clear(st);
    goto done;
nomem:
    rc = sh_status_set(st, SH_ENOMEM, "out of memory");
done:
    free(perm);
    free(map);
    free(par);
    free(flip);
    free(queue);
    free(E);
    free(TK);
    if (rep)
        *rep = r;
    return rc;
}

int sh_mesh_from_shape(const sh_shape *s, int nt, int np, sh_mesh **out,
                       sh_status *st)
{
    *out = NULL;
    int nv = SH_MESH_NVERT(nt, np), ntr = SH_MESH_NTRI(nt, np);
    sh_mesh *m = sh_mesh_alloc(nv, ntr);
    sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
    if (!m || !ws) {
        sh_mesh_free(m);
        sh_eval_ws_free(ws);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    int rc = sh_shape_mesh(s, nt, np, m->v, m->t, ws);
    sh_eval_ws_free(ws);
    if (rc) {
        sh_mesh_free(m);
        return sh_status_set(st, rc, "cannot tessellate the shape (%d x %d)",
                             nt, np);
    }
    m->nv = nv;
    m->nt = ntr;
    *out = m;
    return SH_OK;
}

/* ---- native readers ------------------------------------------------------------*/

static char *slurp(const char *path, size_t *len, sh_status *st)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        sh_status_set(st, SH_EIO, "%s: cannot open: %s", path, strerror(errno));
        return NULL;
    }
    size_t cap = 1 << 16, n = 0;
    char *buf = malloc(cap + 1);
    while (buf) {
        size_t k = fread(buf + n, 1, cap - n, f);
        n += k;
        if (n < cap)
            break;
        cap *= 2;
        char *nb = realloc(buf, cap + 1);
        if (!nb) {
            free(buf);
            buf = NULL;
        } else
            buf = nb;
    }
    int err = ferror(f);
    fclose(f);
    if (!buf) {
        sh_status_set(st, SH_ENOMEM, "out of memory");
        return NULL;
    }
    if (err) {
        free(buf);
        sh_status_set(st, SH_EIO, "%s: read error", path);
        return NULL;
    }
    buf[n] = 0;
    *len = n;
    return buf;
}

static float rd_f32(const unsigned char *p, int be)
{
    unsigned char b[4];
    for (int i = 0; i < 4; i++)
        b[i] = be ? p[3 - i] : p[i];
    float f;
    memcpy(&f, b, 4);
    return f;
}

static uint32_t rd_u32(const unsigned char *p, int be)
{
    return be ? ((uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3])
              : ((uint32_t)p[3] << 24 | (uint32_t)p[2] << 16 | (uint32_t)p[1] << 8 | p[0]);
}

static int read_stl(const char *path, const char *buf, size_t len,
                    sh_mesh **out, sh_status *st)
{
    const unsigned char *u = (const unsigned char *)buf;
    sh_mesh *m = NULL;
    if (len >= 84) {
        uint32_t nt = rd_u32(u + 80, 0);
        if ((size_t)84 + (size_t)nt * 50 == len) {
            m = sh_mesh_alloc(3 * (int)nt, (int)nt);
            if (!m)
                return sh_status_set(st, SH_ENOMEM, "out of memory");
            for (uint32_t t = 0; t < nt; t++) {
                const unsigned char *r = u + 84 + 50 * (size_t)t + 12;
                int i0 = m->nv;
                for (int a = 0; a < 3; a++)
                    sh_mesh_add_vertex(m, rd_f32(r + 12 * a, 0), rd_f32(r + 12 * a + 4, 0),
                                       rd_f32(r + 12 * a + 8, 0));
                sh_mesh_add_tri(m, i0, i0 + 1, i0 + 2);
            }
            *out = m;
            return SH_OK;
        }
    }
    const char *p = buf;
    while (*p && isspace((unsigned char)*p))
        p++;
    if (strncasecmp(p, "solid", 5) != 0)
        return sh_status_set(st, SH_EFORMAT, "%s: neither binary STL (size "
                             "%zu does not match 84 + 50 x triangles) nor "
                             "ASCII STL ('solid')", path, len);
    m = sh_mesh_alloc(1024, 512);
    if (!m)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    int k = 0;
    while ((p = strstr(p, "vertex"))) {
        char *e;
        double x[3];
        p += 6;
        for (int a = 0; a < 3; a++) {
            x[a] = strtod(p, &e);
            if (e == p) {
                sh_mesh_free(m);
                return sh_status_set(st, SH_EFORMAT, "%s: ASCII STL: bad "
                                     "vertex line", path);
            }
            p = e;
        }
        if (sh_mesh_add_vertex(m, x[0], x[1], x[2]) < 0) {
            sh_mesh_free(m);
            return sh_status_set(st, SH_ENOMEM, "out of memory");
        }
        if (++k == 3) {
            sh_mesh_add_tri(m, m->nv - 3, m->nv - 2, m->nv - 1);
            k = 0;
        }
    }
    if (k != 0) {
        sh_mesh_free(m);
        return sh_status_set(st, SH_EFORMAT, "%s: ASCII STL: facet with %d "
                             "vertices", path, k);
    }
    *out = m;
    return SH_OK;
}

/* polygon fan into m; idx 0-based */
static int add_poly(sh_mesh *m, const int *idx, int n)
{
    for (int i = 1; i + 1 < n; i++)
        if (sh_mesh_add_tri(m, idx[0], idx[i], idx[i + 1]))
            return -1;
    return 0;
}

static int read_obj(const char *path, char *buf, sh_mesh **out, sh_status *st)
{
    sh_mesh *m = sh_mesh_alloc(1024, 1024);
    if (!m)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    long ln = 0;
    for (char *line = strtok(buf, "\n"); line; line = strtok(NULL, "\n")) {
        ln++;
        char *p = line;
        while (*p == ' ' || *p == '\t')
            p++;
        if (p[0] == 'v' && (p[1] == ' ' || p[1] == '\t')) {
            double x[3];
            char *e;
            p += 2;
            for (int a = 0; a < 3; a++) {
                x[a] = strtod(p, &e);
                if (e == p) {
                    sh_mesh_free(m);
                    return sh_status_set(st, SH_EFORMAT, "%s: OBJ vertex %ld: "
                                         "fewer than 3 coordinates", path, ln);
                }
                p = e;
            }
            sh_mesh_add_vertex(m, x[0], x[1], x[2]);
        } else if (p[0] == 'f' && (p[1] == ' ' || p[1] == '\t')) {
            int idx[256], n = 0;
            p += 2;
            for (;;) {
                while (*p == ' ' || *p == '\t' || *p == '\r')
                    p++;
                if (!*p)
                    break;
                char *e;
                long v = strtol(p, &e, 10);
                if (e == p || n == 256) {
                    sh_mesh_free(m);
                    return sh_status_set(st, SH_EFORMAT, "%s: OBJ face (line "
                                         "%ld) malformed", path, ln);
                }
                v = v < 0 ? m->nv + v : v - 1;
                idx[n++] = (int)v;
                p = e;
                while (*p && *p != ' ' && *p != '\t' && *p != '\r')
                    p++; /* skip /vt/vn */
            }
            if (n >= 3 && add_poly(m, idx, n)) {
                sh_mesh_free(m);
                return sh_status_set(st, SH_ENOMEM, "out of memory");
            }
        }
    }
    *out = m;
    return SH_OK;
}

static int read_off(const char *path, char *buf, sh_mesh **out, sh_status *st)
{
    char *p = buf, *e;
    while (isspace((unsigned char)*p))
        p++;
    if (strncmp(p, "OFF", 3) != 0)
        return sh_status_set(st, SH_EFORMAT, "%s: no OFF header", path);
    p += 3;
    /* strip comments */
    for (char *q = p; *q; q++)
        if (*q == '#')
            while (*q && *q != '\n')
                *q++ = ' ';
    long nv = strtol(p, &e, 10), nf;
    p = e;
    nf = strtol(p, &e, 10);
    p = e;
    strtol(p, &e, 10);
    p = e;
    if (nv <= 0 || nf <= 0 || nv > 100000000 || nf > 100000000)
        return sh_status_set(st, SH_EFORMAT, "%s: OFF counts %ld %ld", path, nv, nf);
    sh_mesh *m = sh_mesh_alloc((int)nv, (int)nf);
    if (!m)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    for (long i = 0; i < nv; i++) {
        double x[3];
        for (int a = 0; a < 3; a++) {
            x[a] = strtod(p, &e);
            if (e == p) {
                sh_mesh_free(m);
                return sh_status_set(st, SH_EFORMAT, "%s: OFF vertex %ld "
                                     "malformed", path, i);
            }
            p = e;
        }
        sh_mesh_add_vertex(m, x[0], x[1], x[2]);
    }
    for (long f = 0; f < nf; f++) {
        long k = strtol(p, &e, 10);
        int idx[256];
        if (e == p || k < 3 || k > 256) {
            sh_mesh_free(m);
            return sh_status_set(st, SH_EFORMAT, "%s: OFF face %ld malformed",
                                 path, f);
        }
        p = e;
        for (long a = 0; a < k; a++) {
            idx[a] = (int)strtol(p, &e, 10);
            if (e == p) {
                sh_mesh_free(m);
                return sh_status_set(st, SH_EFORMAT, "%s: OFF face %ld "
                                     "malformed", path, f);
            }
            p = e;
        }
        while (*p && *p != '\n')
            p++; /* colour */
        add_poly(m, idx, (int)k);
    }
    *out = m;
    return SH_OK;
}

/* PLY types */
static int ply_type(const char *s)
{
    static const char *names[] = {"char", "uchar", "short", "ushort", "int",
                                  "uint", "float", "double", "int8", "uint8",
                                  "int16", "uint16", "int32", "uint32",
                                  "float32", "float64"};
    static const int ids[] = {0, 1, 2, 3, 4, 5, 6, 7, 0, 1, 2, 3, 4, 5, 6, 7};
    for (int i = 0; i < 16; i++)
        if (strcmp(s, names[i]) == 0)
            return ids[i];
    return -1;
}
static const int ply_size[] = {1, 1, 2, 2, 4, 4, 4, 8};

static double ply_bin(const unsigned char *p, int type, int be)
{
    unsigned char b[8];
    int n = ply_size[type];
    for (int i = 0; i < n; i++)
        b[i] = be ? p[n - 1 - i] : p[i];
    switch (type) {
    case 0: { int8_t v; memcpy(&v, b, 1); return v; }
    case 1: { uint8_t v; memcpy(&v, b, 1); return v; }
    case 2: { int16_t v; memcpy(&v, b, 2); return v; }
    case 3: { uint16_t v; memcpy(&v, b, 2); return v; }
    case 4: { int32_t v; memcpy(&v, b, 4); return v; }
    case 5: { uint32_t v; memcpy(&v, b, 4); return v; }
    case 6: { float v; memcpy(&v, b, 4); return v; }
    default: { double v; memcpy(&v, b, 8); return v; }
    }
}

typedef struct ply_prop { char name[32]; int type, list, ctype; } ply_prop;
typedef struct ply_elem { char name[32]; long n; int np; ply_prop p[32]; } ply_elem;

static int read_ply(const char *path, char *buf, size_t len, sh_mesh **out,
                    sh_status *st)
{
    if (strncmp(buf, "ply", 3) != 0)
        return sh_status_set(st, SH_EFORMAT, "%s: no PLY header", path);
    char *hend = strstr(buf, "end_header");
    if (!hend)
        return sh_status_set(st, SH_EFORMAT, "%s: PLY header without "
                             "end_header", path);
    char *body = strchr(hend, '\n');
    if (!body)
        return sh_status_set(st, SH_EFORMAT, "%s: PLY: nothing after the header", path);
    body++;
    ply_elem el[8];
    int ne = -1, fmt = -1;
    char line[256];
    for (char *p = buf; p < hend;) {
        char *nl = strchr(p, '\n');
        size_t l = (size_t)(nl - p);
        if (l >= sizeof line)
            l = sizeof line - 1;
        memcpy(line, p, l);
        line[l] = 0;
        p = nl + 1;
        char a[32] = "", b[32] = "", c[32] = "", d[32] = "", e[32] = "";
        int k = sscanf(line, "%31s %31s %31s %31s %31s", a, b, c, d, e);
        if (k < 1)
            continue;
        if (!strcmp(a, "format"))
            fmt = !strcmp(b, "ascii") ? 0 : !strcmp(b, "binary_little_endian") ? 1
                : !strcmp(b, "binary_big_endian") ? 2 : -1;
        else if (!strcmp(a, "element") && k >= 3) {
            if (++ne >= 8)
                return sh_status_set(st, SH_EFORMAT, "%s: PLY: too many elements", path);
            snprintf(el[ne].name, sizeof el[ne].name, "%s", b);
            el[ne].n = atol(c);
            el[ne].np = 0;
        } else if (!strcmp(a, "property") && ne >= 0 && el[ne].np < 32) {
            ply_prop *pp = &el[ne].p[el[ne].np++];
            if (!strcmp(b, "list") && k >= 5) {
                pp->list = 1;
                pp->ctype = ply_type(c);
                pp->type = ply_type(d);
                snprintf(pp->name, sizeof pp->name, "%s", e);
            } else {
                pp->list = 0;
                pp->type = ply_type(b);
                snprintf(pp->name, sizeof pp->name, "%s", c);
            }
            if (pp->type < 0 || (pp->list && pp->ctype < 0))
                return sh_status_set(st, SH_EFORMAT, "%s: PLY: unknown property "
                                     "type in '%s'", path, line);
        }
    }
    if (fmt < 0)
        return sh_status_set(st, SH_EFORMAT, "%s: PLY: unknown format", path);
    sh_mesh *m = sh_mesh_alloc(1024, 1024);
    if (!m)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    const unsigned char *bp = (const unsigned char *)body,
                        *bend = (const unsigned char *)buf + len;
    char *tp = body;
    int be = fmt == 2;
#define NEXTVAL(type_, out_)                                                   \
    do {                                                                       \
        if (fmt == 0) {                                                        \
            char *e_;                                                          \
            out_ = strtod(tp, &e_);                                            \
            if (e_ == tp) goto bad;                                            \
            tp = e_;                                                           \
        } else {                                                               \
            if (bp + ply_size[type_] > bend) goto bad;                         \
            out_ = ply_bin(bp, type_, be);                                     \
            bp += ply_size[type_];                                             \
        }                                                                      \
    } while (0)
    for (int i = 0; i <= ne; i++) {
        int isv = !strcmp(el[i].name, "vertex"), isf = !strcmp(el[i].name, "face");
        int ix = -1, iy = -1, iz = -1;
        for (int q = 0; q < el[i].np; q++) {
            if (!strcmp(el[i].p[q].name, "x")) ix = q;
            if (!strcmp(el[i].p[q].name, "y")) iy = q;
            if (!strcmp(el[i].p[q].name, "z")) iz = q;
        }
        if (isv && (ix < 0 || iy < 0 || iz < 0)) {
            sh_mesh_free(m);
            return sh_status_set(st, SH_EFORMAT, "%s: PLY vertex without x, y, z", path);
        }
        for (long r = 0; r < el[i].n; r++) {
            double x[3] = {0, 0, 0};
            for (int q = 0; q < el[i].np; q++) {
                ply_prop *pp = &el[i].p[q];
                if (pp->list) {
                    double cnt;
                    NEXTVAL(pp->ctype, cnt);
                    int n = (int)cnt, idx[256];
                    if (n < 0 || n > 256)
                        goto bad;
                    for (int a = 0; a < n; a++) {
                        double v;
                        NEXTVAL(pp->type, v);
                        idx[a] = (int)v;
                    }
                    if (isf && (!strcmp(pp->name, "vertex_indices") ||
                                !strcmp(pp->name, "vertex_index")) && n >= 3)
                        if (add_poly(m, idx, n))
                            goto bad;
                } else {
                    double v;
                    NEXTVAL(pp->type, v);
                    if (isv) {
                        if (q == ix) x[0] = v;
                        if (q == iy) x[1] = v;
                        if (q == iz) x[2] = v;
                    }
                }
            }
            if (isv)
                sh_mesh_add_vertex(m, x[0], x[1], x[2]);
        }
    }
#undef NEXTVAL
    *out = m;
    return SH_OK;
bad:
    sh_mesh_free(m);
    return sh_status_set(st, SH_EFORMAT, "%s: PLY body truncated or malformed",
                         path);
}

/* ---- the helper stream ------------------------------------------------------------*/

int sh_mesh_read_stream(FILE *fp, const char *what, sh_mesh **out,
                        sh_status *st)
{
    char hdr[128];
    long long nv, nt;
    *out = NULL;
    if (!fgets(hdr, sizeof hdr, fp))
        return sh_status_set(st, SH_EFORMAT, "%s: no mesh from the helper", what);
    if (sscanf(hdr, "shdda-mesh 1 %lld %lld", &nv, &nt) != 2 || nv < 0 ||
        nt < 0 || nv > 200000000 || nt > 200000000)
        return sh_status_set(st, SH_EFORMAT, "%s: bad mesh stream header "
                             "(%.40s)", what, hdr);
    sh_mesh *m = sh_mesh_alloc((int)nv, (int)nt);
    if (!m)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    unsigned char buf[12];
    for (long long i = 0; i < nv; i++) {
        unsigned char b[24];
        double x[3];
        if (fread(b, 1, 24, fp) != 24) {
            sh_mesh_free(m);
            return sh_status_set(st, SH_EFORMAT, "%s: mesh stream truncated "
                                 "(vertex %lld of %lld)", what, i, nv);
        }
        for (int a = 0; a < 3; a++) {
            uint64_t u = 0;
            for (int k = 7; k >= 0; k--)
                u = u << 8 | b[8 * a + k];
            memcpy(&x[a], &u, 8);
        }
        sh_mesh_add_vertex(m, x[0], x[1], x[2]);
    }
    for (long long i = 0; i < nt; i++) {
        if (fread(buf, 1, 12, fp) != 12) {
            sh_mesh_free(m);
            return sh_status_set(st, SH_EFORMAT, "%s: mesh stream truncated "
                                 "(triangle %lld of %lld)", what, i, nt);
        }
        int v[3];
        for (int a = 0; a < 3; a++)
            v[a] = (int32_t)rd_u32(buf + 4 * a, 0);
        sh_mesh_add_tri(m, v[0], v[1], v[2]);
    }
    *out = m;
    return SH_OK;
}

static int read_helper(const char *path, const char *python,
                       const char *helper, sh_mesh **out, sh_status *st)
{
    if (!python)
        python = getenv("SH_PYTHON");
    if (!python || !*python)
        python = "/usr/bin/python3";
    if (!helper)
        helper = getenv("SH_MESH_HELPER");
    if (!helper || !*helper)
        return sh_status_set(st, SH_EUSAGE, "%s: no meshio helper "
                             "(python/sh_mesh_helper.py; set SH_MESH_HELPER)",
                             path);
    if (access(helper, R_OK) != 0)
        return sh_status_set(st, SH_EIO, "meshio helper %s: %s", helper,
                             strerror(errno));
    int pfd[2], efd[2];
    if (pipe(pfd) || pipe(efd))
        return sh_status_set(st, SH_EIO, "pipe: %s", strerror(errno));
    fflush(NULL);
    pid_t pid = fork();
    if (pid < 0)
        return sh_status_set(st, SH_EIO, "fork: %s", strerror(errno));
    if (pid == 0) {
        dup2(pfd[1], 1);
        dup2(efd[1], 2);
        close(pfd[0]);
        close(pfd[1]);
        close(efd[0]);
        close(efd[1]);
        execl(python, python, helper, "read", path, (char *)NULL);
        fprintf(stderr, "cannot run %s: %s", python, strerror(errno));
        _exit(127);
    }
    close(pfd[1]);
    close(efd[1]);
    FILE *fp = fdopen(pfd[0], "rb");
    sh_mesh *m = NULL;
    int rc = sh_mesh_read_stream(fp, path, &m, st);
    /* drain */
    char tmp[4096];
    while (fread(tmp, 1, sizeof tmp, fp) > 0)
        ;
    fclose(fp);
    char err[400] = "";
    ssize_t k = read(efd[0], err, sizeof err - 1);
    close(efd[0]);
    if (k > 0) {
        err[k] = 0;
        /* last non-empty line */
        char *e = err + strlen(err);
        while (e > err && (e[-1] == '\n' || e[-1] == '\r'))
            *--e = 0;
        char *l = strrchr(err, '\n');
        memmove(err, l ? l + 1 : err, strlen(l ? l + 1 : err) + 1);
    } else
        err[0] = 0;
    int status = 0;
    waitpid(pid, &status, 0);
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        sh_mesh_free(m);
        return sh_status_set(st, SH_EFORMAT, "%s: meshio cannot read it (%s)",
                             path, err[0] ? err : "helper failed");
    }
    if (rc) {
        sh_mesh_free(m);
        return rc;
    }
    *out = m;
    return SH_OK;
}

int sh_mesh_read(const char *path, int native, const char *python,
                 const char *helper, sh_mesh **out, sh_status *st)
{
    *out = NULL;
    const char *dot = strrchr(path, '.');
    const char *ext = dot ? dot + 1 : "";
    int kind = !strcasecmp(ext, "stl") ? 1 : !strcasecmp(ext, "obj") ? 2
             : !strcasecmp(ext, "off") ? 3 : !strcasecmp(ext, "ply") ? 4 : 0;
    int rc;
    if (!native || kind == 0)
        rc = read_helper(path, python, helper, out, st);
    else {
        size_t len = 0;
        char *buf = slurp(path, &len, st);
        if (!buf)
            return st ? st->code : SH_EIO;
        if (len == 0) {
            free(buf);
            return sh_status_set(st, SH_EFORMAT, "%s: empty file", path);
        }
        switch (kind) {
        case 1: rc = read_stl(path, buf, len, out, st); break;
        case 2: rc = read_obj(path, buf, out, st); break;
        case 3: rc = read_off(path, buf, out, st); break;
        default: rc = read_ply(path, buf, len, out, st); break;
        }
        free(buf);
    }
    if (rc == SH_OK && (*out)->nt == 0) {
        sh_mesh_free(*out);
        *out = NULL;
        return sh_status_set(st, SH_EINVAL, "%s: no triangles", path);
    }
    if (rc == SH_OK)
        sh_status_clear(st);
    return rc;
}

/* ---- writers -------------------------------------------------------------------*/

static FILE *open_tmp(const char *path, char **tmp, sh_status *st)
{
    static unsigned counter;
    size_t l = strlen(path) + 48;
    *tmp = malloc(l);
    if (!*tmp) {
        sh_status_set(st, SH_ENOMEM, "out of memory");
        return NULL;
    }
    snprintf(*tmp, l, "%s.tmp.%ld.%u", path, (long)getpid(), counter++);
    FILE *f = fopen(*tmp, "wb");
    if (!f) {
        sh_status_set(st, SH_EIO, "%s: cannot create: %s", path, strerror(errno));
        free(*tmp);
        *tmp = NULL;
    }
    return f;
}

static int close_tmp(FILE *f, const char *path, char *tmp, sh_status *st)
{
    int bad = ferror(f) != 0;
    if (fclose(f) != 0)
        bad = 1;
    if (!bad && rename(tmp, path) != 0)
        bad = 1;
    if (bad) {
        unlink(tmp);
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: write error", path);
    }
    free(tmp);
    sh_status_clear(st);
    return SH_OK;
}

int sh_mesh_write_stl(const char *path, const sh_mesh *m, sh_status *st)
{
    char *tmp;
    FILE *f = open_tmp(path, &tmp, st);
    if (!f)
        return st ? st->code : SH_EIO;
    unsigned char hdr[80] = "binary STL written by shdda";
    fwrite(hdr, 1, 80, f);
    uint32_t nt = (uint32_t)m->nt;
    unsigned char b4[4] = {nt & 255, nt >> 8 & 255, nt >> 16 & 255, nt >> 24};
    fwrite(b4, 1, 4, f);
    for (int t = 0; t < m->nt; t++) {
        float r[12];
        const double *a = m->v + 3 * (size_t)m->t[3 * t], *b = m->v + 3 * (size_t)m->t[3 * t + 1],
                     *c = m->v + 3 * (size_t)m->t[3 * t + 2];
        double u[3], w[3];
        for (int e = 0; e < 3; e++) {
            u[e] = b[e] - a[e];
            w[e] = c[e] - a[e];
        }
        double n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2],
                       u[0] * w[1] - u[1] * w[0]};
        double l = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        for (int e = 0; e < 3; e++) {
            r[e] = (float)(l > 0 ? n[e] / l : 0);
            r[3 + e] = (float)a[e];
            r[6 + e] = (float)b[e];
            r[9 + e] = (float)c[e];
        }
        fwrite(r, 4, 12, f); /* x86-64: little-endian floats */
        unsigned char attr[2] = {0, 0};
        fwrite(attr, 1, 2, f);
    }
    return close_tmp(f, path, tmp, st);
}

int sh_mesh_write_ply(const char *path, const sh_mesh *m, sh_status *st)
{
    char *tmp;
    FILE *f = open_tmp(path, &tmp, st);
    if (!f)
        return st ? st->code : SH_EIO;
    fprintf(f, "ply\nformat ascii 1.0\ncomment written by shdda\n"
            "element vertex %d\nproperty double x\nproperty double y\n"
            "property double z\nelement face %d\n"
            "property list uchar int vertex_indices\nend_header\n", m->nv, m->nt);
    for (int i = 0; i < m->nv; i++)
        fprintf(f, "%.17g %.17g %.17g\n", m->v[3 * i], m->v[3 * i + 1], m->v[3 * i + 2]);
    for (int t = 0; t < m->nt; t++)
        fprintf(f, "3 %d %d %d\n", m->t[3 * t], m->t[3 * t + 1], m->t[3 * t + 2]);
    return close_tmp(f, path, tmp, st);
}

int sh_mesh_write_obj(const char *path, const sh_mesh *m, sh_status *st)
{
    char *tmp;
    FILE *f = open_tmp(path, &tmp, st);
    if (!f)
        return st ? st->code : SH_EIO;
    fprintf(f, "# written by shdda\n");
    for (int i = 0; i < m->nv; i++)
        fprintf(f, "v %.17g %.17g %.17g\n", m->v[3 * i], m->v[3 * i + 1], m->v[3 * i + 2]);
    for (int t = 0; t < m->nt; t++)
        fprintf(f, "f %d %d %d\n", m->t[3 * t] + 1, m->t[3 * t + 1] + 1, m->t[3 * t + 2] + 1);
    return close_tmp(f, path, tmp, st);
}
