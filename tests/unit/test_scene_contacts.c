/* sh_scene_contacts (shdda/scene.h): every body-body and body-wall contact
 * of a scene, against analytic values for exact (degree-1) ellipsoids and
 * spheres, and the same list at any thread count. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "check.h"
#include "shdda.h"
#include "shdda/scene.h"

/* Ellipsoid with semi-axes a, b, c as a degree-1 SH shape (exact):
 * x = -a/K11 Y_1^1, y = -b/K11 Y_1^-1, z = c/K10 Y_1^0. */
static sh_shape *ellipsoid(double a, double b, double c)
{
    sh_shape *s = sh_shape_alloc(1);
    double K11 = sqrt(3 / (8 * M_PI)), K10 = sqrt(3 / (4 * M_PI));
    s->coef[0 * s->nc + 3] = -a / K11;
    s->coef[1 * s->nc + 1] = -b / K11;
    s->coef[2 * s->nc + 2] = c / K10;
    snprintf(s->name, sizeof s->name, "e");
    snprintf(s->length_unit, sizeof s->length_unit, "m");
    if (sh_shape_prepare(s, NULL) != SH_OK) {
        sh_shape_free(s);
        return NULL;
    }
    return s;
}

static sh_scene *new_scene(int *mat)
{
    sh_scene *sc = sh_scene_alloc();
    sh_material m = {"m", 1000, 0.5, 0};
    sh_scene_add_material(sc, &m, mat, NULL);
    return sc;
}

static void add_body(sh_scene *sc, int shape, int mat, double x, double y, double z,
                     const double q[4])
{
    sh_body b;
    memset(&b, 0, sizeof b);
    b.shape = shape;
    b.material = mat;
    sh_pose_identity(&b.pose);
    b.pose.pos[0] = x;
    b.pose.pos[1] = y;
    b.pose.pos[2] = z;
    if (q)
        memcpy(b.pose.q, q, sizeof b.pose.q);
    sh_scene_add_body(sc, &b, NULL, NULL);
}

/* A row of unit spheres along x with gaps 0.05, 0.2, 0.011 and a floor
 * z = -1.1 under them: sphere-sphere gaps and sphere-floor gaps 0.1 are
 * exact (1e-12: rounding of the Newton contact). */
static void test_spheres_and_floor(void)
{
    int mat, is;
    sh_scene *sc = new_scene(&mat);
    sh_shape *s = ellipsoid(1, 1, 1);
    sh_scene_add_shape(sc, s, &is, NULL);
    double x[4] = {0, 2.05, 4.25, 6.261};
    for (int i = 0; i < 4; i++)
        add_body(sc, is, mat, x[i], 0, 0, NULL);
    double p[3] = {0, 0, -1.1}, n[3] = {0, 0, 1};
    sh_scene_add_plane(sc, p, n, mat, NULL);
    sh_scene_contacts_opts o;
    sh_scene_contacts_opts_default(&o);
    o.d_contact = 0.15;
    sh_scene_contact *c = NULL;
    size_t nc = 0;
    double d = 0;
    CHECK(sh_scene_contacts(sc, &o, &c, &nc, &d, NULL) == SH_OK, "call");
    CHECK(d == 0.15, "d_used %g", d);
    /* 0-1 (0.05), 2-3 (0.011), 4 x floor (0.1); 1-2 (0.2) is beyond 0.15 */
    CHECK(nc == 6, "%zu contacts", nc);
    static const int ea[6] = {0, 0, 1, 2, 2, 3}, eb[6] = {1, -1, -1, 3, -1, -1};
    static const double eg[6] = {0.05, 0.1, 0.1, 0.011, 0.1, 0.1};
    for (size_t k = 0; k < nc && k < 6; k++) {
        CHECK(c[k].body_a == ea[k] && c[k].body_b == eb[k], "contact %zu: %d-%d", k, c[k].body_a,
              c[k].body_b);
        CHECK_CLOSE(c[k].c.gap, eg[k], 1e-12, "gap");
        CHECK(c[k].c.converged, "converged");
        /* n from B into A: -x for the sphere pairs (B to the right), +z
         * for the floor */
        double ex = eb[k] >= 0 ? -1 : 0, ez = eb[k] >= 0 ? 0 : 1;
        CHECK_CLOSE(c[k].c.n[0], ex, 1e-12, "n_x");
        CHECK_CLOSE(c[k].c.n[2], ez, 1e-12, "n_z");
    }
    free(c);
    /* default d_contact: 1 % of the smallest size (r_max = 1): 0.01 ->
     * no contact (the closest gap is 0.011) */
    sh_scene_contacts_opts_default(&o);
    CHECK(sh_scene_contacts(sc, &o, &c, &nc, &d, NULL) == SH_OK && nc == 0, "%zu at default", nc);
    CHECK_CLOSE(d, 0.01, 1e-12, "default d_contact");
    free(c);
    /* walls off */
    o.d_contact = 0.15;
    o.walls = 0;
    sh_scene_contacts(sc, &o, &c, &nc, NULL, NULL);
    CHECK(nc == 2, "%zu without walls", nc);
    free(c);
    sh_scene_free(sc);
    sh_shape_free(s);
}

