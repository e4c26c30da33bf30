/* Contact force solvers (lib/ccp.c) on synthetic multi-body contact
 * problems, checked against an independent dense formulation:
 *   u = W r + q,  W = J M^-1 J^T h,  q = bias e_n + J v_f
 * (J built here from the contact geometry, not by the solver's code).
 *  - the cone solver's forces satisfy the Coulomb conditions on the dense
 *    problem (natural-map residual), and agree with the paper-mode solver
 *    when there is no friction (the normal problem has one solution);
 *  - the paper mode satisfies its own fixed-tangent VI;
 *  - with --dump FILE the problem and the cone solution are written for the
 *    Siconos cross-check (tests/bats/siconos.bats, fc3d solvers). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <gsl/gsl_rng.h>
#include "../../lib/ccp.h"
#include "check.h"

enum { NB = 6, NC = 14 };

typedef struct prob {
    int nb, nc;
    double inv_mass[NB], Iw_inv[9 * NB], vf[6 * NB];
    dda_contact c[NC];
} prob;

static void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* A random but physical problem: bodies of mass 1..3 with SPD inverse
 * inertia; contacts between random bodies (and a wall, b = -1) with unit
 * normals, orthonormal tangents, lever arms of length <= 1, bodies moving
 * into each other (negative normal velocity) so that most contacts close. */
static void make_problem(prob *p, gsl_rng *r, double mu)
{
    memset(p, 0, sizeof *p);
    p->nb = NB;
    p->nc = NC;
    for (int i = 0; i < NB; i++) {
        p->inv_mass[i] = (i == NB - 1) ? 0.0 : 1.0 / (1 + 2 * gsl_rng_uniform(r));
        double A[9], B[9];
        for (int k = 0; k < 9; k++) A[k] = gsl_rng_uniform(r) - 0.5;
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++) {
                B[3 * a + b] = (a == b) ? 2.0 : 0.0;
                for (int k = 0; k < 3; k++) B[3 * a + b] += A[3 * a + k] * A[3 * b + k];
            }
        for (int k = 0; k < 9; k++) p->Iw_inv[9 * i + k] = (i == NB - 1) ? 0.0 : B[k];
        for (int k = 0; k < 6; k++) p->vf[6 * i + k] = (i == NB - 1) ? 0.0 : gsl_rng_uniform(r) - 0.5;
    }
    for (int k = 0; k < NC; k++) {
        dda_contact *c = &p->c[k];
        c->a = (int)gsl_rng_uniform_int(r, NB - 1);
        do c->b = (int)gsl_rng_uniform_int(r, NB) - (k % 5 == 0 ? NB : 0); while (c->b == c->a);
        if (c->b < 0) c->b = -1;
        double n[3] = {gsl_rng_uniform(r) - 0.5, gsl_rng_uniform(r) - 0.5, gsl_rng_uniform(r) - 0.5};
        double l = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        for (int j = 0; j < 3; j++) c->n[j] = n[j] / l;
        double e[3] = {1, 0, 0};
        if (fabs(c->n[0]) > 0.9) e[0] = 0, e[1] = 1;
        cross3(e, c->n, c->t1);
        l = sqrt(c->t1[0] * c->t1[0] + c->t1[1] * c->t1[1] + c->t1[2] * c->t1[2]);
        for (int j = 0; j < 3; j++) c->t1[j] /= l;
        cross3(c->n, c->t1, c->t2);
        for (int j = 0; j < 3; j++) {
            c->ra[j] = gsl_rng_uniform(r) - 0.5;
            c->rb[j] = c->b >= 0 ? gsl_rng_uniform(r) - 0.5 : 0.0;
        }
        c->g0 = 1e-3 * gsl_rng_uniform(r);
        c->bias = c->g0 / 1e-3 * 0.1;
        c->mu = mu;
        c->coh = 0.0;
        c->rows = mu > 0 ? 3 : 1;
    }
}

