/* lib/marching.c -- marching tetrahedra on a regular grid (see
 * sh_marching_tets in shdda/fit.h).
 *
 * Every cube is split into the 6 tetrahedra of the Kuhn (Freudenthal)
 * triangulation, all sharing the cube's main diagonal (0,0,0)-(1,1,1).  The
 * split is the same in every cube, so neighbouring cubes' tetrahedra meet
 * face to face and the grid is one simplicial complex.  The level set of
 * the piecewise-linear interpolant on it is therefore a closed 2-manifold
 * wherever the field is below iso on the border (no ambiguous cases, unlike
 * the 256-case marching cubes table).  A vertex lies on a grid edge from
 * corner p to p + d, d one of the 7 non-zero 0/1 vectors; it is keyed by
 * (index of p, d) and shared by every tetrahedron using that edge.
 * Triangles are oriented with their normal towards the outside (f <= iso)
 * corners of their tetrahedron. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include "shdda/fit.h"

typedef struct ehash {
    uint64_t *key;
    int *val;
    size_t cap, n;
} ehash;

static int eh_grow(ehash *h)
{
    size_t nc = h->cap ? 2 * h->cap : 1 << 14;
    uint64_t *nk = malloc(nc * sizeof *nk);
    int *nv = malloc(nc * sizeof *nv);
    if (!nk || !nv) {
        free(nk);
        free(nv);
        return -1;
    }
    for (size_t i = 0; i < nc; i++)
        nk[i] = UINT64_MAX;
    for (size_t i = 0; i < h->cap; i++)
        if (h->key[i] != UINT64_MAX) {
            size_t j = (size_t)((h->key[i] * 0x9E3779B97F4A7C15ull) >> 20) & (nc - 1);
            while (nk[j] != UINT64_MAX)
                j = (j + 1) & (nc - 1);
            nk[j] = h->key[i];
            nv[j] = h->val[i];
        }
    free(h->key);
    free(h->val);
    h->key = nk;
    h->val = nv;
    h->cap = nc;
    return 0;
}

/* slot of key (existing or empty) */
static size_t eh_slot(const ehash *h, uint64_t key)
{
    size_t j = (size_t)((key * 0x9E3779B97F4A7C15ull) >> 20) & (h->cap - 1);
    while (h->key[j] != UINT64_MAX && h->key[j] != key)
        j = (j + 1) & (h->cap - 1);
    return j;
}

