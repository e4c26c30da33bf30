/* bench/proj_ref.h -- independent reference for point -> SH-surface closest
 * points, and the query mix of issue 4, shared by bench/bench_project.c and
 * tests/unit/test_project.c.
 *
 * Reference: brute force over a dense nt x np grid of surface points
 * (chart 0), the best K grid-local minima polished by a Levenberg-Marquardt
 * iteration (a different algorithm from the library's Newton) on the chart
 * away from the poles, until the tangential residual is <= 1e-14 x size or
 * stagnates.  The smallest polished distance is the reference.
 */
#ifndef SHDDA_PROJ_REF_H
#define SHDDA_PROJ_REF_H
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "shdda.h"
#include "shdda/contact.h"

#define REF_FN static __attribute__((unused))

typedef struct ref_grid {
    int nt, np;
    double *x, *y, *z;      /* nt*np surface points, i*np + j */
    double size;            /* r_max */
    double c[3];            /* centroid */
} ref_grid;

REF_FN ref_grid *ref_grid_alloc(const sh_shape *s, int nt, int np)
{
    ref_grid *g = calloc(1, sizeof *g);
    sh_eval_ws *ev = sh_eval_ws_alloc(s->N);
    g->nt = nt;
    g->np = np;
    size_t n = (size_t)nt * np;
    g->x = malloc(3 * n * sizeof(double));
    g->y = g->x + n;
    g->z = g->y + n;
    for (size_t k = 0; k < n; k++) {
        sh_surf_point sp;
        sh_shape_eval(s, 0, (k / np + 0.5) * M_PI / nt, 2 * M_PI * (k % np) / np, 0, &sp, ev);
        g->x[k] = sp.x[0];
        g->y[k] = sp.x[1];
        g->z[k] = sp.x[2];
    }
    g->size = s->mass.r_max;
    memcpy(g->c, s->mass.centroid, sizeof g->c);
    sh_eval_ws_free(ev);
    return g;
}

REF_FN void ref_grid_free(ref_grid *g)
{
    if (!g)
        return;
    free(g->x);
    free(g);
}

/* Levenberg-Marquardt on f = |x - p|^2/2 from (t, ph) of chart 0; returns
 * the distance (unsigned), foot in foot[3]. */
REF_FN double ref_polish(const sh_shape *s, const double p[3], double t, double ph,
                         double size, double foot[3], sh_eval_ws *ev)
{
    int chart = 0;
    double mu = 1e-3;
    sh_surf_point sp;
    for (int it = 0; it < 200; it++) {
        if (sin(t) < 0.5) {
            double t2, p2;
            sh_chart_map(chart, t, ph, &t2, &p2);
            chart = !chart;
            t = t2;
            ph = p2;
        }
        sh_shape_eval(s, chart, t, ph, 2, &sp, ev);
        double r[3] = {sp.x[0] - p[0], sp.x[1] - p[1], sp.x[2] - p[2]};
        double f = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
        double E = 0, F = 0, G = 0, g0 = 0, g1 = 0, h00, h01, h11;
        for (int c = 0; c < 3; c++) {
            E += sp.xt[c] * sp.xt[c];
            F += sp.xt[c] * sp.xp[c];
            G += sp.xp[c] * sp.xp[c];
            g0 += r[c] * sp.xt[c];
            g1 += r[c] * sp.xp[c];
        }
        double det = E * G - F * F;
        double tn = sqrt(fmax(0, (G * g0 * g0 - 2 * F * g0 * g1 + E * g1 * g1) / det));
        memcpy(foot, sp.x, 3 * sizeof(double));
        if (tn <= 1e-14 * size)
            return sqrt(f);
        h00 = E;
        h01 = F;
        h11 = G;
        for (int c = 0; c < 3; c++) {
            h00 += r[c] * sp.xtt[c];
            h01 += r[c] * sp.xtp[c];
            h11 += r[c] * sp.xpp[c];
        }
        int ok = 0;
        for (int k = 0; k < 60 && !ok; k++) {
            double a00 = h00 + mu * E, a11 = h11 + mu * G, a01 = h01;
            double dd = a00 * a11 - a01 * a01;
            if (!(a00 > 0 && dd > 0)) {
                mu = mu * 4 + 1e-3;
                continue;
            }
            double d0 = -(a11 * g0 - a01 * g1) / dd, d1 = -(a00 * g1 - a01 * g0) / dd;
            sh_surf_point tr;
            sh_shape_eval(s, chart, t + d0, ph + d1, 0, &tr, ev);
            double f2 = 0;
            for (int c = 0; c < 3; c++)
                f2 += (tr.x[c] - p[c]) * (tr.x[c] - p[c]);
            if (f2 <= f) {
                t += d0;
                ph += d1;
                if (t < 0) { t = -t; ph += M_PI; }
                if (t > M_PI) { t = 2 * M_PI - t; ph += M_PI; }
                ph = fmod(ph, 2 * M_PI);
                if (ph < 0) ph += 2 * M_PI;
                mu = fmax(mu * 0.25, 1e-12);
                ok = 1;
                if (f2 == f)
                    return sqrt(f2);
            } else {
                mu = mu * 4 + 1e-6;
            }
        }
        if (!ok)
            return sqrt(f);
    }
    {
        double r[3] = {foot[0] - p[0], foot[1] - p[1], foot[2] - p[2]};
        return sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    }
}