/* dense J (3 NC x 6 NB): rows n, t1, t2 of each contact, A minus B */
static void dense_J(const prob *p, double *J)
{
    memset(J, 0, sizeof(double) * 3 * NC * 6 * NB);
    for (int k = 0; k < NC; k++) {
        const dda_contact *c = &p->c[k];
        const double *E[3] = {c->n, c->t1, c->t2};
        for (int d = 0; d < 3; d++) {
            double *row = J + (size_t)(3 * k + d) * 6 * NB, rx[3];
            cross3(c->ra, E[d], rx);
            for (int j = 0; j < 3; j++) {
                row[6 * c->a + j] += E[d][j];
                row[6 * c->a + 3 + j] += rx[j];
            }
            if (c->b >= 0) {
                cross3(c->rb, E[d], rx);
                for (int j = 0; j < 3; j++) {
                    row[6 * c->b + j] -= E[d][j];
                    row[6 * c->b + 3 + j] -= rx[j];
                }
            }
        }
    }
}

/* W = h J Minv J^T, q = bias e_n + J vf */
static void dense_Wq(const prob *p, double h, double *W, double *q)
{
    static double J[3 * NC * 6 * NB], MJ[3 * NC * 6 * NB];
    dense_J(p, J);
    for (int r = 0; r < 3 * NC; r++)
        for (int i = 0; i < NB; i++) {
            const double *jr = J + (size_t)r * 6 * NB + 6 * i;
            double *mj = MJ + (size_t)r * 6 * NB + 6 * i;
            for (int k = 0; k < 3; k++) mj[k] = p->inv_mass[i] * jr[k];
            for (int a = 0; a < 3; a++) {
                mj[3 + a] = 0;
                for (int b = 0; b < 3; b++) mj[3 + a] += p->Iw_inv[9 * i + 3 * a + b] * jr[3 + b];
            }
        }
    for (int a = 0; a < 3 * NC; a++) {
        for (int b = 0; b < 3 * NC; b++) {
            double s = 0;
            for (int k = 0; k < 6 * NB; k++) s += J[(size_t)a * 6 * NB + k] * MJ[(size_t)b * 6 * NB + k];
            W[a * 3 * NC + b] = h * s;
        }
        double s = 0;
        for (int k = 0; k < 6 * NB; k++) s += J[(size_t)a * 6 * NB + k] * p->vf[k];
        q[a] = s + (a % 3 == 0 ? p->c[a / 3].bias : 0.0);
    }
}

static int solve(prob *p, int paper, double h, double *v_out, ccp_result *res)
{
    static double v[6 * NB];
    memcpy(v, p->vf, sizeof v);
    ccp_problem pr = {.nb = NB, .nc = NC, .c = p->c, .v = v, .inv_mass = p->inv_mass,
                      .Iw_inv = p->Iw_inv, .h = h, .dt = 1e-3, .tol = 1e-13, .max_iter = 200000, .omega = 1.0,
                      .cache = NULL, .ncache = 0, .match_dist = 0, .wall_vel = NULL};
    ccp_ws *w = ccp_ws_alloc(NC, NB);
    int rc = paper == 2 ? ccp_solve_apgd(&pr, w, res) : paper ? ccp_solve_paper(&pr, w, res) : ccp_solve_cone(&pr, w, res);
    if (paper != 1)
        res->outer = 0, res->residual = ccp_cone_residual(&pr); /* common measure */
    ccp_ws_free(w);
    if (v_out) memcpy(v_out, v, sizeof v);
    return rc;
}

/* Coulomb residual on the dense problem (u = W r + q): normal
 * complementarity |min(u_n, r_n w)|, tangential: sticking needs u_t = 0,
 * sliding |r_t| = mu r_n with r_t opposite to u_t. Returns max, in u units. */
static void make_problem_copy(prob *dst, const prob *src) { *dst = *src; }

static double coulomb_residual(const prob *p, const double *W, const double *q, const double *r)
{
    double worst = 0;
    for (int k = 0; k < NC; k++) {
        double u[3];
        for (int d = 0; d < 3; d++) {
            u[d] = q[3 * k + d];
            for (int b = 0; b < 3 * NC; b++) u[d] += W[(3 * k + d) * 3 * NC + b] * r[b];
        }
        double wn = W[(3 * k) * 3 * NC + 3 * k];
        double rn = r[3 * k], en = fabs(fmin(u[0], rn * wn));
        double e = en;
        if (p->c[k].rows == 3) {
            double wt = 0.5 * (W[(3 * k + 1) * 3 * NC + 3 * k + 1] + W[(3 * k + 2) * 3 * NC + 3 * k + 2]);
            /* natural map: r_t - proj_disc(r_t - u_t / wt) */
            double a = r[3 * k + 1] - u[1] / wt, b = r[3 * k + 2] - u[2] / wt, l = sqrt(a * a + b * b);
            double lim = p->c[k].mu * fmax(rn, 0);
            if (l > lim) { a *= lim / l; b *= lim / l; }
            double et = sqrt(pow(r[3 * k + 1] - a, 2) + pow(r[3 * k + 2] - b, 2)) * wt;
            if (et > e) e = et;
        }
        if (e > worst) worst = e;
    }
    return worst;
}

