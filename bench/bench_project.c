/* bench_project -- point -> SH-surface closest point: accuracy bars of the
 * default method against an independent reference (bench/proj_ref.h) on the
 * issue-4 query mix around every shipped grain, and speed against error of
 * every method, the paper's methods in the same run (docs/BENCHMARKS.md).
 *
 *   bench_project [--queries N] [--grains K] [--speed-only]
 *
 * Prints Markdown tables on stdout. */
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "bench.h"
#include "proj_ref.h"

static const char *const grains[] = {
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20001.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20002.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20013.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20039.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20066.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20072.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20076.dat",
    "samples/vcctl-ottawa-sand/Ottawa-sand-anm-20088.dat",
    "samples/vcctl-az-coarse-aggregate/AZ0.5-anm-00002.dat",
};
#define NGRAINS ((int)(sizeof grains / sizeof grains[0]))
#define NRAD 14     /* radial degree: xyz shapes of degree 15 (paper N = 15) */

typedef struct qset {
    size_t n;
    double *p;      /* 3n */
    double *dref;   /* n, unsigned reference distance */
    int *kind;
} qset;

static qset make_queries(const sh_shape *s, size_t n, unsigned long long seed)
{
    qset q = {n, malloc(3 * n * sizeof(double)), malloc(n * sizeof(double)),
              malloc(n * sizeof(int))};
    double sites[3 * 200];
    int ns = ref_concave_sites(s, sites, 200);
    ref_grid *g = ref_grid_alloc(s, 256, 512);
    sh_eval_ws *ev = sh_eval_ws_alloc(s->N);
    unsigned long long st = seed;
    for (size_t i = 0; i < n; i++) {
        q.kind[i] = ref_kind_of(i, n);
        ref_query(s, q.kind[i], &st, sites, ns, q.p + 3 * i, ev);
    }
    sh_eval_ws_free(ev);
#pragma omp parallel
    {
        sh_eval_ws *w = sh_eval_ws_alloc(s->N);
        double *buf = malloc((size_t)g->nt * g->np * sizeof(double)), f[3];
#pragma omp for schedule(dynamic, 64)
        for (size_t i = 0; i < n; i++)
            q.dref[i] = ref_closest(s, g, q.p + 3 * i, f, w, buf);
        free(buf);
        sh_eval_ws_free(w);
    }
    ref_grid_free(g);
    return q;
}

static void free_queries(qset *q)
{
    free(q->p);
    free(q->dref);
    free(q->kind);
}

typedef struct stats {
    double maxerr, sumit, secs, sumst, sumev;
    int maxit, nconv, n, signerr, wrong, maxst, nrep;
} stats;

/* run one method over all queries on one thread (best of `reps` timings);
 * error vs the reference */
static stats run(const sh_shape *s, const sh_proj_index *ix, qset *q,
                 const sh_proj_opts *o, size_t nmax, sh_proj_result *res, int reps)
{
    stats r = {0};
    sh_proj_ws *w = sh_proj_ws_alloc(s->N);
    size_t n = q->n < nmax ? q->n : nmax;
    r.secs = INFINITY;
    for (int rep = 0; rep < reps; rep++) {
        double t0 = bench_now();
        for (size_t i = 0; i < n; i++)
            sh_project_point(s, ix, q->p + 3 * i, o, res + i, w);
        double dt = bench_now() - t0;
        r.secs = dt < r.secs ? dt : r.secs;
    }
    /* a verified surface point closer than the reference proves the
     * reference missed that basin (proj_ref.h, ref_repair) */
    sh_eval_ws *ev = sh_eval_ws_alloc(s->N);
    for (size_t i = 0; i < n; i++)
        r.nrep += ref_repair(s, q->p + 3 * i, res[i].chart, res[i].theta, res[i].phi,
                             res[i].dist, &q->dref[i], ev);
    sh_eval_ws_free(ev);
    for (size_t i = 0; i < n; i++) {
        double e = fabs(fabs(res[i].dist) - q->dref[i]) / s->mass.r_max;
        if (e > r.maxerr)
            r.maxerr = e;
        r.sumit += res[i].iter;
        if (res[i].iter > r.maxit)
            r.maxit = res[i].iter;
        r.nconv += res[i].converged;
        r.wrong += e > 1e-10;
        r.sumst += res[i].starts;
        r.sumev += res[i].evals;
        if (res[i].starts > r.maxst)
            r.maxst = res[i].starts;
    }
    r.n = (int)n;
    sh_proj_ws_free(w);
    return r;
}

