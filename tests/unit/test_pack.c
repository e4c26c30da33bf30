/* Packing at a real solid fraction (lattice with random orientations, RSA)
 * checked by an independent inside test: no dense surface point of a grain
 * lies inside another grain (sh_proj_inside_radial, contact.h) or outside
 * the region. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "check.h"
#include "shdda.h"
#include "shdda/contact.h"
#include "shdda/scene.h"

static sh_shape *grain(const char *path, int N)
{
    sh_status st;
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    if (sh_anm_read(path, N, &a, &st) || sh_anm_to_shape(a, &s, &st) ||
        sh_shape_prepare(s, &st)) {
        fprintf(stderr, "%s\n", st.msg);
        exit(1);
    }
    sh_anm_free(a);
    return s;
}

static sh_scene *scene2(void)
{
    sh_status st;
    sh_scene *sc = sh_scene_alloc();
    const char *ids[2] = {SAMPLE_OTTAWA("20001"), SAMPLE_OTTAWA("20088")};
    for (int i = 0; i < 2; i++) {
        sh_shape *s = grain(ids[i], 7);
        sh_scene_add_shape(sc, s, NULL, &st);
        sh_shape_free(s);
    }
    sh_material m = {"sand", 2650, 0.5, 0};
    sh_scene_add_material(sc, &m, NULL, &st);
    return sc;
}

/* Independent check: for every pair whose bounding spheres meet, no point of
 * a 20 x 40 surface grid of either grain is inside the other (exact radial
 * inside test, not the packing's tests), and every grid point is inside the
 * region.  Returns the number of bad pairs (and grains outside). */
static int independent_check(const sh_scene *sc, const sh_region *reg)
{
    enum { NT = 20, NP = 40 };
    int ns = sc->n_shapes, nb = sc->n_bodies, bad = 0;
    sh_status st;
    double **grid = malloc(sizeof *grid * ns);
    sh_proj_index **ix = malloc(sizeof *ix * ns);
    int maxN = 0;
    for (int i = 0; i < ns; i++)
        maxN = sc->shapes[i]->N > maxN ? sc->shapes[i]->N : maxN;
    sh_eval_ws *ws = sh_eval_ws_alloc(maxN);
    sh_proj_ws *pw = sh_proj_ws_alloc(maxN);
    for (int i = 0; i < ns; i++) {
        grid[i] = malloc(sizeof(double) * 3 * NT * NP);
        sh_shape_grid(sc->shapes[i], NT, NP, grid[i], ws);
        ix[i] = sh_proj_index_alloc(sc->shapes[i], &st);
    }
    double *wa = malloc(sizeof(double) * 3 * NT * NP);
    for (int a = 0; a < nb; a++) {
        const sh_body *A = &sc->bodies[a];
        for (int k = 0; k < NT * NP; k++) {
            sh_pose_apply(&A->pose, sc->shapes[A->shape], grid[A->shape] + 3 * k,
                          wa + 3 * k);
            for (int d = 0; d < 3; d++)
                if (wa[3 * k + d] < reg->lo[d] || wa[3 * k + d] > reg->hi[d]) {
                    bad++;
                    k = NT * NP;
                    break;
                }
        }
        double ra = A->pose.scale * sc->r_bound[A->shape];
        for (int b = 0; b < nb; b++) {
            if (b == a)
                continue;
            const sh_body *B = &sc->bodies[b];
            double rb = B->pose.scale * sc->r_bound[B->shape];
            double dx = A->pose.pos[0] - B->pose.pos[0],
                   dy = A->pose.pos[1] - B->pose.pos[1],
                   dz = A->pose.pos[2] - B->pose.pos[2];
            if (sqrt(dx * dx + dy * dy + dz * dz) > ra + rb)
                continue;
            double R[9];
            sh_quat_to_mat(B->pose.q, R);
            const sh_shape *sb = sc->shapes[B->shape];
            for (int k = 0; k < NT * NP; k++) {
                const double *w = wa + 3 * k;
                double q[3];
                for (int r = 0; r < 3; r++)
                    q[r] = sb->mass.centroid[r] +
                           (R[r] * (w[0] - B->pose.pos[0]) +
                            R[3 + r] * (w[1] - B->pose.pos[1]) +
                            R[6 + r] * (w[2] - B->pose.pos[2])) /
                               B->pose.scale;
                if (sh_proj_inside_radial(sb, ix[B->shape], q, pw) < 0) {
                    bad++;
                    break;
                }
            }
        }
    }
    for (int i = 0; i < ns; i++) {
        free(grid[i]);
        sh_proj_index_free(ix[i]);
    }
    free(grid);
    free(ix);
    free(wa);
    sh_eval_ws_free(ws);
    sh_proj_ws_free(pw);
    return bad;
}

static void pack_and_check(int place, double fraction, double L)
{
    sh_scene *sc = scene2();
    sh_status st;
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
    o.target_fraction = fraction;
    o.seed = 5;
    int ids[2] = {0, 1};
    sh_pack_report rep;
    int rc = sh_pack(sc, ids, 2, &o, &rep, &st);
    CHECK(rc == SH_OK && rep.complete, "%s at %.2f: %s",
          place == SH_PACK_LATTICE ? "lattice" : "RSA", fraction, st.msg);
    /* grains of ESD 1 m: pi/6 m^3 each; the target is met by whole grains */
    CHECK(rep.fraction >= fraction &&
              rep.fraction < fraction + M_PI / 6 / (L * L * L) + 1e-12,
          "fraction %g", rep.fraction);
    CHECK(rep.exact_tests > 0 && rep.cheap_accepts > 0 && rep.cheap_rejects > 0,
          "exact %ld, cheap accepts %ld, rejects %ld", rep.exact_tests,
          rep.cheap_accepts, rep.cheap_rejects);
    int bad = independent_check(sc, &o.region);
    CHECK(bad == 0, "%d overlapping pairs or grains outside the region", bad);
    /* the exact test decided pairs the cheap bounds could not, and accepted
     * some of them: grains closer than the support-plane and radial bounds
     * resolve */
    CHECK(rep.exact_tests > rep.exact_overlaps, "exact tests %ld, overlaps "
          "%ld", rep.exact_tests, rep.exact_overlaps);
    /* same seed: same scene */
    sh_scene *sc2 = scene2();
    sh_pack(sc2, ids, 2, &o, &rep, &st);
    CHECK(sc2->n_bodies == sc->n_bodies &&
              memcmp(sc2->bodies, sc->bodies,
                     sizeof(sh_body) * (size_t)sc->n_bodies) == 0,
          "not reproducible");
    sh_scene_free(sc2);
    sh_scene_free(sc);
}

/* the lattice with random orientations reaches 28 % in a box of 7 grain
 * sizes (in so small a box 2/3 of the nodes are on its faces; 30 % for
 * 10,000 grains: bench/bench_pack.c); RSA 20 % */
static void test_lattice_28(void) { pack_and_check(SH_PACK_LATTICE, 0.28, 7); }
static void test_rsa_20(void) { pack_and_check(SH_PACK_RSA, 0.20, 6); }

int main(void)
{
    sh_init();
    RUN(test_lattice_28);
    RUN(test_rsa_20);
    CHECK_EXIT();
}
