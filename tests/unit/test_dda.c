/* DDA validation with analytic answers: free flight and torque-free
 * rotation, free fall (Newmark's error), head-on collision (momentum,
 * energy), a grain dropped on a plane coming to rest and staying there,
 * sliding and sticking on an incline, determinism across thread counts and
 * bit-identical restarts from a checkpoint. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "shdda.h"
#include "shdda/scene.h"
#include "shdda/dda.h"
#include "check.h"

/* A real grain (Ottawa 20076, near-equant) at a low degree, for speed. */
static sh_shape *grain(int Nr)
{
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_status st;
    if (sh_anm_read(SAMPLE_OTTAWA("20076"), Nr, &a, &st) || sh_anm_to_shape(a, &s, &st) ||
        sh_shape_prepare(s, &st)) {
        fprintf(stderr, "grain: %s\n", st.msg);
        exit(2);
    }
    sh_anm_free(a);
    return s;
}

/* scene with one shape scaled so that its farthest point is at 1 m */
static sh_scene *scene_new(const sh_shape *s, double mu, double *scale)
{
    sh_status st;
    sh_scene *sc = sh_scene_alloc();
    int si, mi;
    if (sh_scene_add_shape(sc, s, &si, &st)) { fprintf(stderr, "%s\n", st.msg); exit(2); }
    sh_material m;
    memset(&m, 0, sizeof m);
    snprintf(m.name, sizeof m.name, "sand");
    m.density = 2650;
    m.mu = mu;
    if (sh_scene_add_material(sc, &m, &mi, &st)) { fprintf(stderr, "%s\n", st.msg); exit(2); }
    sh_shape_unit_sphere_scale(s, scale, &st);
    sh_run_default(&sc->run);
    sc->run.present = 1;
    sc->run.dt = 1e-3;
    sc->run.n_steps = 1000;
    return sc;
}

static int add_body(sh_scene *sc, double scale, const double pos[3], const double vel[3],
                    const double om[3], const double q[4])
{
    sh_body b;
    memset(&b, 0, sizeof b);
    b.shape = 0;
    b.material = 0;
    b.motion = SH_MOTION_FREE;
    sh_pose_identity(&b.pose);
    b.pose.scale = scale;
    memcpy(b.pose.pos, pos, 3 * sizeof(double));
    if (q) memcpy(b.pose.q, q, 4 * sizeof(double));
    if (vel) memcpy(b.vel, vel, 3 * sizeof(double));
    if (om) memcpy(b.omega, om, 3 * sizeof(double));
    int idx;
    sh_status st;
    if (sh_scene_add_body(sc, &b, &idx, &st)) { fprintf(stderr, "%s\n", st.msg); exit(2); }
    return idx;
}

typedef struct run {
    sh_dda_model *m;
    sh_dda_state *s;
    sh_dda_ws *w;
} run;

static int run_open(run *r, const sh_scene *sc, const sh_dda_opts *o)
{
    sh_status st;
    memset(r, 0, sizeof *r);
    if (sh_dda_model_build(sc, o, &r->m, &st) || sh_dda_state_init(r->m, sc, &r->s, &st) ||
        !(r->w = sh_dda_ws_alloc(r->m))) {
        fprintf(stderr, "run_open: %s\n", st.msg);
        return -1;
    }
    return 0;
}
static void run_close(run *r)
{
    sh_dda_ws_free(r->w);
    sh_dda_state_free(r->s);
    sh_dda_model_free(r->m);
}
static int run_steps(run *r, long n, double *max_ov)
{
    sh_status st;
    sh_step_stats ss;
    for (long k = 0; k < n; k++) {
        int rc = sh_dda_step(r->m, r->s, r->w, &ss, &st);
        if (max_ov && ss.max_overlap > *max_ov) *max_ov = ss.max_overlap;
        if (rc) {
            fprintf(stderr, "step: %s\n", st.msg);
            return rc;
        }
    }
    return 0;
}

