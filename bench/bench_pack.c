/* Packing speed (sh_pack, lib/pack.c): the eight shipped Ottawa grains
 * (shape degree 14, as pipelines/paper-5.3-scene.sh), equivalent-sphere
 * diameter 1 m, random orientations, in a cubic box sized so that the
 * target solid fraction needs the given number of grains.  Rows: the
 * lattice with random orientations at 30 % for 1000 and 10,000 grains and
 * random sequential addition at 20 % for 1000 grains (RSA jams below 30 %
 * for these elongated grains, r_max / r_mean up to 2.1).  Every accepted
 * pair inside each other's bounding spheres was decided by the support
 * plane / radial bounds or the exact SH test (sh_pair_closest).  One
 * thread, wall clock, best of `reps` (default 1) runs.
 * Usage: bench_pack [max grains (default 10000)] [reps] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "shdda.h"
#include "shdda/scene.h"
#include "bench.h"

static const char *ids[8] = {"20001", "20002", "20013", "20039",
                             "20066", "20072", "20076", "20088"};

static sh_scene *base_scene(void)
{
    sh_status st;
    sh_scene *sc = sh_scene_alloc();
    for (int i = 0; i < 8; i++) {
        char path[256];
        snprintf(path, sizeof path,
                 "samples/vcctl-ottawa-sand/Ottawa-sand-anm-%s.dat", ids[i]);
        sh_anm *a = NULL;
        sh_shape *s = NULL;
        if (sh_anm_read(path, 13, &a, &st) || sh_anm_to_shape(a, &s, &st) ||
            sh_shape_prepare(s, &st) || sh_scene_add_shape(sc, s, NULL, &st)) {
            fprintf(stderr, "bench_pack: %s: %s\n", path, st.msg);
            exit(1);
        }
        sh_anm_free(a);
        sh_shape_free(s);
    }
    sh_material m = {"sand", 2650, 0.5, 0};
    sh_scene_add_material(sc, &m, NULL, &st);
    return sc;
}

static void row(const char *name, int place, long n, double frac, int reps)
{
    double L = cbrt(n * M_PI / 6 / frac);
    double best = INFINITY;
    sh_pack_report rep;
    memset(&rep, 0, sizeof rep);
    int rc = 0;
    char msg[sizeof(((sh_status *)0)->msg)] = "";
    for (int r = 0; r < reps; r++) {
        sh_scene *sc = base_scene();
        sh_pack_opts o;
        sh_pack_opts_default(&o);
        o.place = place;
        o.region.kind = SH_REGION_BOX;
        for (int d = 0; d < 3; d++) {
            o.region.lo[d] = -L / 2;
            o.region.hi[d] = L / 2;
        }
        o.size = SH_SIZE_ESD;
        o.d = 1;
        o.n = n;
        o.seed = 1;
        o.nthreads = 1;
        int sid[8] = {0, 1, 2, 3, 4, 5, 6, 7};
        sh_status st;
        double t0 = bench_now();
        rc = sh_pack(sc, sid, 8, &o, &rep, &st);
        double t = bench_now() - t0;
        if (rc)
            snprintf(msg, sizeof msg, "%s", st.msg);
        if (t < best)
            best = t;
        sh_scene_free(sc);
    }
    printf("| %s | %ld | %.1f | %.4f | %.2f | %.0f | %ld | %ld | %ld | %ld | "
           "%ld |%s%s\n",
           name, n, L, rep.fraction, best, rep.placed / best, rep.attempts,
           rep.cheap_accepts, rep.cheap_rejects, rep.exact_tests,
           rep.exact_overlaps, rc ? " FAILED: " : "", rc ? msg : "");
}

int main(int argc, char **argv)
{
    long nmax = argc > 1 ? atol(argv[1]) : 10000;
    int reps = argc > 2 ? atoi(argv[2]) : 1;
    if (reps < 1)
        reps = 1;
    sh_init();
    char cpu[256];
    bench_machine(cpu, sizeof cpu);
    printf("## Packing (issue 5, `bench/bench_pack.c`)\n\n");
    printf("8 Ottawa grains (degree 14), ESD 1 m, random orientations, cubic "
           "box; one thread, best of %d; %s.  Time includes the per-shape "
           "set-up (overlap hulls, pair shapes: about 0.4 s).\n\n", reps, cpu);
    printf("| placement | grains | box edge (m) | solid fraction | time (s) | "
           "grains/s | attempts | support-plane accepts | radial rejects | "
           "exact tests | exact: overlap |\n");
    printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
    row("lattice, 30 %", SH_PACK_LATTICE, nmax < 1000 ? nmax : 1000, 0.30,
        reps);
    if (nmax > 1000)
        row("lattice, 30 %", SH_PACK_LATTICE, nmax, 0.30, reps);
    row("RSA, 20 %", SH_PACK_RSA, nmax < 1000 ? nmax : 1000, 0.20, reps);
    return 0;
}
