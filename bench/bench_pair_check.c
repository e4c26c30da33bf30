/* Contacts between posed grains (shdda/pair.h) against the independent
 * brute-force reference of bench/pair_ref.h, on many random pose pairs
 * (issue 4: "at least 1000 random pose pairs of real grains with gaps from
 * 1e-6 to 0.3 of the grain size and overlaps up to 5 %: no missed contact,
 * no false overlap, distances to 1e-9 x size").  The same grains, degree and
 * check as tests/unit/test_pair.c (which runs 100 pairs); one core.
 * Reports, by gap class, reference and api contacts, misses, false contacts
 * and the largest gap errors, and the time of the reference and of the api.
 * Each missed or false contact is described on stderr.  Exit status 0 even
 * with misses (a report); 1 if the run fails (a grain cannot be loaded).
 * Usage: bench_pair_check [pairs (default 1000)] [seed (default 4242)]
 *        [--both-sides] [--max-overlap D (default 0.05: overlaps 1e-4 .. D)] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <gsl/gsl_rng.h>
#include "shdda.h"
#include "bench.h"
#include "pair_ref.h"

#define NG 4

static void print_err(double e, int have)
{
    if (!have)
        printf(" — |");
    else
        printf(" %.2e |", e);
}

int main(int argc, char **argv)
{
    /* [pairs] [seed] [--both-sides] */
    int both = 0, npos = 0, npairs = 1000;
    double maxov = 0.05;
    unsigned long seed = 4242;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--both-sides")) both = 1;
        else if (!strcmp(argv[i], "--max-overlap") && i + 1 < argc) maxov = atof(argv[++i]);
        else if (npos++ == 0) npairs = atoi(argv[i]);
        else seed = strtoul(argv[i], NULL, 10);
    }
    if (npairs < 1) npairs = 1000;
    sh_init();
    /* the grains and degree of tests/unit/test_pair.c */
    const char *ids[NG] = {"20001", "20013", "20066", "20088"};
    const int Nr = 10;
    pref_grain G[NG];
    memset(G, 0, sizeof G);
    for (int i = 0; i < NG; i++) {
        char path[256];
        snprintf(path, sizeof path, "samples/vcctl-ottawa-sand/Ottawa-sand-anm-%s.dat", ids[i]);
        if (!pref_load_grain(path, Nr, &G[i])) {
            fprintf(stderr, "bench_pair_check: cannot load %s (run from the repository root)\n", path);
            for (int j = 0; j <= i; j++) pref_free_grain(&G[j]);
            return 1;
        }
    }
    gsl_rng *rng = gsl_rng_alloc(gsl_rng_mt19937);
    gsl_rng_set(rng, seed);
    pref_opts po;
    pref_opts_default(&po);
    po.verbose = 1;
    po.gap_tol = 1e-9; /* issue 4: distances to 1e-9 x size */
    po.both_sides = both;
    if (maxov > 1e-4 && maxov < 0.5) po.max_overlap = maxov;
    pref_stats st;
    double t0 = bench_now();
    int rc = pref_check(G, NG, npairs, rng, &po, &st);
    double ttot = bench_now() - t0;
    if (rc) {
        fprintf(stderr, "bench_pair_check: cannot allocate workspaces\n");
        gsl_rng_free(rng);
        for (int i = 0; i < NG; i++) pref_free_grain(&G[i]);
        return 1;
    }
    char mach[256];
    bench_machine(mach, sizeof mach);
    printf("## bench_pair_check: contacts against a brute-force reference (issue 4), N = %d, one core (%s)%s\n\n",
           G[0].s->N, mach, both ? ", seeds from both bodies (both_sides = 1)" : "");
    printf("%d random pose pairs (seed %lu) of 4 Ottawa grains (%s, %s, %s, %s; degree %d, unit-sphere scaling, "
           "size = r_max = 1): target gaps log-uniform in 1e-6 .. 0.3, every fifth pair overlapping by "
           "1e-4 .. %g; d_contact = min(0.05, max(0.02, 1.5 |gap|)).  Reference (`bench/pair_ref.h`, shared with "
           "`tests/unit/test_pair.c`): 120 x 240 grid on A, exact point-to-surface signed distance to B, local "
           "minima polished by finite-difference Newton; the deepest point (dmin: the grid minimum polished, "
           "and where that is no critical point, a kink on B's medial axis, a derivative-free zoom of the exact "
           "signed distance).  A reference contact (gap <= 0.95 d_contact) is found "
           "when an api contact (`sh_pair_contacts`) has its point on A within 1e-5 and its gap within 1e-6; "
           "false: an api contact deeper than its point lies in B (the exact signed distance of its point, by "
           "> 1e-9) or penetrating when the "
           "reference is separated; an overlap (dmin < -1e-9) is not reported when no api contact "
           "penetrates.  Gap errors: `sh_pair_closest` against dmin, and matched "
           "contacts.  Classes by the pair's target gap (the overlap class's upper bound is %g).\n\n",
           npairs, seed, ids[0], ids[1], ids[2], ids[3], Nr, po.max_overlap, po.max_overlap);
    printf("| gap class (target, x size) | pairs | reference contacts | api contacts | missed | false | max gap "
           "error closest | max gap error contacts |\n");
    printf("|---|---|---|---|---|---|---|---|\n");
    for (int c = 0; c < PREF_NCLASS; c++) {
        const pref_class_stats *cl = &st.cls[c];
        char lab[64];
        if (c == PREF_NCLASS - 1)
            snprintf(lab, sizeof lab, "overlap 1e-4 .. %g", po.max_overlap);
        printf("| %s | %d | %d | %d | %d | %d |", c == PREF_NCLASS - 1 ? lab : pref_class_name[c], cl->pairs, cl->nref, cl->napi, cl->nmiss,
               cl->nfalse);
        print_err(cl->emax_closest, cl->pairs > 0);
        print_err(cl->emax_contact, cl->nref > cl->nmiss);
        printf("\n");
    }
    printf("| all | %d | %d | %d | %d | %d |", st.pairs, st.nref, st.napi, st.nmiss, st.nfalse);
    print_err(st.emax_closest, st.pairs > 0);
    print_err(st.emax_contact, st.nref > st.nmiss);
    printf("\n\n");
    printf("%d pairs (%d overlapping, %d of them at a kink, %d overlaps not reported, api deepest above the reference's by at most %.2e; "
           "%d with several contacts): %d reference contacts, %d api, %d missed (%.2f %%), %d false, %d verified below the reference's deepest, %d unconverged reported, %d wrong overlap sign, %d closest not found, %d "
           "contacts calls failed; max |gap error| closest %.2e, contacts %.2e (%d + %d above 1e-9); closest "
           "Newton iterations mean %.1f max %d\n\n",
           st.pairs, st.nover, st.nkink, st.nover_miss, st.emax_depth, st.multi, st.nref, st.napi, st.nmiss, st.nref ? 100.0 * st.nmiss / st.nref : 0.0,
           st.nfalse, st.nref_short, st.nunconv, st.nsign, st.nclosest_lost, st.nstatus, st.emax_closest, st.emax_contact,
           st.nclosest_tol, st.ncontact_tol, st.it_mean, st.it_max);
    double tapi = st.t_closest + st.t_contacts;
    printf("Time: reference %.1f s (%.1f ms/pair); api %.3f s (%.3f ms/pair: sh_pair_closest %.3f, "
           "sh_pair_contacts %.3f; reference / api %.0f x); placing the pairs %.2f s; total %.1f s\n\n",
           st.t_ref, 1e3 * st.t_ref / st.pairs, tapi, 1e3 * tapi / st.pairs, 1e3 * st.t_closest / st.pairs,
           1e3 * st.t_contacts / st.pairs, tapi > 0 ? st.t_ref / tapi : 0.0, st.t_place, ttot);
    int met = st.nmiss == 0 && st.nover_miss == 0 && st.emax_depth <= 1e-9 && st.nfalse == 0 && st.nsign == 0 && st.nclosest_lost == 0 && st.nstatus == 0 &&
              st.nunconv == 0 && st.emax_closest <= 1e-9 && st.emax_contact <= 1e-9;
    printf("Issue 4 bar (no missed contact, no false overlap, distances to 1e-9 x size): %s\n",
           met ? "met" : "not met");
    gsl_rng_free(rng);
    for (int i = 0; i < NG; i++) pref_free_grain(&G[i]);
    return 0;
}