/* A rotated ellipsoid (0.5 x 0.2 x 0.1, turned 90 degrees about z: its long
 * axis along y) above a sphere of radius 0.3: vertical gap 1 - 0.1 - 0.3. */
static void test_rotated_ellipsoid(void)
{
    int mat, ie, is;
    sh_scene *sc = new_scene(&mat);
    sh_shape *e = ellipsoid(0.5, 0.2, 0.1), *s = ellipsoid(0.3, 0.3, 0.3);
    sh_scene_add_shape(sc, e, &ie, NULL);
    sh_scene_add_shape(sc, s, &is, NULL);
    double q[4] = {cos(M_PI / 4), 0, 0, sin(M_PI / 4)};
    add_body(sc, is, mat, 0, 0, 0, NULL);
    add_body(sc, ie, mat, 0, 0, 1, q);
    sh_scene_contacts_opts o;
    sh_scene_contacts_opts_default(&o);
    o.d_contact = 0.7;
    sh_scene_contact *c = NULL;
    size_t nc = 0;
    CHECK(sh_scene_contacts(sc, &o, &c, &nc, NULL, NULL) == SH_OK && nc == 1, "%zu", nc);
    if (nc >= 1) {
        CHECK_CLOSE(c[0].c.gap, 0.6, 1e-12, "gap");
        CHECK_CLOSE(c[0].c.a[2], 0.3, 1e-12, "a_z (on the sphere, body 0)");
        CHECK_CLOSE(c[0].c.b[2], 0.9, 1e-12, "b_z (on the ellipsoid)");
        CHECK_CLOSE(c[0].c.n[2], -1, 1e-12, "n from B (above) into A");
    }
    free(c);
    /* the ellipsoid's tip along y: move it sideways to y = 0.5 + 0.3 +
     * 0.05 at the sphere's height: gap 0.05 (the rotation matters: its x
     * half-axis is 0.2) */
    sc->bodies[1].pose.pos[1] = 0.85;
    sc->bodies[1].pose.pos[2] = 0;
    sh_scene_contacts(sc, &o, &c, &nc, NULL, NULL);
    CHECK(nc == 1, "%zu", nc);
    if (nc >= 1)
        CHECK_CLOSE(c[0].c.gap, 0.05, 1e-12, "tip gap");
    free(c);
    sh_scene_free(sc);
    sh_shape_free(e);
    sh_shape_free(s);
}

/* 125 spheres on a jittered lattice: the same list at 1 and 2 threads, and
 * every sphere-sphere gap = centre distance - 2 r. */