static void world_L(const run *r, const sh_shape *s, double scale, double rho, int i, double L[3])
{
    double R[9], I[9], T[9];
    sh_quat_to_mat(sh_dda_state_quat(r->s) + 4 * i, R);
    double f = rho * pow(scale, 5);
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            T[3 * a + b] = 0;
            for (int c = 0; c < 3; c++) T[3 * a + b] += R[3 * a + c] * f * s->mass.inertia[3 * c + b];
        }
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) {
            I[3 * a + b] = 0;
            for (int c = 0; c < 3; c++) I[3 * a + b] += T[3 * a + c] * R[3 * b + c];
        }
    const double *om = sh_dda_state_omega(r->s) + 3 * i;
    for (int a = 0; a < 3; a++) L[a] = I[3 * a] * om[0] + I[3 * a + 1] * om[1] + I[3 * a + 2] * om[2];
}

static sh_shape *G;   /* the test grain */

static void test_free_flight_and_rotation(void)
{
    double scale;
    sh_scene *sc = scene_new(G, 0.0, &scale);
    double x0[3] = {0.1, -0.2, 0.3}, v[3] = {1.0, 0.5, -0.25}, om[3] = {0.3, 2.0, 1.0};
    add_body(sc, scale, x0, v, om, NULL);
    run r;
    if (run_open(&r, sc, NULL)) { CHECK(0, "open"); return; }
    double L0[3], L1[3];
    world_L(&r, G, scale, 2650, 0, L0);
    sh_energy e0, e1;
    sh_dda_state_energy(r.m, r.s, &e0);
    CHECK(run_steps(&r, 1000, NULL) == 0, "steps failed");
    world_L(&r, G, scale, 2650, 0, L1);
    sh_dda_state_energy(r.m, r.s, &e1);
    double t = sh_dda_state_time(r.s), ex = 0, eL = 0;
    for (int k = 0; k < 3; k++) {
        ex = fmax(ex, fabs(sh_dda_state_pos(r.s)[k] - (x0[k] + v[k] * t)));
        eL = fmax(eL, fabs(L1[k] - L0[k]));
    }
    double Ln = sqrt(L0[0] * L0[0] + L0[1] * L0[1] + L0[2] * L0[2]);
    /* free flight is exact for Newmark: only rounding of 1000 additions */
    CHECK(ex <= 1e-12, "free flight position error %.3g m", ex);
    /* angular momentum is carried exactly through the rotated inertia:
     * rounding of 1000 rotations, ~1000 eps relative */
    CHECK(eL <= 1e-12 * Ln, "angular momentum drift %.3g (|L| %.3g)", eL, Ln);
    double dE = fabs(e1.kinetic - e0.kinetic) / e0.kinetic;
    fprintf(stderr, "# free flight: pos err %.2g m, |dL|/|L| %.2g, |dE|/E %.2g over 1 s\n", ex, eL / Ln, dE);
    /* rotational energy of an asymmetric body: the default's midpoint
     * rotation is second order and time-symmetric, its energy error
     * oscillates at O((|omega| dt)^2) = O(5e-6) without drift (measured
     * 1.5e-10); the former first-order update drifted 4.3e-5 per second,
     * which this bar rejects */
    CHECK(dE <= 1e-6, "kinetic energy drift %.3g", dE);
    run_close(&r);
    sh_scene_free(sc);
}

/* largest |E - E0| / E0 of a torque-free spinning grain over t_end */
static double spin_energy_error(int solver, double dt, double t_end)
{
    double scale;
    sh_scene *sc = scene_new(G, 0.0, &scale);
    double x0[3] = {0, 0, 0}, om[3] = {3.0, 20.0, 10.0};
    add_body(sc, scale, x0, NULL, om, NULL);
    sh_dda_opts o;
    sh_dda_opts_default(&o);
    o.solver = solver;
    o.dt = dt;
    run r;
    if (run_open(&r, sc, &o)) { CHECK(0, "open"); sh_scene_free(sc); return NAN; }
    sh_energy e0, e;
    sh_dda_state_energy(r.m, r.s, &e0);
    double worst = 0;
    long n = lround(t_end / dt);
    for (long k = 0; k < n; k++) {
        if (run_steps(&r, 1, NULL)) { CHECK(0, "step"); break; }
        sh_dda_state_energy(r.m, r.s, &e);
        worst = fmax(worst, fabs(e.kinetic - e0.kinetic) / e0.kinetic);
    }
    run_close(&r);
    sh_scene_free(sc);
    return worst;
}