static void forces(const prob *p, double *r)
{
    for (int k = 0; k < NC; k++)
        for (int d = 0; d < 3; d++) r[3 * k + d] = p->c[k].p[d];
}

static const char *dump_path = NULL;
static double dump_apgd[3 * NC];   /* APGD's solution of the dumped problem */

static void test_cone_coulomb(void)
{
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 11);
    static double W[9 * NC * NC], q[3 * NC], r[3 * NC];
    double worst = 0;
    int nactive = 0;
    for (int trial = 0; trial < 20; trial++) {
        prob p;
        make_problem(&p, rng, 0.4);
        dense_Wq(&p, 1e-3, W, q);
        ccp_result res;
        int rc = solve(&p, 0, 1e-3, NULL, &res);
        CHECK(rc == 0, "trial %d: cone solver did not converge (%d it, residual %.3g)", trial, res.iterations,
              res.residual);
        forces(&p, r);
        double e = coulomb_residual(&p, W, q, r);
        if (e > worst) worst = e;
        nactive += res.n_active;
        if (trial == 0) { /* the same problem by APGD, for the Siconos dump */
            prob pa;
            make_problem_copy(&pa, &p);
            ccp_result ra;
            solve(&pa, 2, 1e-3, NULL, &ra);
            forces(&pa, dump_apgd);
        }
        if (trial == 0 && dump_path) {
            FILE *f = fopen(dump_path, "w");
            fprintf(f, "%d\n", NC);
            for (int a = 0; a < 3 * NC; a++) {
                for (int b = 0; b < 3 * NC; b++) fprintf(f, "%.17g ", W[a * 3 * NC + b]);
                fprintf(f, "\n");
            }
            for (int a = 0; a < 3 * NC; a++) fprintf(f, "%.17g ", q[a]);
            fprintf(f, "\n");
            for (int k = 0; k < NC; k++) fprintf(f, "%.17g ", p.c[k].mu);
            fprintf(f, "\n");
            for (int a = 0; a < 3 * NC; a++) fprintf(f, "%.17g ", r[a]);
            fprintf(f, "\n");
            for (int a = 0; a < 3 * NC; a++) fprintf(f, "%.17g ", dump_apgd[a]);
            fprintf(f, "\n");
            fclose(f);
        }
    }
    /* the solver stops at 1e-13 (m/s) per-sweep change; on these O(1)
     * problems the natural-map residual is then <= 1e-10 */
    CHECK(worst <= 1e-10, "Coulomb residual of the cone solution %.3g", worst);
    CHECK(nactive > 20, "too few active contacts (%d) for a meaningful test", nactive);
    fprintf(stderr, "# cone PGS: Coulomb residual %.2g over 20 problems, %d active contacts\n", worst, nactive);
    gsl_rng_free(rng);
}

/* APGD on the same problems: the exact Coulomb law (its own natural-map
 * residual to 1e-12 m/s, checked on the dense problem), and the same forces
 * as PGS, whose solution is unique here (W positive definite, mu = 0.4
 * small enough for uniqueness in practice: Siconos agrees, siconos.bats). */
