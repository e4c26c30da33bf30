/* Benchmark: the DDA step on real grains (the 8 shipped Ottawa grains, xyz
 * degree 14 files read at N = 15 scaled to the unit sphere, then to radius
 * 0.95 m), three ways of solving the contact problem in the same run:
 *   paper  the paper's mode (position-level gap, fixed tangent,
 *          projection-contraction in the compatibility iteration,
 *          separation-based correction): the baseline of every ratio;
 *   pgs    the isotropic Coulomb cone by projected Gauss-Seidel;
 *   apgd   the same law by accelerated projected gradient descent with
 *          restarts.
 *
 * Part 1, settling in a box: grains start on a lattice (spacing 2 m, the
 * lowest layer 2 cm above the floor) and fall under gravity; the first
 * 1000 steps are timed (300 for the paper mode and APGD at 1000 grains in
 * the quick run, 100 steps for 10,000 grains, whose lowest layer lands at
 * step ~65: the column "steps" says how many).
 * Part 2, a settled pile: 125 grains settled for 3 s (PGS), then from that
 * same state each solver takes the next 40 steps; iterations, the Coulomb
 * natural-map residual of the final forces (the same measure for PGS and
 * APGD) and the force difference between PGS and APGD on the first step.
 * Part 3, memory per grain and per contact (glibc mallinfo2 around the
 * allocation of model, state and workspace).
 *
 *   bench_dda [--full] [--part 1|2|3] [--size N] [--variant V] [--steps S]
 *       --full: 1000 steps for every size and solver below 10,000 grains
 *       (10,000: 100 steps unless --steps); --part: only one part;
 *       --steps: in part 1 every run takes S steps;
 *       --size: in part 1 only that number of grains (10, 100, 1000, 10000);
 *       --variant: in part 1 only that variant (paper, pgs, pgs-one-sided,
 *       apgd; the ratio column then needs the paper variant in the same run)
 */
#include <malloc.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "shdda.h"
#include "shdda/scene.h"
#include "shdda/dda.h"
#include "bench.h"
#include "../lib/dda_internal.h"

static const char *ids[8] = {"20001", "20002", "20013", "20039", "20066", "20072", "20076", "20088"};
static const char *sname[4] = {"cone", "paper", "pgs", "apgd"};

static sh_scene *make_scene(int n, sh_shape **shapes)
{
    sh_status st;
    sh_scene *sc = sh_scene_alloc();
    for (int i = 0; i < 8; i++)
        if (sh_scene_add_shape(sc, shapes[i], NULL, &st)) { fprintf(stderr, "%s\n", st.msg); exit(1); }
    sh_material m;
    memset(&m, 0, sizeof m);
    snprintf(m.name, sizeof m.name, "sand");
    m.density = 2650;
    m.mu = 0.5;
    sh_scene_add_material(sc, &m, NULL, &st);
    int nx = (int)ceil(cbrt((double)n)), ny = nx, nz = (n + nx * ny - 1) / (nx * ny);
    double sp = 2.0;
    double L[3] = {nx * sp, ny * sp, nz * sp + 2}, c[3] = {0, 0, L[2] / 2};
    sh_scene_add_box(sc, c, L, 1, 0, &st);
    unsigned seed = 7;
    double scales[8];
    for (int i = 0; i < 8; i++)
        sh_shape_unit_sphere_scale(shapes[i], &scales[i], &st);
    for (int k = 0; k < n; k++) {
        sh_body b;
        memset(&b, 0, sizeof b);
        b.shape = k % 8;
        sh_pose_identity(&b.pose);
        b.pose.scale = 0.95 * scales[k % 8];
        int ix = k % nx, iy = (k / nx) % ny, iz = k / (nx * ny);
        b.pose.pos[0] = (ix + 0.5) * sp - L[0] / 2;
        b.pose.pos[1] = (iy + 0.5) * sp - L[1] / 2;
        b.pose.pos[2] = iz * sp + 0.97;
        double q[4];
        for (int j = 0; j < 4; j++) {
            seed = seed * 1103515245u + 12345u;
            q[j] = ((seed >> 8) & 0xffff) / 32768.0 - 1.0;
        }
        double qn = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        for (int j = 0; j < 4; j++) b.pose.q[j] = q[j] / qn;
        if (sh_scene_add_body(sc, &b, NULL, &st)) { fprintf(stderr, "%s\n", st.msg); exit(1); }
    }
    sh_run_default(&sc->run);
    sc->run.present = 1;
    sc->run.dt = 1e-3;
    sc->run.n_steps = 1000000;
    sc->run.has_gravity = 1;
    sc->run.gravity[2] = -9.81;
    return sc;
}