/* Order of the rotation update (issue item: energy-consistent rotation):
 * halving dt divides the default's energy error by ~4 (second order); the
 * paper mode keeps the paper's update (Eq. 16/18 with the start-of-step
 * inertia), whose energy drifts at first order (ratio ~2). Spin 22 rad/s so
 * that the errors are well above rounding over 0.25 s. */
static void test_rotation_order(void)
{
    double a1 = spin_energy_error(SH_SOLVER_CONE, 2e-3, 0.25), a2 = spin_energy_error(SH_SOLVER_CONE, 1e-3, 0.25);
    double p1 = spin_energy_error(SH_SOLVER_PAPER, 2e-3, 0.25), p2 = spin_energy_error(SH_SOLVER_PAPER, 1e-3, 0.25);
    fprintf(stderr, "# spin 22 rad/s, 0.25 s: energy error default %.2g -> %.2g (ratio %.2f), paper %.2g -> %.2g "
            "(ratio %.2f) for dt 2 -> 1 ms\n", a1, a2, a1 / a2, p1, p2, p1 / p2);
    /* second order: ratio 4 (3 allows for the oscillating error's phase);
     * first order: 2 (1.5..2.8) */
    CHECK(a1 / a2 >= 3.0, "default rotation is not second order (ratio %.3g)", a1 / a2);
    CHECK(p1 / p2 >= 1.5 && p1 / p2 <= 2.8, "paper rotation update changed (ratio %.3g)", p1 / p2);
    CHECK(a2 < 0.1 * p2, "default energy error %.3g not below the paper's %.3g", a2, p2);
}

static void test_free_fall(void)
{
    double scale;
    sh_scene *sc = scene_new(G, 0.0, &scale);
    sc->run.has_gravity = 1;
    sc->run.gravity[0] = 0; sc->run.gravity[1] = 0; sc->run.gravity[2] = -9.81;
    double x0[3] = {0, 0, 10}, v[3] = {1.0, 0.0, 2.0};
    add_body(sc, scale, x0, v, NULL, NULL);
    run r;
    if (run_open(&r, sc, NULL)) { CHECK(0, "open"); return; }
    CHECK(run_steps(&r, 1000, NULL) == 0, "steps failed");
    double t = sh_dda_state_time(r.s);
    double z = x0[2] + v[2] * t - 0.5 * 9.81 * t * t, vz = v[2] - 9.81 * t;
    double ez = fabs(sh_dda_state_pos(r.s)[2] - z), ev = fabs(sh_dda_state_vel(r.s)[2] - vz);
    /* Newmark with gamma = 1, beta = 1/2 integrates constant acceleration
     * exactly (positions x_n = x0 + v0 t + g t^2/2 at every step): the known
     * error is zero, so only rounding remains */
    CHECK(ez <= 1e-11 && ev <= 1e-11, "free fall: z err %.3g m, vz err %.3g m/s", ez, ev);
    fprintf(stderr, "# free fall after 1 s: z err %.2g m, v err %.2g m/s\n", ez, ev);
    run_close(&r);
    sh_scene_free(sc);
}

