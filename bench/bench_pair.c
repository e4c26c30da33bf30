/* Body-pair and wall contacts per second (shdda/pair.h), N = 15 (radial
 * degree 14) Ottawa grains scaled to the unit sphere, one core.  Rows per
 * gap: the simulator's call sh_pair_contacts (d_contact = 1.2 gap + 0.01),
 * the global closest points by Newton (default) and by the paper's
 * alternating projections, in the same run; iterations and the largest
 * difference of the alternating projections' gap to Newton's.
 * The sh_pair_contacts rows are repeated at max_pen = 0.02 (the searched
 * penetration sh-dda asks for; the default, 0.05, sets the vertex search
 * radius and so most of the cost).
 * Usage: bench_pair [pairs per gap (default 200)] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "shdda.h"
#include "shdda/io.h"
#include "shdda/pair.h"
#include "bench.h"

static unsigned long long rs = 88172645463325252ULL;
static double urand(void)
{
    rs ^= rs << 13;
    rs ^= rs >> 7;
    rs ^= rs << 17;
    return (rs >> 11) * (1.0 / 9007199254740992.0);
}
static void rand_quat(double q[4])
{
    double n;
    do {
        n = 0;
        for (int k = 0; k < 4; k++) { q[k] = 2 * urand() - 1; n += q[k] * q[k]; }
    } while (n > 1 || n < 1e-3);
    n = sqrt(n);
    for (int k = 0; k < 4; k++) q[k] /= n;
}

#define NG 4
static sh_shape *S[NG];
static sh_pair_shape *P[NG];

typedef struct pairconf { sh_pair_body A, B; } pairconf;

static void place(pairconf *pc, int ia, int ib, double g, sh_pair_ws *w)
{
    sh_pose pa, pb;
    sh_pose_identity(&pa);
    sh_pose_identity(&pb);
    rand_quat(pa.q);
    rand_quat(pb.q);
    pa.scale = 1.0 / S[ia]->mass.r_max;
    pb.scale = 1.0 / S[ib]->mass.r_max;
    double z = 2 * urand() - 1, ph = 2 * M_PI * urand(), r = sqrt(1 - z * z), u[3] = {r * cos(ph), r * sin(ph), z};
    double t = 2.0 + g;
    sh_pair_opts o;
    sh_pair_opts_default(&o, 1.0);
    for (int it = 0; it < 8; it++) {
        for (int k = 0; k < 3; k++) pb.pos[k] = t * u[k];
        sh_pair_body_set(&pc->A, S[ia], P[ia], &pa, NULL);
        sh_pair_body_set(&pc->B, S[ib], P[ib], &pb, NULL);
        sh_pair_contact c;
        int found = 0;
        sh_pair_closest(&pc->A, &pc->B, 3.0, &o, &c, &found, w, NULL);
        if (!found) { t -= 0.2; continue; }
        double un = -(u[0] * c.n[0] + u[1] * c.n[1] + u[2] * c.n[2]);
        if (un < 0.2) un = 0.2;
        double dt = (g - c.gap) / un;
        t += dt;
        if (fabs(dt) < 1e-3 * g) break;
    }
    for (int k = 0; k < 3; k++) pb.pos[k] = t * u[k];
    sh_pair_body_set(&pc->B, S[ib], P[ib], &pb, NULL);
}

/* sh_pair_contacts over all pairs: seconds, contacts found in *ntot */
static double contacts_pass(const pairconf *pcs, int npg, const sh_pair_opts *o, sh_pair_ws *w, int *ntot)
{
    *ntot = 0;
    double t0 = bench_now();
    for (int k = 0; k < npg; k++) {
        sh_pair_contact cs[16];
        int n;
        sh_pair_contacts(&pcs[k].A, &pcs[k].B, o, 16, cs, &n, w, NULL);
        *ntot += n;
    }
    return bench_now() - t0;
}