int main(int argc, char **argv)
{
    size_t nq = 100000;
    int ngr = NGRAINS, speed_only = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--queries") && i + 1 < argc)
            nq = strtoul(argv[++i], NULL, 10);
        else if (!strcmp(argv[i], "--grains") && i + 1 < argc)
            ngr = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--speed-only"))
            speed_only = 1;
    }
    if (ngr > NGRAINS)
        ngr = NGRAINS;
    sh_init();
    char machine[256];
    bench_machine(machine, sizeof machine);
    printf("# bench_project (%s, %d threads available)\n\n", machine, omp_get_max_threads());
    sh_proj_result *res = malloc(nq * sizeof *res);
    sh_proj_opts on;
    sh_proj_opts_default(&on);

    if (!speed_only) {
        printf("## Default method (Newton) vs reference, %zu queries per grain, xyz degree %d\n\n",
               nq, NRAD + 1);
        printf("| grain | converged | err > 1e-10 size | max err / size | mean it | max it | "
               "mean evals | mean / max starts | wrong sign | worst kind | us/query | reference "
               "repaired |\n"
               "|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for (int gi = 0; gi < ngr; gi++) {
            sh_shape *s = ref_load_anm(grains[gi], NRAD);
            if (!s)
                return 1;
            sh_proj_index *ix = sh_proj_index_alloc(s, NULL);
            qset q = make_queries(s, nq, 1000 + gi);
            stats st = run(s, ix, &q, &on, nq, res, 1);
            double kerr[8] = {0};
            int signerr = 0;
            for (size_t i = 0; i < nq; i++) {
                double e = fabs(fabs(res[i].dist) - q.dref[i]) / s->mass.r_max;
                if (e > kerr[q.kind[i]])
                    kerr[q.kind[i]] = e;
                if (q.kind[i] == 4 && res[i].dist > 0)
                    signerr++;
            }
            int wk = 0;
            for (int k = 1; k < 8; k++)
                if (kerr[k] > kerr[wk])
                    wk = k;
            const char *nm = strrchr(grains[gi], '/') + 1;
            printf("| %s | %d/%d | %d | %.2e | %.2f | %d | %.2f | %.3f / %d | %d | %s %.1e | %.2f | "
                   "%d |\n", nm,
                   st.nconv, st.n, st.wrong, st.maxerr, st.sumit / st.n, st.maxit,
                   st.sumev / st.n, st.sumst / st.n, st.maxst, signerr, ref_kind_name[wk],
                   kerr[wk], 1e6 * st.secs / st.n, st.nrep);
            fflush(stdout);
            if (getenv("BENCH_DUMP")) {
                for (size_t i = 0; i < nq; i++) {
                    double e = fabs(fabs(res[i].dist) - q.dref[i]) / s->mass.r_max;
                    if (e > 1e-10 || !res[i].converged || res[i].iter > 15)
                        fprintf(stderr, "%s kind %s p %.17g %.17g %.17g d %.17g ref %.17g it %d conv %d starts %d\n",
                                nm, ref_kind_name[q.kind[i]], q.p[3 * i], q.p[3 * i + 1],
                                q.p[3 * i + 2], res[i].dist, q.dref[i], res[i].iter,
                                res[i].converged, res[i].starts);
                }
            }
            free_queries(&q);
            sh_proj_index_free(ix);
            sh_shape_free(s);
        }
        printf("\n");
    }

    /* ---- speed vs error, grain 20001 ---- */
    {
        size_t ns = nq < 20000 ? nq : 20000;
        sh_shape *s = ref_load_anm(grains[0], NRAD);
        sh_proj_index *ix = sh_proj_index_alloc(s, NULL);
        qset q = make_queries(s, ns, 77);
        printf("## Speed against error, %s, xyz degree %d, %zu queries of the mix, one core\n\n",
               "Ottawa-sand-anm-20001", NRAD + 1, ns);
        /* global: 1 = --global, -1 = Newton without the basin check (the
         * previous default, local only); nopatch: start_patch = 0 */
        struct { int m, start; double tol; int global, nopatch; } cfg[] = {
            {SH_PROJ_HUWALLNER, SH_PROJ_START_SCAN, 1e-5, 0, 0},
            {SH_PROJ_FIRST, SH_PROJ_START_SCAN, 1e-5, 0, 0},
            {SH_PROJ_HUWALLNER, SH_PROJ_START_INDEX, 1e-5, 0, 0},
            {SH_PROJ_HUWALLNER, SH_PROJ_START_INDEX, 1e-7, 0, 0},
            {SH_PROJ_FIRST, SH_PROJ_START_INDEX, 1e-7, 0, 0},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-4, 0, 0},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-6, 0, 0},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-8, 0, 0},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-10, 0, 0},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-10, 0, 1},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-12, 0, 0},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-12, 0, 1},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-8, -1, 0},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-12, -1, 0},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-12, -1, 1},
            {SH_PROJ_NEWTON, SH_PROJ_START_INDEX, 1e-12, 1, 0},
        };
        /* the default method once first, so that every row is scored against
         * the same (repaired) reference */
        stats pre = run(s, ix, &q, &on, ns, res, 1);
        printf("(reference repaired for %d of %zu queries: a verified surface point of the "
               "default method was closer)\n\n", pre.nrep, ns);
        /* the header after that note: a Markdown table's rows must follow its
         * header (python/sh_bench_plots.py reads the table) */
        printf("| method | start | tol | converged | err > 1e-10 size | max err / size | mean it | "
               "max it | mean evals | mean starts | us/query | queries/s | speed-up vs paper HW |\n"
               "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        const char *mname[] = {"newton", "first", "huwallner"};
        double base = 0;
        for (size_t c = 0; c < sizeof cfg / sizeof cfg[0]; c++) {
            sh_proj_opts o;
            if (cfg[c].m == SH_PROJ_NEWTON)
                sh_proj_opts_default(&o);
            else
                sh_proj_opts_paper(&o, cfg[c].m);
            o.start = cfg[c].start;
            o.tol = cfg[c].tol;
            o.global = cfg[c].global > 0;
            if (cfg[c].global < 0)
                o.basin_check = 0;
            if (cfg[c].nopatch)
                o.start_patch = 0;
            size_t nn = cfg[c].global > 0 ? (ns < 2000 ? ns : 2000) : ns;
            stats st = run(s, ix, &q, &o, nn, res, cfg[c].global > 0 ? 1 : 3);
            double us = 1e6 * st.secs / st.n;
            if (c == 0)
                base = us;
            printf("| %s%s%s | %s | %g | %d/%d | %d | %.2e | %.2f | %d | %.2f | %.2f | %.3f | %.0f | "
                   "%.1f |\n",
                   mname[cfg[c].m],
                   cfg[c].global > 0 ? " --global" : cfg[c].global < 0 ? " (no basin check)" : "",
                   cfg[c].nopatch ? " (no start patches)" : "",
                   cfg[c].start ? "65x65 scan" : "block index", cfg[c].tol, st.nconv, st.n,
                   st.wrong, st.maxerr, st.sumit / st.n, st.maxit, st.sumev / st.n,
                   st.sumst / st.n, us, 1e6 / us, base / us);
            fflush(stdout);
        }
        /* batch, both cores */
        printf("\n| batch (newton, tol 1e-12) | threads | us/query | queries/s | identical to 1 thread |\n|---|---|---|---|---|\n");
        sh_proj_result *r1 = malloc(ns * sizeof *r1);
        for (int th = 1; th <= 2; th++) {
            double t0 = bench_now();
            sh_project_points(s, ix, ns, q.p, &on, th == 1 ? r1 : res, th, NULL);
            double dt = bench_now() - t0;
            int same = 1;
            for (size_t i = 0; th == 2 && i < ns; i++)
                same &= r1[i].dist == res[i].dist && r1[i].iter == res[i].iter &&
                        r1[i].theta == res[i].theta && r1[i].phi == res[i].phi &&
                        !memcmp(r1[i].foot, res[i].foot, sizeof r1[i].foot);
            printf("| sh_project_points | %d | %.3f | %.0f | %s |\n", th, 1e6 * dt / ns, ns / dt,
                   same ? "yes" : "NO");
        }
        free(r1);
        free_queries(&q);
        sh_proj_index_free(ix);
        sh_shape_free(s);
    }
    free(res);
    return 0;
}