/* Reference distance (unsigned) and foot: brute force over the grid, then
 * polish the K best grid-local minima (8-neighbourhood, phi periodic). */
#define REF_K 16
REF_FN double ref_closest(const sh_shape *s, const ref_grid *g, const double p[3],
                          double foot[3], sh_eval_ws *ev, double *d2buf)
{
    const int nt = g->nt, np = g->np;
    size_t n = (size_t)nt * np;
    double mn = INFINITY;
    for (size_t k = 0; k < n; k++) {
        double dx = g->x[k] - p[0], dy = g->y[k] - p[1], dz = g->z[k] - p[2];
        double d2 = dx * dx + dy * dy + dz * dz;
        d2buf[k] = d2;
        mn = fmin(mn, d2);
    }
    /* candidates: local minima with distance within 0.2 size of the best */
    double lim = sqrt(mn) + 0.2 * g->size;
    lim *= lim;
    int cand[REF_K];
    double cd[REF_K];
    int nc = 0;
    for (size_t k = 0; k < n; k++) {
        double d2 = d2buf[k];
        if (d2 > lim)
            continue;
        int i = k / np, j = k % np, ismin = 1;
        for (int di = -1; di <= 1 && ismin; di++)
            for (int dj = -1; dj <= 1; dj++) {
                int ii = i + di, jj = (j + dj + np) % np;
                if (ii < 0 || ii >= nt || (di == 0 && dj == 0))
                    continue;
                if (d2buf[(size_t)ii * np + jj] < d2) {
                    ismin = 0;
                    break;
                }
            }
        if (!ismin)
            continue;
        if (nc < REF_K) {
            cand[nc] = (int)k;
            cd[nc++] = d2;
        } else {
            int w = 0;
            for (int q = 1; q < REF_K; q++)
                if (cd[q] > cd[w])
                    w = q;
            if (d2 < cd[w]) {
                cand[w] = (int)k;
                cd[w] = d2;
            }
        }
    }
    double best = INFINITY, f[3];
    for (int q = 0; q < nc; q++) {
        int k = cand[q];
        double d = ref_polish(s, p, (k / np + 0.5) * M_PI / nt, 2 * M_PI * (k % np) / np,
                              g->size, f, ev);
        if (d < best) {
            best = d;
            memcpy(foot, f, sizeof f);
        }
    }
    return best;
}

/* Repair of a reference that missed a basin.  The grid reference can miss
 * a minimum whose basin is narrower than its grid spacing (seen: 2 of
 * 40,000 concave queries at 256 x 512).  If the method under test reports a
 * foot (chart, theta, phi) that is a real surface point -- re-evaluated here,
 * its distance equal to the reported one to 1e-12 size -- and closer than
 * the reference by more than 1e-10 size, that point bounds the true minimum
 * from above, so the reference was wrong: it is replaced by the LM
 * polish (chart 0) from that point.  Returns 1 if dref was replaced. */