static void test_head_on_collision(void)
{
    double scale;
    sh_scene *sc = scene_new(G, 0.0, &scale);
    double xa[3] = {-1.3, 0.05, 0.0}, xb[3] = {1.3, -0.05, 0.02}, va[3] = {1, 0, 0}, vb[3] = {-1, 0, 0};
    double qb[4] = {0.8, 0.2, 0.4, 0.4};
    double nq = sqrt(0.64 + 0.04 + 0.16 + 0.16);
    for (int k = 0; k < 4; k++) qb[k] /= nq;
    add_body(sc, scale, xa, va, NULL, NULL);
    add_body(sc, scale, xb, vb, NULL, qb);
    run r;
    if (run_open(&r, sc, NULL)) { CHECK(0, "open"); return; }
    double mass = 2650 * pow(scale, 3) * G->mass.volume;
    double p0[3] = {0, 0, 0};
    sh_energy e;
    sh_dda_state_energy(r.m, r.s, &e);
    double E0 = e.kinetic, Eprev = e.kinetic, maxp = 0, gain = 0, step_gain = 0, max_ov = 0;
    int touched = 0;
    sh_status st;
    for (int k = 0; k < 1500; k++) {
        sh_step_stats ss;
        if (sh_dda_step(r.m, r.s, r.w, &ss, &st)) { CHECK(0, "step: %s", st.msg); break; }
        if (ss.n_active) touched = 1;
        if (ss.max_overlap > max_ov) max_ov = ss.max_overlap;
        const double *vv = sh_dda_state_vel(r.s);
        for (int c = 0; c < 3; c++) maxp = fmax(maxp, fabs(mass * (vv[c] + vv[3 + c]) - p0[c]));
        sh_dda_state_energy(r.m, r.s, &e);
        gain = fmax(gain, e.kinetic - E0);
        step_gain = fmax(step_gain, e.kinetic - Eprev);
        Eprev = e.kinetic;
    }
    double pref = mass * 1.0;
    CHECK(touched, "the grains never touched");
    /* equal and opposite contact forces: momentum conserved to rounding */
    CHECK(maxp <= 1e-12 * pref, "momentum error %.3g (ref %.3g)", maxp, pref);
    /* the collision is plastic and gamma = 1 Newmark dissipates: the energy
     * never exceeds the initial energy (rounding).  Between steps of free
     * spinning the rotational energy of the asymmetric grains fluctuates at
     * the 1e-9 relative level (angular momentum is conserved exactly,
     * energy to first order in dt), reported below. */
    CHECK(gain <= 1e-12 * E0, "kinetic energy exceeded the initial energy by %.3g J", gain);
    /* overlap bar of issue 6: <= 1e-3 of the grain radius (1 m here) */
    CHECK(max_ov <= 1e-3, "largest overlap %.3g m", max_ov);
    fprintf(stderr, "# head-on: momentum err %.2g rel, energy %.4g -> %.4g J, largest one-step rise %.2g J "
            "(%.1g rel), max overlap %.2g m\n", maxp / pref, E0, e.kinetic, step_gain, step_gain / E0, max_ov);
    run_close(&r);
    sh_scene_free(sc);
}

/* Settle a grain on the plane z = 0 with gravity along g_dir. */
static void settle(run *r, sh_scene **scp, double mu, long steps, double *max_ov)
{
    double scale;
    sh_scene *sc = scene_new(G, mu, &scale);
    sc->run.has_gravity = 1;
    sc->run.gravity[2] = -9.81;
    double p[3] = {0, 0, 0}, n[3] = {0, 0, 1};
    sh_status st;
    sh_scene_add_plane(sc, p, n, 0, &st);
    /* lowest point 1 mm above the plane */
    double x0[3] = {0, 0, scale * (G->mass.centroid[2] - G->mass.bbox[4]) + 1e-3};
    add_body(sc, scale, x0, NULL, NULL, NULL);
    *scp = sc;
    if (run_open(r, sc, NULL)) { CHECK(0, "open"); return; }
    CHECK(run_steps(r, steps, max_ov) == 0, "settling failed");
}