typedef struct sim {
    sh_dda_model *m;
    sh_dda_state *s;
    sh_dda_ws *w;
} sim;

static void sim_open1(sim *x, const sh_scene *sc, int solver, int threads, int one_sided)
{
    sh_dda_opts o;
    sh_dda_opts_default(&o);
    o.solver = solver;
    o.one_sided_search = one_sided;
    o.nthreads = threads;
    sh_status st;
    if (sh_dda_model_build(sc, &o, &x->m, &st) || sh_dda_state_init(x->m, sc, &x->s, &st) ||
        !(x->w = sh_dda_ws_alloc(x->m))) {
        fprintf(stderr, "bench_dda: %s\n", st.msg);
        exit(1);
    }
}

static void sim_open(sim *x, const sh_scene *sc, int solver, int threads)
{
    sim_open1(x, sc, solver, threads, 0);
}

static void sim_close(sim *x)
{
    sh_dda_ws_free(x->w);
    sh_dda_state_free(x->s);
    sh_dda_model_free(x->m);
}

/* CPU seconds of the process (both threads): the machine is shared, so
 * wall time alone overstates the cost when other work runs */
static double cpu_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

typedef struct tally {
    long steps, contacts, active, iters, warm_runs, warm_found;
    double el, cpu, ov, res_max, endov;
    int failed;
} tally;

static void run(sim *x, int steps, tally *t)
{
    memset(t, 0, sizeof *t);
    double t0 = bench_now(), c0 = cpu_now();
    for (int k = 0; k < steps; k++) {
        sh_step_stats ss;
        sh_status st;
        int rc = sh_dda_step(x->m, x->s, x->w, &ss, &st);
        if (rc && rc != SH_ENOCONV) {
            fprintf(stderr, "bench_dda: %s\n", st.msg);
            t->failed = 1;
            break;
        }
        t->steps++;
        t->contacts += ss.n_contacts;
        t->active += ss.n_active;
        t->iters += ss.iterations;
        t->warm_runs += ss.warm_runs;
        t->warm_found += ss.warm_found;
        if (ss.max_overlap > t->ov) t->ov = ss.max_overlap;
        sh_dda_solve_info in;
        sh_dda_last_solve(x->w, &in);
        if (in.end_overlap > t->endov) t->endov = in.end_overlap;
    }
    t->el = bench_now() - t0;
    t->cpu = cpu_now() - c0;
}