REF_FN int ref_repair(const sh_shape *s, const double p[3], int chart, double theta,
                      double phi, double dist, double *dref, sh_eval_ws *ev)
{
    double size = s->mass.r_max;
    if (!(fabs(dist) < *dref - 1e-10 * size))
        return 0;
    sh_surf_point sp;
    sh_shape_eval(s, chart, theta, phi, 0, &sp, ev);
    double r[3] = {sp.x[0] - p[0], sp.x[1] - p[1], sp.x[2] - p[2]};
    double d = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    if (fabs(d - fabs(dist)) > 1e-12 * size)
        return 0;      /* not a verified surface point: the reference stands */
    double t = theta, ph = phi, f[3];
    if (chart)
        sh_chart_map(1, theta, phi, &t, &ph);
    double dp = ref_polish(s, p, t, ph, size, f, ev);
    *dref = fmin(d, dp);
    return 1;
}

/* ---- query mix (issue 4) ------------------------------------------------
 * kind: 0 shell (0.3 .. 1.6 size from the centroid, random direction),
 * 1 within 3 deg of a chart-0 pole (direction from the body origin),
 * 2 on the surface, 3 near the surface along the normal (+-1e-6 .. 0.1 size),
 * 4 inside (uniform in the ball of radius 0.9 r_min about the centroid),
 * 5 at or within 1e-3 size of the centroid, 6 far (3 .. 100 size),
 * 7 near a concave, high-curvature surface point, along its normal.
 * Fractions (of 100): 25 10 10 15 15 2 8 15. */
static const int ref_mix[8] = {25, 10, 10, 15, 15, 2, 8, 15};
static const char *const ref_kind_name[8] = {
    "shell", "pole3deg", "on-surface", "near-surface", "inside",
    "centroid", "far", "concave"};