static void test_rest_on_plane(void)
{
    run r;
    sh_scene *sc;
    double max_ov = 0;
    settle(&r, &sc, 0.5, 8000, &max_ov);
    double x1[3], E1, E;
    memcpy(x1, sh_dda_state_pos(r.s), sizeof x1);
    sh_energy e;
    sh_dda_state_energy(r.m, r.s, &e);
    E1 = e.kinetic + e.potential;
    double Emax = E1, drift = 0;
    long N = 100000; /* the 10^5 steps */
    for (long k = 0; k < N; k += 1000) {
        CHECK(run_steps(&r, 1000, &max_ov) == 0, "resting failed");
        sh_dda_state_energy(r.m, r.s, &e);
        E = e.kinetic + e.potential;
        if (E > Emax) Emax = E;
        for (int c = 0; c < 3; c++) drift = fmax(drift, fabs(sh_dda_state_pos(r.s)[c] - x1[c]));
    }
    double v = sqrt(pow(sh_dda_state_vel(r.s)[0], 2) + pow(sh_dda_state_vel(r.s)[1], 2) +
                    pow(sh_dda_state_vel(r.s)[2], 2));
    /* at rest: no creep (drift <= 1e-9 m, the bar), no jitter
     * (speed <= 1e-9 m/s), no energy gain beyond rounding of E ~ m g z */
    CHECK(drift <= 1e-9, "resting grain drifted %.3g m in %ld steps", drift, N);
    CHECK(v <= 1e-9, "resting grain speed %.3g m/s", v);
    CHECK(Emax - E1 <= 1e-9 * fabs(E1), "energy gain %.3g J", Emax - E1);
    CHECK(max_ov <= 1e-3, "largest overlap %.3g m", max_ov);
    fprintf(stderr, "# rest: drift %.2g m over %ld steps, speed %.2g m/s, max overlap %.2g m\n", drift, N,
            v, max_ov);
    run_close(&r);
    sh_scene_free(sc);
}

/* Tilted gravity = inclined plane at alpha. */
/* settle, tilt gravity by alpha, run 200 steps, then n more: acceleration
 * over the n steps, drift over all 200 + n */
static void incline(double mu, double alpha, int n, double *acc, double *drift, double *max_ov)
{
    run r;
    sh_scene *sc;
    settle(&r, &sc, mu, 8000, max_ov);
    sh_scene *sc2 = sc;
    sc2->run.gravity[0] = 9.81 * sin(alpha);
    sc2->run.gravity[2] = -9.81 * cos(alpha);
    /* continue the settled state under the tilted gravity */
    sh_dda_model *m2;
    sh_status st;
    if (sh_dda_model_build(sc2, NULL, &m2, &st)) { CHECK(0, "%s", st.msg); return; }
    run r2 = {m2, r.s, r.w};
    double x0 = sh_dda_state_pos(r.s)[0];
    run_steps(&r2, 200, max_ov); /* let the sliding start */
    double v1 = sh_dda_state_vel(r.s)[0], t1 = sh_dda_state_time(r.s);
    double xa = sh_dda_state_pos(r.s)[0];
    run_steps(&r2, n, max_ov);
    double v2 = sh_dda_state_vel(r.s)[0], t2 = sh_dda_state_time(r.s);
    *acc = (v2 - v1) / (t2 - t1);
    *drift = fabs(sh_dda_state_pos(r.s)[0] - x0);
    (void)xa;
    sh_dda_model_free(m2);
    r.m = r.m;
    run_close(&r);
    sh_scene_free(sc);
}

static void test_incline_slide_and_stick(void)
{
    double alpha = 10 * M_PI / 180, acc, drift, ov = 0;
    /* 10 degrees: the settled grain's support triangle keeps it from
     * tipping (at 20 degrees this grain topples over) */
    incline(0.1, alpha, 1000, &acc, &drift, &ov);
    double want = 9.81 * (sin(alpha) - 0.1 * cos(alpha));
    /* the bar: a = g (sin a - mu cos a) within 1 % */
    CHECK(fabs(acc - want) <= 0.01 * want, "sliding acceleration %.6g vs %.6g", acc, want);
    fprintf(stderr, "# incline 10 deg, mu 0.1: a = %.6g m/s^2 (analytic %.6g, rel err %.2g)\n", acc, want,
            fabs(acc - want) / want);
    incline(0.3, alpha, 9800, &acc, &drift, &ov);
    /* mu = 0.3 > tan(10 deg) = 0.176: sticks; the bar is 1e-9 m drift
     * over 10^4 steps (200 + 9800 after the tilt) */
    CHECK(drift <= 1e-9, "sticking grain drifted %.3g m", drift);
    CHECK(ov <= 1e-3, "largest overlap %.3g m", ov);
    fprintf(stderr, "# incline 10 deg, mu 0.3: drift %.2g m over 10^4 steps (10 s)\n", drift);
}