int main(int argc, char **argv)
{
    int full = 0, only = 0, only_n = 0, steps_set = 0;
    const char *only_v = NULL;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--full")) full = 1;
        else if (!strcmp(argv[i], "--variant") && i + 1 < argc) only_v = argv[++i];
        else if (!strcmp(argv[i], "--part") && i + 1 < argc) only = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--size") && i + 1 < argc) only_n = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--steps") && i + 1 < argc) steps_set = atoi(argv[++i]);
    }
    int threads = 2;
    sh_init();
    sh_shape *shapes[8];
    for (int i = 0; i < 8; i++) {
        char path[256];
        snprintf(path, sizeof path, "samples/vcctl-ottawa-sand/Ottawa-sand-anm-%s.dat", ids[i]);
        sh_anm *a;
        sh_status st;
        if (sh_anm_read(path, 14, &a, &st) || sh_anm_to_shape(a, &shapes[i], &st) ||
            sh_shape_prepare(shapes[i], &st)) {
            fprintf(stderr, "bench_dda: %s\n", st.msg);
            return 1;
        }
        sh_anm_free(a);
    }
    char cpu[256];
    bench_machine(cpu, sizeof cpu);
    double rmin = 1e30;
    {
        sh_scene *sc = make_scene(8, shapes);
        sim x;
        sim_open(&x, sc, SH_SOLVER_PGS, 1);
        for (int i = 0; i < 8; i++) rmin = fmin(rmin, x.m->r_in[i]);
        sim_close(&x);
        sh_scene_free(sc);
    }

    /* ---- part 1: settling in a box ---- */
    if (!only || only == 1) {
    printf("## DDA: real grains settling in a box (N = 15, dt = 1 ms)\n\n");
    printf("machine: %s, %d threads (narrow phase in parallel; the solvers are serial)%s\n\n", cpu, threads,
           full ? "" : "; quick run (bench_dda --full: 1000 steps below 10,000 grains)");
    printf("| grains | solver | steps | time (s) | steps/s | ratio to paper | contacts/step | active/step | µs per contact-step | "
           "solver iterations/step | largest overlap / r_min | largest linearised end overlap / r_min | "
           "warm-seed Newton runs/step | contacts found only by warm seeds |\n"
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    int ns[4] = {10, 100, 1000, 10000};
    for (int t = 0; t < 4; t++) {
        int n = ns[t];
        if (only_n && n != only_n)
            continue;
        sh_scene *sc = make_scene(n, shapes);
        double sps_paper = 0;
        static double t1000 = 0, c1000 = 0;
        /* the default (pgs, seeds from both bodies), and the one-sided
         * contact search: speed against overlap in the same run */
        int solvers[4] = {SH_SOLVER_PAPER, SH_SOLVER_PGS, SH_SOLVER_PGS, SH_SOLVER_APGD};
        int steps_paper = 0;
        for (int si = 0; si < 4; si++) {
            int solver = solvers[si], one_sided = si == 2;
            static const char *vname[4] = {"paper", "pgs", "pgs-one-sided", "apgd"};
            if (only_v && strcmp(only_v, vname[si]))
                continue;
            int steps = n >= 10000 ? 100 : 1000;
            if (!full && n == 1000 && solver != SH_SOLVER_PGS) steps = 300;
            if (steps_set > 0) steps = steps_set;
            sim x;
            sim_open1(&x, sc, solver, threads, one_sided);
            tally ty;
            run(&x, steps, &ty);
            double sps = ty.steps / ty.el;
            if (solver == SH_SOLVER_PAPER) sps_paper = sps, steps_paper = (int)ty.steps;
            char ratio[40] = "1";
            if (solver != SH_SOLVER_PAPER)
            {
                if (ty.steps == steps_paper) snprintf(ratio, sizeof ratio, "%.1f×", sps / sps_paper);
                else snprintf(ratio, sizeof ratio, "— (other steps)");
            }
            if (n == 1000 && solver == SH_SOLVER_PGS && !one_sided) t1000 = ty.el, c1000 = ty.cpu;
            printf("| %d | %s%s | %ld%s | %.2f | %.1f | %s | %.1f | %.1f | %.2f | %.1f | %.2g | %.2g | %.2f | %ld |\n", n, sname[solver],
                   one_sided ? ", one-sided search" : "", ty.steps, ty.failed ? " (failed)" : "", ty.el, sps, ratio, (double)ty.contacts / ty.steps,
                   (double)ty.active / ty.steps,
                   ty.contacts ? ty.el * 1e6 / ty.contacts : 0.0, (double)ty.iters / ty.steps, ty.ov / rmin,
                   ty.endov / rmin, (double)ty.warm_runs / ty.steps, ty.warm_found);
            fflush(stdout);
            sim_close(&x);
        }
        sh_scene_free(sc);
        if (n == 1000)
            printf("| | 1000 grains × 1000 steps, default: %.1f s wall, %.1f s CPU of the 2 threads "
                   "(issue 6: ≤ 60 s wall) | | | | | | | | | | | | |\n",
                   t1000, c1000);
    }
    }

    /* ---- part 2: a settled pile ---- */
    if (!only || only == 2) {
        int n = 125, settle = full ? 5000 : 2500, steps = 20;
        sh_scene *sc = make_scene(n, shapes);
        sim base;
        sim_open(&base, sc, SH_SOLVER_PGS, threads);
        tally ty;
        run(&base, settle, &ty);
        sh_energy e;
        sh_dda_state_energy(base.m, base.s, &e);
        printf("\n## DDA: the same contact problems of a settled pile, three solvers\n\n");
        printf("%d grains dropped and settled for %d steps (PGS; kinetic energy then %.3g J, potential energy "
               "scale %.3g J); from that same state each solver takes %d steps, at a tolerance of 1e-9 "
               "r_min per step (10× the default 1e-10 r_min) and at 1e-6 r_min per step, cap 1000 iterations. PGS iterations are "
               "sweeps, APGD's operator evaluations (each about one sweep), the paper's projection-contraction "
               "iterations (two evaluations each). Coulomb residual: the natural-map residual of the exact "
               "Coulomb law at the final forces (m/s), the same measure for PGS and APGD.\n\n",
               n, settle, e.kinetic, fabs(e.potential), steps);
        printf("| tolerance / r_min | solver | contacts/step | active/step | iterations/step (mean) | ms per step | "
               "steps capped | residual (m/s, mean / max) | largest overlap / r_min |\n"
               "|---|---|---|---|---|---|---|---|---|\n");
        int solvers[3] = {SH_SOLVER_PAPER, SH_SOLVER_PGS, SH_SOLVER_APGD};
        double tols[2] = {1e-9, 1e-6};
        for (int ti = 0; ti < 2; ti++)
            for (int si = 0; si < 3; si++) {
                int solver = solvers[si];
                sim x;
                sh_dda_opts o;
                sh_dda_opts_default(&o);
                o.solver = solver;
                o.nthreads = threads;
                o.tol = tols[ti] * rmin;
                sh_status st;
                if (sh_dda_model_build(sc, &o, &x.m, &st) || sh_dda_state_init(x.m, sc, &x.s, &st) ||
                    !(x.w = sh_dda_ws_alloc(x.m))) {
                    fprintf(stderr, "bench_dda: %s\n", st.msg);
                    return 1;
                }
                sh_dda_state_copy(x.m, x.s, base.s);
                long contacts = 0, active = 0, iters = 0;
                int capped = 0;
                double el = 0, rsum = 0, rmax = 0, ov = 0;
                for (int k = 0; k < steps; k++) {
                    sh_step_stats ss;
                    double t0 = bench_now();
                    int rc = sh_dda_step(x.m, x.s, x.w, &ss, &st);
                    el += bench_now() - t0;
                    if (rc && rc != SH_ENOCONV) {
                        fprintf(stderr, "bench_dda: %s\n", st.msg);
                        break;
                    }
                    sh_dda_solve_info in;
                    sh_dda_last_solve(x.w, &in);
                    contacts += ss.n_contacts;
                    active += ss.n_active;
                    iters += in.iterations;
                    if (in.iterations >= 1000) capped++;
                    double r = solver == SH_SOLVER_PAPER ? in.residual : in.cone_residual;
                    rsum += r;
                    if (r > rmax) rmax = r;
                    if (ss.max_overlap > ov) ov = ss.max_overlap;
                }
                printf("| %.0e | %s | %.1f | %.1f | %.1f | %.2f | %d of %d | %.2g / %.2g%s | %.2g |\n", tols[ti],
                       sname[solver], (double)contacts / steps, (double)active / steps, (double)iters / steps,
                       1e3 * el / steps, capped, steps, rsum / steps, rmax,
                       solver == SH_SOLVER_PAPER ? " (own law, own measure)" : "", ov / rmin);
                fflush(stdout);
                sim_close(&x);
            }
        printf("\nr_min = %.3g m, so 1e-9 r_min per step is %.2g m/s. Forces are not compared: in a "
               "hyperstatic pile of rigid grains they are not unique; the velocities (residual) are.\n",
               rmin, 1e-9 * rmin / 1e-3);
        sim_close(&base);
        sh_scene_free(sc);
    }

    /* ---- part 3: memory ---- */
    if (!only || only == 3) {
        int n = 1000;
        sh_scene *sc = make_scene(n, shapes);
        sh_dda_opts o;
        sh_dda_opts_default(&o);
        o.nthreads = threads;
        sh_status st;
        struct mallinfo2 a0 = mallinfo2();
        sh_dda_model *m;
        sh_dda_state *s;
        if (sh_dda_model_build(sc, &o, &m, &st)) return 1;
        struct mallinfo2 a1 = mallinfo2();
        if (sh_dda_state_init(m, sc, &s, &st)) return 1;
        struct mallinfo2 a2 = mallinfo2();
        sh_dda_ws *w = sh_dda_ws_alloc(m);
        struct mallinfo2 a3 = mallinfo2();
        /* heap in use plus mmap()ed blocks (glibc serves large callocs by
         * mmap, which uordblks alone does not count) */
#define INUSE(x) ((x).uordblks + (x).hblkhd)
        size_t mb = INUSE(a1) - INUSE(a0), sb = INUSE(a2) - INUSE(a1), wb = INUSE(a3) - INUSE(a2);
#undef INUSE
        size_t seed_b = sizeof(sh_pair_warm) + 2 * sizeof(int);
        /* solver arrays per contact of capacity (lib/ccp.c, ccp_ws_alloc): 19 +
         * 27 doubles, and CCP_JAC (38) + 3 for the PGS rows */
        size_t per_contact = sizeof(dda_contact) * (1 + (size_t)threads) + sizeof(dda_cache) + seed_b + 87 * sizeof(double);
        printf("\n## DDA memory (%d grains, 8 shapes, capacity %d contacts = 64 per grain, %d threads)\n\n", n,
               m->max_contacts, threads);
        printf("| part | bytes (measured, mallinfo2) | per grain |\n|---|---|---|\n");
        printf("| model (incl. 8 shapes and their contact data) | %zu | %.0f |\n", mb, (double)mb / n);
        printf("| state (poses, velocities, warm-start force cache, warm seeds) | %zu | %.0f |\n", sb, (double)sb / n);
        printf("| workspace (contact buffers, solver, narrow phase) | %zu | %.0f |\n", wb, (double)wb / n);
        printf("\nPer contact of capacity: %zu B (contact record %zu B × (1 + %d thread buffers), warm-start "
               "cache %zu B and narrow-phase warm seed %zu B in the state, solver arrays 87 doubles: 46 for the paper and APGD solvers, 41 for the PGS rows); the "
               "contact capacity accounts for %.0f %% of state + workspace.\n",
               per_contact, sizeof(dda_contact), threads, sizeof(dda_cache), seed_b,
               100.0 * per_contact * m->max_contacts / (double)(wb + sb));
        sh_dda_ws_free(w);
        sh_dda_state_free(s);
        sh_dda_model_free(m);
        sh_scene_free(sc);
    }
    for (int i = 0; i < 8; i++) sh_shape_free(shapes[i]);
    return 0;
}