int sh_marching_tets(const float *f, int nx, int ny, int nz, double iso,
                     sh_mesh *m, sh_status *st)
{
    if (nx < 2 || ny < 2 || nz < 2)
        return sh_status_set(st, SH_EINVAL, "field %d x %d x %d too small",
                             nx, ny, nz);
    /* corner c (bits x=1, y=2, z=4) offsets */
    const size_t sx = 1, sy = (size_t)nx, sz = (size_t)nx * ny;
    size_t off[8];
    for (int c = 0; c < 8; c++)
        off[c] = (c & 1 ? sx : 0) + (c & 2 ? sy : 0) + (c & 4 ? sz : 0);
    /* the 6 Kuhn tetrahedra: 0 -> a -> a|b -> 7 for axis orders (a, b, c) */
    static const int tets[6][4] = {{0, 1, 3, 7}, {0, 1, 5, 7}, {0, 2, 3, 7},
                                   {0, 2, 6, 7}, {0, 4, 5, 7}, {0, 4, 6, 7}};
    ehash h = {0};
    int base = m->nv;
    if (eh_grow(&h))
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    int rc = SH_OK;
    for (int k = 0; k + 1 < nz; k++)
        for (int j = 0; j + 1 < ny; j++)
            for (int i = 0; i + 1 < nx; i++) {
                size_t p0 = (size_t)i + sy * j + sz * k;
                double v[8];
                int nin = 0;
                for (int c = 0; c < 8; c++) {
                    v[c] = f[p0 + off[c]];
                    nin += v[c] > iso;
                }
                if (nin == 0 || nin == 8)
                    continue;
                for (int t = 0; t < 6; t++) {
                    const int *q = tets[t];
                    int in[4], nI = 0, out[4], nO = 0;
                    for (int a = 0; a < 4; a++) {
                        if (v[q[a]] > iso)
                            in[nI++] = q[a];
                        else
                            out[nO++] = q[a];
                    }
                    if (nI == 0 || nI == 4)
                        continue;
                    /* crossing edges, each a vertex index */
                    int ev[4][2], nE = 0;
                    if (nI == 1 || nI == 3) {
                        int lone = nI == 1 ? in[0] : out[0];
                        const int *oth = nI == 1 ? out : in;
                        for (int a = 0; a < 3; a++) {
                            ev[nE][0] = lone;
                            ev[nE][1] = oth[a];
                            nE++;
                        }
                    } else { /* quad in cyclic order: i0o0, i0o1, i1o1, i1o0 */
                        ev[0][0] = in[0]; ev[0][1] = out[0];
                        ev[1][0] = in[0]; ev[1][1] = out[1];
                        ev[2][0] = in[1]; ev[2][1] = out[1];
                        ev[3][0] = in[1]; ev[3][1] = out[0];
                        nE = 4;
                    }
                    int vid[4];
                    for (int e = 0; e < nE; e++) {
                        int ca = ev[e][0], cb = ev[e][1];
                        /* corners of a Kuhn tetrahedron are nested
                         * (0 < a < a|b < 7 as bit sets) */
                        int lo = ca & cb, hi = ca | cb;
                        int d = lo ^ hi;
                        size_t pl = p0 + off[lo];
                        uint64_t key = (uint64_t)pl * 8 + (uint64_t)d;
                        if (2 * (h.n + 1) > h.cap && eh_grow(&h)) {
                            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                            goto done;
                        }
                        size_t s = eh_slot(&h, key);
                        if (h.key[s] == key) {
                            vid[e] = h.val[s];
                            continue;
                        }
                        double fl = f[pl], fh = f[pl + (off[hi] - off[lo])];
                        double tt = (iso - fl) / (fh - fl);
                        /* keep vertices off the grid corners, so that no
                         * two edge vertices coincide (1e-4 voxel) */
                        if (tt < 1e-4) tt = 1e-4;
                        if (tt > 1 - 1e-4) tt = 1 - 1e-4;
                        double x = i + ((lo & 1) + tt * ((hi & 1) - (lo & 1)));
                        double y = j + ((lo >> 1 & 1) + tt * ((hi >> 1 & 1) - (lo >> 1 & 1)));
                        double z = k + ((lo >> 2 & 1) + tt * ((hi >> 2 & 1) - (lo >> 2 & 1)));
                        int id = sh_mesh_add_vertex(m, x, y, z);
                        if (id < 0) {
                            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                            goto done;
                        }
                        h.key[s] = key;
                        h.val[s] = id;
                        h.n++;
                        vid[e] = id;
                    }
                    /* direction towards the outside corners */
                    double dir[3] = {0, 0, 0};
                    for (int a = 0; a < nO; a++) {
                        dir[0] += (out[a] & 1) / (double)nO;
                        dir[1] += (out[a] >> 1 & 1) / (double)nO;
                        dir[2] += (out[a] >> 2 & 1) / (double)nO;
                    }
                    for (int a = 0; a < nI; a++) {
                        dir[0] -= (in[a] & 1) / (double)nI;
                        dir[1] -= (in[a] >> 1 & 1) / (double)nI;
                        dir[2] -= (in[a] >> 2 & 1) / (double)nI;
                    }
                    int tri[2][3] = {{vid[0], vid[1], vid[2]}, {vid[0], vid[2], vid[3]}};
                    int ntri = nE == 4 ? 2 : 1;
                    for (int r = 0; r < ntri; r++) {
                        const double *A = m->v + 3 * (size_t)tri[r][0],
                                     *B = m->v + 3 * (size_t)tri[r][1],
                                     *C = m->v + 3 * (size_t)tri[r][2];
                        double u[3], w[3];
                        for (int e = 0; e < 3; e++) {
                            u[e] = B[e] - A[e];
                            w[e] = C[e] - A[e];
                        }
                        double n0 = u[1] * w[2] - u[2] * w[1], n1 = u[2] * w[0] - u[0] * w[2],
                               n2 = u[0] * w[1] - u[1] * w[0];
                        int ok = n0 * dir[0] + n1 * dir[1] + n2 * dir[2] >= 0;
                        if (sh_mesh_add_tri(m, tri[r][0], ok ? tri[r][1] : tri[r][2],
                                            ok ? tri[r][2] : tri[r][1])) {
                            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                            goto done;
                        }
                    }
                }
            }
    (void)base;
done:
    free(h.key);
    free(h.val);
    return rc;
}