static void two_grain_scene(sh_scene **scp)
{
    double scale;
    sh_scene *sc = scene_new(G, 0.3, &scale);
    double xa[3] = {-1.2, 0.1, 0.0}, xb[3] = {1.2, -0.1, 0.05}, va[3] = {2, 0, 0}, vb[3] = {-2, 0.1, 0};
    double om[3] = {0, 0, 3};
    add_body(sc, scale, xa, va, om, NULL);
    add_body(sc, scale, xb, vb, NULL, NULL);
    *scp = sc;
}

static void test_threads_identical(void)
{
    sh_scene *sc;
    two_grain_scene(&sc);
    run r1, r2;
    sh_dda_opts o;
    sh_dda_opts_default(&o);
    o.nthreads = 1;
    run_open(&r1, sc, &o);
    o.nthreads = 2;
    run_open(&r2, sc, &o);
    run_steps(&r1, 800, NULL);
    run_steps(&r2, 800, NULL);
    CHECK(memcmp(sh_dda_state_pos(r1.s), sh_dda_state_pos(r2.s), 6 * sizeof(double)) == 0 &&
              memcmp(sh_dda_state_quat(r1.s), sh_dda_state_quat(r2.s), 8 * sizeof(double)) == 0,
          "1 and 2 threads differ");
    run_close(&r1);
    run_close(&r2);
    sh_scene_free(sc);
}

static void test_restart_bit_identical(void)
{
    sh_scene *sc;
    two_grain_scene(&sc);
    run a, b;
    run_open(&a, sc, NULL);
    run_steps(&a, 900, NULL);
    char path[] = "/tmp/shdda-ckpt-XXXXXX";
    int fd = mkstemp(path);
    close(fd);
    run_open(&b, sc, NULL);
    run_steps(&b, 450, NULL);
    sh_status st;
    CHECK(sh_dda_checkpoint_write(path, b.m, b.s, &st) == SH_OK, "write: %s", st.msg);
    run_close(&b);
    run_open(&b, sc, NULL);
    CHECK(sh_dda_checkpoint_read(path, b.m, b.s, &st) == SH_OK, "read: %s", st.msg);
    run_steps(&b, 450, NULL);
    CHECK(sh_dda_state_step(a.s) == sh_dda_state_step(b.s), "steps differ");
    CHECK(memcmp(sh_dda_state_pos(a.s), sh_dda_state_pos(b.s), 6 * sizeof(double)) == 0 &&
              memcmp(sh_dda_state_vel(a.s), sh_dda_state_vel(b.s), 6 * sizeof(double)) == 0 &&
              memcmp(sh_dda_state_quat(a.s), sh_dda_state_quat(b.s), 8 * sizeof(double)) == 0,
          "restart differs from the straight run");
    remove(path);
    run_close(&a);
    run_close(&b);
    sh_scene_free(sc);
}

static void test_dt_too_large(void)
{
    double scale;
    sh_scene *sc = scene_new(G, 0.0, &scale);
    double x0[3] = {0, 0, 0}, v[3] = {2000, 0, 0};
    add_body(sc, scale, x0, v, NULL, NULL);
    run r;
    run_open(&r, sc, NULL);
    sh_status st;
    sh_step_stats ss;
    int rc = sh_dda_step(r.m, r.s, r.w, &ss, &st);
    CHECK(rc == SH_EINVAL && strstr(st.msg, "too large"), "dt too large not detected: %d %s", rc, st.msg);
    CHECK(sh_dda_state_step(r.s) == 0, "state advanced after a refused step");
    run_close(&r);
    sh_scene_free(sc);
}

int main(void)
{
    G = grain(6);
    RUN(test_free_flight_and_rotation);
    RUN(test_rotation_order);
    RUN(test_free_fall);
    RUN(test_head_on_collision);
    RUN(test_rest_on_plane);
    RUN(test_incline_slide_and_stick);
    RUN(test_threads_identical);
    RUN(test_restart_bit_identical);
    RUN(test_dt_too_large);
    sh_shape_free(G);
    CHECK_EXIT();
}
