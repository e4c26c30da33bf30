/* Benchmark: DDA steps per second and microseconds per contact for real
 * grains (the 8 shipped Ottawa grains, xyz degree 15, scaled to the unit
 * sphere) settling under gravity in a box, default and paper solvers in the
 * same run.  Grains start on a lattice (spacing 2 m, grains of radius 0.95 m: no overlap; the lowest layer 2 cm above the floor) and fall;
 * the first STEPS steps are timed.
 *
 *   bench_dda [N1,N2,...] [STEPS] [THREADS]     (default 10,100,1000 1000 2)
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "shdda.h"
#include "shdda/scene.h"
#include "shdda/dda.h"
#include "bench.h"

static const char *ids[8] = {"20001", "20002", "20013", "20039", "20066", "20072", "20076", "20088"};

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

int main(int argc, char **argv)
{
    int ns[8] = {10, 100, 1000}, nn = 3;
    if (argc > 1) {
        nn = 0;
        for (char *p = strtok(argv[1], ","); p && nn < 8; p = strtok(NULL, ","))
            ns[nn++] = atoi(p);
    }
    int steps = argc > 2 ? atoi(argv[2]) : 1000;
    int threads = argc > 3 ? atoi(argv[3]) : 2;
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
    printf("## DDA: real grains settling in a box (N = 15, dt = 1 ms, first %d steps)\n\n", steps);
    printf("machine: %s, %d threads for the narrow phase\n\n", cpu, threads);
    printf("| grains | solver | steps/s | ratio to paper | contacts/step (mean) | µs per contact-step | "
           "solver iterations/step | largest overlap (m) |\n|---|---|---|---|---|---|---|---|\n");
    for (int t = 0; t < nn; t++) {
        int n = ns[t];
        sh_scene *sc = make_scene(n, shapes);
        double sps[2] = {0, 0};
        for (int solver = 1; solver >= 0; solver--) {
            if (solver == 1 && n > 100) continue; /* the paper's PC is too slow beyond */
            sh_dda_opts o;
            sh_dda_opts_default(&o);
            o.solver = solver;
            o.nthreads = threads;
            sh_dda_model *m;
            sh_dda_state *s;
            sh_status st;
            if (sh_dda_model_build(sc, &o, &m, &st) || sh_dda_state_init(m, sc, &s, &st)) {
                fprintf(stderr, "bench_dda: %s\n", st.msg);
                return 1;
            }
            sh_dda_ws *w = sh_dda_ws_alloc(m);
            long contacts = 0, iters = 0;
            double ov = 0;
            double t0 = bench_now();
            for (int k = 0; k < steps; k++) {
                sh_step_stats ss;
                int rc = sh_dda_step(m, s, w, &ss, &st);
                if (rc && rc != SH_ENOCONV) {
                    fprintf(stderr, "bench_dda: %s\n", st.msg);
                    break;
                }
                contacts += ss.n_contacts;
                iters += ss.iterations;
                if (ss.max_overlap > ov) ov = ss.max_overlap;
            }
            double el = bench_now() - t0;
            sps[solver] = steps / el;
            char ratio[32] = "—";
            if (solver == 0 && sps[1] > 0)
                snprintf(ratio, sizeof ratio, "%.1f× faster", sps[0] / sps[1]);
            else if (solver == 1)
                snprintf(ratio, sizeof ratio, "1");
            printf("| %d | %s | %.1f | %s | %.1f | %.2f | %.1f | %.2g |\n", n, solver ? "paper" : "cone", steps / el,
                   ratio, (double)contacts / steps, contacts ? el * 1e6 / contacts : 0.0,
                   (double)iters / steps, ov);
            fflush(stdout);
            sh_dda_ws_free(w);
            sh_dda_state_free(s);
            sh_dda_model_free(m);
        }
        sh_scene_free(sc);
    }
    printf("\nMemory: model %zu B per body plus shapes; state %zu B per body; %zu B per contact "
           "(contact list and warm-start cache).\n\n",
           (size_t)(28 * sizeof(double) + 3 * sizeof(int)), (size_t)(19 * sizeof(double)),
           (size_t)(40 * sizeof(double) + 8 * sizeof(int)));
    for (int i = 0; i < 8; i++) sh_shape_free(shapes[i]);
    return 0;
}