int main(int argc, char **argv)
{
    int npg = argc > 1 ? atoi(argv[1]) : 200;
    if (npg < 1) npg = 200;
    /* "contacts": only the sh_pair_contacts column, repeated (profiling) */
    int only_contacts = argc > 2 && !strcmp(argv[2], "contacts");
    sh_init();
    const char *ids[NG] = {"20001", "20013", "20066", "20088"};
    for (int i = 0; i < NG; i++) {
        char path[256];
        snprintf(path, sizeof path, "samples/vcctl-ottawa-sand/Ottawa-sand-anm-%s.dat", ids[i]);
        sh_anm *a = NULL;
        sh_status st;
        if (sh_anm_read(path, 14, &a, &st) || sh_anm_to_shape(a, &S[i], &st) || sh_shape_prepare(S[i], &st) ||
            !(P[i] = sh_pair_shape_alloc(S[i], &st))) {
            fprintf(stderr, "bench_pair: %s: %s\n", path, st.msg);
            return 1;
        }
        sh_anm_free(a);
    }
    char mach[256];
    bench_machine(mach, sizeof mach);
    sh_pair_ws *w = sh_pair_ws_alloc(S[0]->N);
    printf("## bench_pair: contacts between posed grains, N = %d, one core (%s)\n\n", S[0]->N, mach);
    printf("%d random pose pairs per gap (4 Ottawa grains, unit-sphere scaling, size = r_max = 1).\n\n", npg);
    printf("| gap | contacts/s (sh_pair_contacts) | contacts per pair | contacts/s at max_pen 0.02 (sh-dda's) | "
           "contacts per pair | closest Newton pairs/s | Newton iter "
           "mean/max | closest alt. proj. pairs/s | alt. proj. outer iter mean/max (converged) | max gap diff alt-Newton (converged) |\n");
    printf("|---|---|---|---|---|---|---|---|---|---|\n");
    const double gaps[5] = {1e-6, 1e-4, 1e-2, 0.1, 0.3};
    pairconf *pcs = malloc(npg * sizeof *pcs);
    sh_pair_contact *cn = malloc(npg * sizeof *cn);
    for (int gi = 0; gi < 5; gi++) {
        double g = gaps[gi];
        for (int k = 0; k < npg; k++) place(&pcs[k], k % NG, (k / NG + k + 1) % NG, g, w);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        o.d_contact = 1.2 * g + 0.01;
        int ntot, ntd;
        double tc = contacts_pass(pcs, npg, &o, w, &ntot);
        /* the same pairs at the simulator's searched penetration (sh-dda:
         * max_pen = 2 % of the pair's size, lib/dda.c) */
        sh_pair_opts od = o;
        od.max_pen = 0.02;
        double td = contacts_pass(pcs, npg, &od, w, &ntd);
        if (only_contacts) {
            printf("| %.0e | %.0f | %.2f | %.0f | %.2f |\n", g, npg / tc, (double)ntot / npg, npg / td,
                   (double)ntd / npg);
            continue;
        }
        sh_pair_opts_default(&o, 1.0);
        int itn = 0, itmax = 0;
        double t0 = bench_now();
        for (int k = 0; k < npg; k++) {
            int f;
            sh_pair_closest(&pcs[k].A, &pcs[k].B, 1.0, &o, &cn[k], &f, w, NULL);
            itn += cn[k].iter;
            if (cn[k].iter > itmax) itmax = cn[k].iter;
        }
        double tn = bench_now() - t0;
        o.method = SH_PAIR_ALTPROJ;
        int ita = 0, itamax = 0, nfail = 0;
        double dmax = 0;
        t0 = bench_now();
        for (int k = 0; k < npg; k++) {
            sh_pair_contact c;
            int f;
            f = 0;
            sh_pair_closest(&pcs[k].A, &pcs[k].B, 1.0, &o, &c, &f, w, NULL);
            if (!f || !c.converged) { nfail++; continue; }
            ita += c.iter;
            if (c.iter > itamax) itamax = c.iter;
            dmax = fmax(dmax, fabs(c.gap - cn[k].gap));
        }
        double ta = bench_now() - t0;
        int nok = npg - nfail;
        printf("| %.0e | %.0f | %.2f | %.0f | %.2f | %.0f | %.1f / %d | %.0f | %.1f / %d (%d of %d unconverged) | %.1e |\n", g,
               npg / tc, (double)ntot / npg, npg / td, (double)ntd / npg, npg / tn, (double)itn / npg, itmax, npg / ta,
               nok ? (double)ita / nok : 0.0, itamax, nfail, npg, dmax);
        fflush(stdout);
    }
    /* warm start: the simulator's per-step call on pairs at contact
     * distance moving 1e-5 size per step (translation), margin 0.25 d_contact */
    {
        int nst = 50;
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        for (int k = 0; k < npg; k++) place(&pcs[k], k % NG, (k / NG + k + 1) % NG, 1e-4, w);
        sh_pair_cache *cc = calloc(npg, sizeof *cc);
        int nfull = 0, ntot = 0;
        double t0 = bench_now();
        for (int st = 0; st < nst; st++)
            for (int k = 0; k < npg; k++) {
                sh_pose p = pcs[k].B.pose;
                p.pos[0] += 1e-5;
                sh_pair_body_set(&pcs[k].B, pcs[k].B.shape, pcs[k].B.ps, &p, NULL);
                sh_pair_contact cs[16];
                int n, f;
                sh_pair_contacts_cached(&pcs[k].A, &pcs[k].B, &o, 0.25 * o.d_contact, &cc[k], 16, cs, &n, &f, w,
                                        NULL);
                nfull += f;
                ntot += n;
            }
        double t = bench_now() - t0;
        printf("\nsh_pair_contacts_cached (gap 1e-4, 1e-5 per step, %d steps): %.0f pair-steps/s, %.2f contacts, "
               "%.1f %% full searches\n", nst, nst * npg / t, (double)ntot / (nst * npg), 100.0 * nfull / (nst * npg));
        free(cc);
    }
    /* walls */
    printf("\n| wall | grain-wall calls/s | contacts per call |\n|---|---|---|\n");
    for (int kind = 0; kind < 2; kind++) {
        sh_wall wall;
        if (kind == 0) {
            double p0[3] = {0, 0, 0}, n[3] = {0, 0, 1};
            sh_wall_plane(&wall, p0, n, NULL);
        } else {
            double h = 9 / 5.0, a = 11 / 5.0, b = 3.3 / 5.0;
            double v[12] = {-b, -b, 0, b, -b, 0, a, -a, h, -a, -a, h};
            sh_wall_polygon(&wall, 4, v, NULL);
        }
        sh_pair_body *bs = malloc(npg * sizeof *bs);
        sh_pair_opts o;
        sh_pair_opts_default(&o, 1.0);
        for (int k = 0; k < npg; k++) {
            sh_pose p;
            sh_pose_identity(&p);
            rand_quat(p.q);
            p.scale = 1.0 / S[k % NG]->mass.r_max;
            for (int c = 0; c < 3; c++) p.pos[c] = wall.p[c] + 2 * wall.n[c];
            sh_pair_body_set(&bs[k], S[k % NG], P[k % NG], &p, NULL);
            o.d_contact = 10;
            sh_pair_contact cs[16];
            int n;
            sh_wall_contacts(&bs[k], &wall, &o, 16, cs, &n, w, NULL);
            if (n > 0)
                for (int c = 0; c < 3; c++) p.pos[c] -= (cs[0].gap - 1e-3 * urand()) * wall.n[c];
            sh_pair_body_set(&bs[k], S[k % NG], P[k % NG], &p, NULL);
        }
        o.d_contact = 0.01;
        int ntot = 0;
        double t0 = bench_now();
        for (int k = 0; k < npg; k++) {
            sh_pair_contact cs[16];
            int n;
            sh_wall_contacts(&bs[k], &wall, &o, 16, cs, &n, w, NULL);
            ntot += n;
        }
        double t = bench_now() - t0;
        printf("| %s | %.0f | %.2f |\n", kind ? "hourglass trapezoid" : "plane", npg / t, (double)ntot / npg);
        free(bs);
    }
    /* body set (EB) */
    {
        sh_pair_body b;
        sh_pose p;
        sh_pose_identity(&p);
        double t0 = bench_now();
        for (int k = 0; k < 100000; k++) {
            p.q[1] = 1e-6 * k;
            sh_pair_body_set(&b, S[0], P[0], &p, NULL);
            bench_sink += b.box[0];
        }
        printf("\nsh_pair_body_set (rotation + EB): %.3f us\n", (bench_now() - t0) * 10);
    }
    free(pcs);
    free(cn);
    sh_pair_ws_free(w);
    for (int i = 0; i < NG; i++) {
        sh_pair_shape_free(P[i]);
        sh_shape_free(S[i]);
    }
    return 0;
}