static void test_lattice_threads(void)
{
    int mat, is;
    sh_scene *sc = new_scene(&mat);
    sh_shape *s = ellipsoid(0.5, 0.5, 0.5);
    sh_scene_add_shape(sc, s, &is, NULL);
    unsigned long long z = 12345;
    for (int i = 0; i < 5; i++)
        for (int j = 0; j < 5; j++)
            for (int k = 0; k < 5; k++) {
                double r[3];
                for (int c = 0; c < 3; c++) {
                    z = z * 6364136223846793005ULL + 1442695040888963407ULL;
                    r[c] = 0.02 * ((double)(z >> 11) / 9007199254740992.0 - 0.5);
                }
                add_body(sc, is, mat, 1.03 * i + r[0], 1.03 * j + r[1], 1.03 * k + r[2], NULL);
            }
    sh_scene_contacts_opts o;
    sh_scene_contacts_opts_default(&o);
    o.d_contact = 0.06;
    sh_scene_contact *c1 = NULL, *c2 = NULL;
    size_t n1 = 0, n2 = 0;
    o.nthreads = 1;
    CHECK(sh_scene_contacts(sc, &o, &c1, &n1, NULL, NULL) == SH_OK, "1 thread");
    o.nthreads = 2;
    CHECK(sh_scene_contacts(sc, &o, &c2, &n2, NULL, NULL) == SH_OK, "2 threads");
    CHECK(n1 == n2 && n1 > 0 && (!n1 || !memcmp(c1, c2, n1 * sizeof *c1)), "%zu vs %zu", n1, n2);
    /* brute force over all pairs: centre distance - 1 < 0.06 */
    size_t nref = 0;
    double emax = 0;
    for (int a = 0; a < sc->n_bodies; a++)
        for (int b = a + 1; b < sc->n_bodies; b++) {
            const double *pa = sc->bodies[a].pose.pos, *pb = sc->bodies[b].pose.pos;
            double g = sqrt((pa[0] - pb[0]) * (pa[0] - pb[0]) + (pa[1] - pb[1]) * (pa[1] - pb[1]) +
                            (pa[2] - pb[2]) * (pa[2] - pb[2])) - 1.0;
            if (!(g < 0.06))
                continue;
            nref++;
            int hit = 0;
            for (size_t k = 0; k < n1; k++)
                if (c1[k].body_a == a && c1[k].body_b == b) {
                    hit++;
                    emax = fmax(emax, fabs(c1[k].c.gap - g));
                }
            CHECK(hit == 1, "pair %d-%d (gap %g): %d contacts", a, b, g, hit);
        }
    CHECK(nref == n1, "%zu reference, %zu listed", nref, n1);
    CHECK(emax <= 1e-12, "max gap error %g", emax);
    free(c1);
    free(c2);
    sh_scene_free(sc);
    sh_shape_free(s);
}

static void test_bad_args(void)
{
    int mat;
    sh_scene *sc = new_scene(&mat);
    sh_scene_contacts_opts o;
    sh_scene_contacts_opts_default(&o);
    sh_scene_contact *c = (sh_scene_contact *)&o;
    size_t n = 7;
    sh_status st;
    /* an empty scene: no contacts, out NULL */
    CHECK(sh_scene_contacts(sc, &o, &c, &n, NULL, &st) == SH_OK && n == 0 && !c, "empty");
    o.d_contact = -1;
    CHECK(sh_scene_contacts(sc, &o, &c, &n, NULL, &st) == SH_EUSAGE, "negative d_contact");
    o.d_contact = INFINITY;
    CHECK(sh_scene_contacts(sc, &o, &c, &n, NULL, &st) == SH_EUSAGE, "infinite d_contact");
    o.d_contact = NAN;
    o.max_pen = -1;
    CHECK(sh_scene_contacts(sc, &o, &c, &n, NULL, &st) == SH_EUSAGE, "negative max_pen");
    CHECK(sh_scene_contacts(NULL, &o, &c, &n, NULL, &st) == SH_EUSAGE, "NULL scene");
    sh_scene_free(sc);
}

int main(void)
{
    sh_init();
    RUN(test_spheres_and_floor);
    RUN(test_rotated_ellipsoid);
    RUN(test_lattice_threads);
    RUN(test_bad_args);
    CHECK_EXIT();
}