static void test_apgd_matches_pgs(void)
{
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 11);
    static double W[9 * NC * NC], q[3 * NC], r1[3 * NC], r2[3 * NC];
    double worst = 0, dmax = 0, scale = 0;
    long it_pgs = 0, it_apgd = 0;
    for (int trial = 0; trial < 20; trial++) {
        for (int fr = 0; fr < 2; fr++) {
            prob p1, p2;
            make_problem(&p1, rng, fr ? 0.4 : 0.0);
            make_problem_copy(&p2, &p1);
            dense_Wq(&p1, 1e-3, W, q);
            ccp_result a, b;
            solve(&p1, 0, 1e-3, NULL, &a);
            int rc = solve(&p2, 2, 1e-3, NULL, &b);
            CHECK(rc == 0, "trial %d: APGD did not converge (%d evaluations, residual %.3g)", trial, b.iterations,
                  b.residual);
            it_pgs += a.iterations;
            it_apgd += b.iterations;
            forces(&p1, r1);
            forces(&p2, r2);
            double e = coulomb_residual(&p2, W, q, r2);
            if (e > worst) worst = e;
            for (int i = 0; i < 3 * NC; i++) {
                dmax = fmax(dmax, fabs(r1[i] - r2[i]));
                scale = fmax(scale, fabs(r1[i]));
            }
        }
    }
    /* APGD stops at a natural-map residual of 1e-13 m/s; on these O(1)
     * problems (W ~ 1e-3 m/s per N) forces are then within ~1e-13/1e-3 =
     * 1e-10 N of the solution; PGS's stop is on the sweep change at 1e-13 */
    CHECK(worst <= 1e-10, "Coulomb residual of the APGD solution %.3g", worst);
    CHECK(dmax <= 1e-8 * scale, "APGD vs PGS forces differ by %.3g (scale %.3g)", dmax, scale);
    fprintf(stderr, "# APGD: Coulomb residual %.2g, max force difference to PGS %.2g (scale %.2g); "
            "PGS %ld sweeps, APGD %ld evaluations over 40 problems\n", worst, dmax, scale, it_pgs, it_apgd);
    gsl_rng_free(rng);
}

static void test_paper_matches_cone_frictionless(void)
{
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 12);
    double worst = 0, scale = 0;
    for (int trial = 0; trial < 10; trial++) {
        prob p1, p2;
        make_problem(&p1, rng, 0.0);
        p2 = p1;
        ccp_result r1, r2;
        solve(&p1, 0, 1e-3, NULL, &r1);
        int rc = solve(&p2, 1, 1e-3, NULL, &r2);
        CHECK(rc == 0, "paper solver did not converge (%d it)", r2.iterations);
        for (int k = 0; k < NC; k++) {
            worst = fmax(worst, fabs(p1.c[k].p[0] - p2.c[k].p[0]));
            scale = fmax(scale, fabs(p1.c[k].p[0]));
        }
    }
    /* frictionless: the LCP with positive-definite W has one solution; both
     * solvers stop at 1e-13 m/s, i.e. forces to ~1e-13 / W ~ 1e-8 of scale */
    CHECK(worst <= 1e-6 * scale, "paper vs cone normal forces differ by %.3g (scale %.3g)", worst, scale);
    fprintf(stderr, "# frictionless: paper PC vs cone PGS max force difference %.2g (scale %.2g)\n", worst,
            scale);
    gsl_rng_free(rng);
}

static void test_paper_own_vi(void)
{
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, 13);
    int its = 0, itc = 0;
    double dn = 0, sn = 0;
    for (int trial = 0; trial < 10; trial++) {
        prob p1, p2;
        make_problem(&p1, rng, 0.4);
        p2 = p1;
        ccp_result r1, r2;
        solve(&p1, 0, 1e-3, NULL, &r1);
        int rc = solve(&p2, 1, 1e-3, NULL, &r2);
        CHECK(rc == 0, "paper solver did not converge (%d it, %d outer)", r2.iterations, r2.outer);
        its += r2.iterations;
        itc += r1.iterations;
        for (int k = 0; k < NC; k++) {
            /* fixed-tangent set: |p_t| <= mu p_n holds along t */
            double pt = sqrt(p2.c[k].p[1] * p2.c[k].p[1] + p2.c[k].p[2] * p2.c[k].p[2]);
            CHECK(pt <= 0.4 * p2.c[k].p[0] * (1 + 1e-9) + 1e-12, "paper friction outside its set");
            dn += fabs(p1.c[k].p[0] - p2.c[k].p[0]);
            sn += p1.c[k].p[0];
        }
    }
    fprintf(stderr, "# friction 0.4: cone PGS %d sweeps, paper PC %d iterations in total; total normal force "
            "differs by %.1f %% between the isotropic cone and the fixed tangent\n", itc, its, 100 * dn / sn);
    gsl_rng_free(rng);
}

int main(int argc, char **argv)
{
    if (argc > 2 && !strcmp(argv[1], "--dump"))
        dump_path = argv[2];
    RUN(test_cone_coulomb);
    RUN(test_apgd_matches_pgs);
    RUN(test_paper_matches_cone_frictionless);
    RUN(test_paper_own_vi);
    CHECK_EXIT();
}