static inline unsigned long long ref_rng_next(unsigned long long *st)
{
    unsigned long long z = (*st += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}
static inline double ref_u01(unsigned long long *st)
{
    return (ref_rng_next(st) >> 11) * (1.0 / 9007199254740992.0);
}
REF_FN void ref_dir(unsigned long long *st, double u[3])
{
    double z = 2 * ref_u01(st) - 1, a = 2 * M_PI * ref_u01(st), r = sqrt(fmax(0, 1 - z * z));
    u[0] = r * cos(a);
    u[1] = r * sin(a);
    u[2] = z;
}

/* Concave high-curvature sites: grid points (chart 0, 130 x 260) where the
 * shape operator has a positive eigenvalue (concave direction, outward
 * normal), sorted by that eigenvalue; the top `max` are kept as
 * (theta, phi, kappa). Returns the count. */
REF_FN int ref_concave_sites(const sh_shape *s, double *sites, int max)
{
    sh_eval_ws *ev = sh_eval_ws_alloc(s->N);
    int cnt = 0;
    for (int i = 6; i < 124; i++)
        for (int j = 0; j < 260; j++) {
            double t = (i + 0.5) * M_PI / 130, ph = 2 * M_PI * j / 260;
            sh_surf_point sp;
            double E, F, G, L, M, N;
            sh_shape_eval(s, 0, t, ph, 2, &sp, ev);
            sh_surf_fundamental(&sp, &E, &F, &G, &L, &M, &N);
            /* eigenvalues of (I^-1 II): k^2 det(I) - k (EN - 2FM + GL) + det(II) */
            double a = E * G - F * F, b = -(E * N - 2 * F * M + G * L), c = L * N - M * M;
            double disc = sqrt(fmax(0, b * b - 4 * a * c)), k = (-b + disc) / (2 * a);
            if (k <= 0)
                continue;
            /* keep the max largest (insertion into a small sorted list) */
            int pos = cnt < max ? cnt : max;
            while (pos > 0 && sites[3 * (pos - 1) + 2] < k)
                pos--;
            if (pos >= max)
                continue;
            int last = cnt < max ? cnt : max - 1;
            memmove(sites + 3 * (pos + 1), sites + 3 * pos, 3 * (last - pos) * sizeof(double));
            sites[3 * pos] = t;
            sites[3 * pos + 1] = ph;
            sites[3 * pos + 2] = k;
            if (cnt < max)
                cnt++;
        }
    sh_eval_ws_free(ev);
    return cnt;
}

/* Query i of kind `kind` into p. */
REF_FN void ref_query(const sh_shape *s, int kind, unsigned long long *st,
                      const double *sites, int nsites, double p[3], sh_eval_ws *ev)
{
    const double R = s->mass.r_max, *c = s->mass.centroid;
    double u[3];
    sh_surf_point sp;
    double n[3];
    switch (kind) {
    case 0: {
        double rho = (0.3 + 1.3 * ref_u01(st)) * R;
        ref_dir(st, u);
        for (int k = 0; k < 3; k++)
            p[k] = c[k] + rho * u[k];
        return;
    }
    case 1: { /* direction within 3 deg of +-z, radius 0.2 .. 1.5 R */
        double a = 3.0 * M_PI / 180 * sqrt(ref_u01(st)), b = 2 * M_PI * ref_u01(st);
        double rho = (0.2 + 1.3 * ref_u01(st)) * R, sg = ref_u01(st) < 0.5 ? 1 : -1;
        p[0] = rho * sin(a) * cos(b);
        p[1] = rho * sin(a) * sin(b);
        p[2] = sg * rho * cos(a);
        return;
    }
    case 2:
    case 3: {
        ref_dir(st, u);
        double t = acos(u[2]), ph = atan2(u[1], u[0]);
        sh_shape_eval(s, 0, t, ph, 1, &sp, ev);
        sh_surf_normal(&sp, n);
        double d = 0;
        if (kind == 3)
            d = (ref_u01(st) < 0.5 ? -1 : 1) * R * pow(10, -6 + 5 * ref_u01(st));
        for (int k = 0; k < 3; k++)
            p[k] = sp.x[k] + d * n[k];
        return;
    }
    case 4: {
        double rho = 0.9 * s->mass.r_min * cbrt(ref_u01(st));
        ref_dir(st, u);
        for (int k = 0; k < 3; k++)
            p[k] = c[k] + rho * u[k];
        return;
    }
    case 5: {
        double rho = ref_u01(st) < 0.2 ? 0 : 1e-3 * R * ref_u01(st);
        ref_dir(st, u);
        for (int k = 0; k < 3; k++)
            p[k] = c[k] + rho * u[k];
        return;
    }
    case 6: {
        double rho = 3 * R * pow(100.0 / 3, ref_u01(st));
        ref_dir(st, u);
        for (int k = 0; k < 3; k++)
            p[k] = c[k] + rho * u[k];
        return;
    }
    default: {
        if (nsites == 0) {
            ref_query(s, 2, st, sites, nsites, p, ev);
            return;
        }
        int q = (int)(ref_u01(st) * nsites);
        if (q >= nsites)
            q = nsites - 1;
        double t = sites[3 * q] + 0.01 * (ref_u01(st) - 0.5),
               ph = sites[3 * q + 1] + 0.02 * (ref_u01(st) - 0.5), k = sites[3 * q + 2];
        sh_shape_eval(s, 0, t, ph, 1, &sp, ev);
        sh_surf_normal(&sp, n);
        /* outside along n, up to 0.9 of the concave radius 1/k (the foot stays),
         * or inside */
        double d = ref_u01(st) < 0.7 ? 0.9 / k * ref_u01(st) : -0.05 * R * ref_u01(st);
        for (int j = 0; j < 3; j++)
            p[j] = sp.x[j] + d * n[j];
        return;
    }
    }
}

/* kind of query i of n by the mix fractions (deterministic) */
REF_FN int ref_kind_of(size_t i, size_t n)
{
    double f = 100.0 * (double)i / (double)n, acc = 0;
    for (int k = 0; k < 8; k++) {
        acc += ref_mix[k];
        if (f < acc)
            return k;
    }
    return 7;
}

/* Shape of an anm file at radial degree Nrad (xyz degree Nrad + 1),
 * prepared; NULL on failure. */
REF_FN sh_shape *ref_load_anm(const char *path, int Nrad)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    if (sh_anm_read(path, Nrad, &a, &st) || sh_anm_to_shape(a, &s, &st) ||
        sh_shape_prepare(s, &st)) {
        fprintf(stderr, "%s: %s\n", path, st.msg);
        sh_anm_free(a);
        sh_shape_free(s);
        return NULL;
    }
    sh_anm_free(a);
    return s;
}

#endif
