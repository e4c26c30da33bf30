/* Scenes: building, validation, the scene file round trip, the radius
 * bound, the conservative overlap test and packing. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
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

static sh_scene *small_scene(void)
{
    sh_status st;
    sh_scene *sc = sh_scene_alloc();
    sh_shape *s = grain(SAMPLE_OTTAWA("20001"), 8);
    sh_material m = {"sand", 2650, 0.5, 0}, w = {"steel", 7800, 0.3, 10};
    int im, iw;
    sh_scene_add_shape(sc, s, NULL, &st);
    sh_shape_free(s);
    sh_scene_add_material(sc, &m, &im, &st);
    sh_scene_add_material(sc, &w, &iw, &st);
    double c[3] = {0, 0, 0}, L[3] = {3.6, 2, 2};
    CHECK(sh_scene_add_box(sc, c, L, 0, iw, &st) == SH_OK, "box: %s", st.msg);
    double base[3] = {0, 0, -20};
    CHECK(sh_scene_add_hourglass(sc, base, 22, 6.6, 9, iw, &st) == SH_OK,
          "hourglass: %s", st.msg);
    double p[3] = {0, 0, -30}, n[3] = {0, 0, 2};
    CHECK(sh_scene_add_plane(sc, p, n, iw, &st) == SH_OK, "plane");
    double v[3] = {0, 0, 0.5};
    sh_scene_set_group_velocity(sc, 2, v, &st);
    for (int i = 0; i < 2; i++) {
        sh_body b;
        memset(&b, 0, sizeof b);
        b.shape = 0;
        b.material = im;
        b.pose.pos[0] = i ? 1 : -1;
        b.pose.q[0] = 1;
        b.pose.scale = 1.0 / sc->r_bound[0];
        b.vel[0] = i ? -1 : 1;
        b.omega[2] = 0.25 * i;
        CHECK(sh_scene_add_body(sc, &b, NULL, &st) == SH_OK, "body: %s",
              st.msg);
    }
    sc->run.present = 1;
    sc->run.dt = 1e-3;
    sc->run.n_steps = 1000;
    sc->run.has_gravity = 1;
    sc->run.gravity[2] = -9.81;
    sc->run.output_every = 10;
    return sc;
}

static void test_walls(void)
{
    sh_scene *sc = small_scene();
    CHECK(sc->n_walls == 6 + 4 + 1, "walls %d", sc->n_walls);
    CHECK(sc->n_groups == 3, "groups %d", sc->n_groups);
    /* box normals point to the centre, hourglass normals to the axis and up */
    for (int i = 0; i < 6; i++) {
        const sh_scene_wall *w = &sc->walls[i];
        double d = -(w->point[0] * w->normal[0] + w->point[1] * w->normal[1] +
                     w->point[2] * w->normal[2]);
        CHECK(d > 0, "box wall %d normal points outwards", i);
    }
    for (int i = 6; i < 10; i++) {
        const sh_scene_wall *w = &sc->walls[i];
        CHECK(w->nvert == 4, "hourglass wall has %d vertices", w->nvert);
        CHECK(w->normal[0] * w->point[0] + w->normal[1] * w->point[1] < 0 &&
                  w->normal[2] > 0,
              "hourglass wall %d normal not inward/up", i);
        /* top edge 22, bottom edge 6.6: vertex extents (exact arithmetic
         * on halves of the edges, so rounding only) */
        double zmin = 1e9, zmax = -1e9, xmax = -1e9, xmin = 1e9;
        for (int k = 0; k < 4; k++) {
            zmin = fmin(zmin, w->vert[3 * k + 2]);
            zmax = fmax(zmax, w->vert[3 * k + 2]);
        }
        for (int k = 0; k < 4; k++)
            if (w->vert[3 * k + 2] == zmax) {
                xmax = fmax(xmax, fmax(w->vert[3 * k], w->vert[3 * k + 1]));
                xmin = fmin(xmin, fmin(w->vert[3 * k], w->vert[3 * k + 1]));
            }
        CHECK_CLOSE(zmax - zmin, 9, 1e-12, "hourglass height");
        CHECK_CLOSE(xmax, 11, 1e-12, "hourglass top half edge");
    }
    CHECK(sc->walls[10].motion == SH_MOTION_PRESCRIBED, "plane velocity");
    /* a non-convex polygon is refused */
    sh_status st;
    double v[12] = {0, 0, 0, 2, 0, 0, 0.5, 0.5, 0, 0, 2, 0};
    CHECK(sh_scene_add_polygon(sc, 4, v, 0, &st) == SH_EINVAL &&
              strstr(st.msg, "convex"),
          "non-convex polygon accepted (%s)", st.msg);
    CHECK(sc->n_groups == 3, "failed polygon left a group");
    sh_scene_free(sc);
}

static void test_validate(void)
{
    sh_scene *sc = small_scene();
    sh_status st;
    CHECK(sh_scene_validate(sc, &st) == SH_OK, "valid scene: %s", st.msg);
    sc->materials[0].density = -1;
    CHECK(sh_scene_validate(sc, &st) == SH_EINVAL &&
              strstr(st.msg, "density -1"),
          "negative density: %s", st.msg);
    sc->materials[0].density = 2650;
    sc->bodies[1].pose.q[0] = 1.001;
    CHECK(sh_scene_validate(sc, &st) == SH_EINVAL &&
              strstr(st.msg, "body 1: quaternion"),
          "bad quaternion: %s", st.msg);
    sc->bodies[1].pose.q[0] = 1;
    sc->bodies[0].material = 7;
    CHECK(sh_scene_validate(sc, &st) == SH_EINVAL &&
              strstr(st.msg, "body 0: material index 7"),
          "unknown material: %s", st.msg);
    sc->bodies[0].material = 0;
    sc->bodies[0].pose.scale = 0;
    CHECK(sh_scene_validate(sc, &st) == SH_EINVAL &&
              strstr(st.msg, "scale 0"), "zero scale: %s", st.msg);
    sc->bodies[0].pose.scale = 1;
    sc->run.dt = 0;
    CHECK(sh_scene_validate(sc, &st) == SH_EINVAL && strstr(st.msg, "dt"),
          "dt 0: %s", st.msg);
    sc->run.dt = NAN;
    CHECK(sh_scene_validate(sc, &st) == SH_EINVAL, "dt NaN");
    sc->run.dt = 1e-3;
    sc->walls[3].normal[0] += 0.1;
    CHECK(sh_scene_validate(sc, &st) == SH_EINVAL && strstr(st.msg, "wall 3"),
          "non-unit normal: %s", st.msg);
    sh_scene_free(sc);
}

static void test_roundtrip(void)
{
    sh_scene *sc = small_scene(), *rd = NULL;
    sh_status st;
    char path[] = "build-test-scene-XXXXXX.h5";
    int fd = mkstemps(path, 3);
    close(fd);
    sh_provenance prov = {"test_scene", "none", NULL};
    CHECK(sh_scene_write(path, sc, &prov, &st) == SH_OK, "write: %s", st.msg);
    CHECK(sh_scene_read(path, &rd, &st) == SH_OK, "read: %s", st.msg);
    if (rd) {
        CHECK(rd->n_bodies == 2 && rd->n_walls == sc->n_walls &&
                  rd->n_materials == 2 && rd->n_shapes == 1 &&
                  rd->n_groups == 3,
              "counts");
        /* bit-exact: float64 written and read */
        CHECK(memcmp(rd->bodies[1].pose.pos, sc->bodies[1].pose.pos,
                     sizeof(double) * 3) == 0 &&
                  rd->bodies[1].pose.scale == sc->bodies[1].pose.scale &&
                  rd->bodies[1].omega[2] == 0.25 && rd->bodies[0].vel[0] == 1,
              "body data");
        CHECK(strcmp(rd->materials[1].name, "steel") == 0 &&
                  rd->materials[1].cohesion == 10,
              "materials");
        CHECK(rd->walls[8].nvert == 4 &&
                  memcmp(rd->walls[8].vert, sc->walls[8].vert,
                         12 * sizeof(double)) == 0,
              "wall vertices");
        CHECK(rd->walls[10].motion == SH_MOTION_PRESCRIBED &&
                  rd->walls[10].vel[2] == 0.5,
              "wall motion");
        CHECK(rd->run.present && rd->run.dt == 1e-3 &&
                  rd->run.n_steps == 1000 && rd->run.has_gravity &&
                  rd->run.gravity[2] == -9.81 && rd->run.output_every == 10 &&
                  isnan(rd->run.d_contact) &&
                  strcmp(rd->run.solver, "cone") == 0,
              "run settings");
        CHECK(rd->shapes[0]->N == sc->shapes[0]->N &&
                  memcmp(rd->shapes[0]->coef, sc->shapes[0]->coef,
                         3 * sizeof(double) * sc->shapes[0]->nc) == 0,
              "embedded shape");
        CHECK(rd->history && strstr(rd->history, "test_scene"), "history");
        double mu, c;
        sh_scene_contact_params(rd, 0, 1, &mu, &c);
        CHECK(mu == 0.3 && c == 0, "min rule: mu %g c %g", mu, c);
    }
    sh_scene_free(rd);
    /* an invalid scene is not written */
    sc->bodies[0].pose.scale = -2;
    unlink(path);
    CHECK(sh_scene_write(path, sc, &prov, &st) == SH_EINVAL &&
              access(path, F_OK) != 0,
          "invalid scene written (%s)", st.msg);
    /* a shape file is not a scene */
    sh_shape *s = grain(SAMPLE_OTTAWA("20002"), 4);
    sh_h5_write_shapes(path, &s, 1, NULL, &st);
    CHECK(sh_scene_read(path, &rd, &st) == SH_EFORMAT &&
              strstr(st.msg, "expected 'shdda-scene'"),
          "shape file as scene: %s", st.msg);
    sh_shape_free(s);
    unlink(path);
    sh_scene_free(sc);
}

/* The radius bound is an upper bound of a fine sampled maximum and within
 * 1e-6 of it; the unit-sphere scale maps the farthest point to 1. */
static void test_radius_bound(void)
{
    sh_shape *s = grain(SAMPLE_OTTAWA("20013"), 14);
    double rb, rs;
    sh_status st;
    CHECK(sh_shape_radius_bound(s, &rb, &rs, &st) == SH_OK, "%s", st.msg);
    int nt = 300, np = 600;
    double *xyz = malloc(sizeof(double) * 3 * nt * np), mx = 0;
    sh_eval_ws *ws = sh_eval_ws_alloc(s->N);
    sh_shape_grid(s, nt, np, xyz, ws);
    for (int k = 0; k < nt * np; k++) {
        double d = hypot(hypot(xyz[3 * k] - s->mass.centroid[0],
                               xyz[3 * k + 1] - s->mass.centroid[1]),
                         xyz[3 * k + 2] - s->mass.centroid[2]);
        mx = fmax(mx, d);
    }
    CHECK(rb >= mx, "bound %.10g below a sampled radius %.10g", rb, mx);
    CHECK(rs >= mx * (1 - 1e-4), "polished max %.10g below grid max %.10g",
          rs, mx);  /* the 300 x 600 grid is within ~1e-4 of the max */
    CHECK(rb - rs <= 1.1e-6 * rs, "bound not tight: %g", (rb - rs) / rs);
    double scale;
    sh_shape_unit_sphere_scale(s, &scale, &st);
    CHECK_CLOSE(scale * rs, 1, 1e-15, "unit sphere scale");
    free(xyz);
    sh_eval_ws_free(ws);
    sh_shape_free(s);
}

/* The overlap test never accepts an overlapping pair: for random poses of
 * two grains at distances around contact, every pair it calls disjoint is
 * checked by brute force (no surface point of either inside the other, by
 * the radial inside test on a 100 x 200 grid).  It must also accept
 * clearly separated pairs that bounding spheres reject. */
static void test_overlap(void)
{
    sh_shape *a = grain(SAMPLE_OTTAWA("20001"), 10),
             *b = grain(SAMPLE_OTTAWA("20039"), 10);
    sh_status st;
    sh_hull *ha = sh_hull_build(a, 3, &st), *hb = sh_hull_build(b, 3, &st);
    CHECK(ha && hb, "hull: %s", st.msg);
    if (!ha || !hb)
        return;
    CHECK(sh_hull_r_outer(ha) >= a->mass.r_max, "outer radius below r_max");
    int nt = 100, np = 200, accepted = 0, beyond_spheres = 0;
    double *xa = malloc(sizeof(double) * 3 * nt * np),
           *xb = malloc(sizeof(double) * 3 * nt * np);
    sh_eval_ws *ws = sh_eval_ws_alloc(a->N > b->N ? a->N : b->N);
    sh_proj_ws *pw = sh_proj_ws_alloc(a->N > b->N ? a->N : b->N);
    sh_proj_index *ixa = sh_proj_index_alloc(a, &st), *ixb = sh_proj_index_alloc(b, &st);
    sh_shape_grid(a, nt, np, xa, ws);
    sh_shape_grid(b, nt, np, xb, ws);
    unsigned seed = 12345;
    for (int t = 0; t < 60; t++) {
        sh_pose pa, pb;
        sh_pose_identity(&pa);
        sh_pose_identity(&pb);
        pa.scale = 1.0 / a->mass.r_max;
        pb.scale = 1.0 / b->mass.r_max;
        double u[7];
        for (int k = 0; k < 7; k++) {
            seed = seed * 1103515245u + 12345u;
            u[k] = (seed >> 8) / 16777216.0;
        }
        double qn = 0;
        for (int k = 0; k < 4; k++) {
            pb.q[k] = u[k] - 0.5;
            qn += pb.q[k] * pb.q[k];
        }
        for (int k = 0; k < 4; k++)
            pb.q[k] /= sqrt(qn);
        double dist = 0.8 + 1.3 * u[4];
        pb.pos[0] = dist * cos(6.283 * u[5]);
        pb.pos[1] = dist * sin(6.283 * u[5]);
        pb.pos[2] = 0.3 * (u[6] - 0.5);
        if (!sh_hull_disjoint(ha, &pa, hb, &pb, 0))
            continue;
        accepted++;
        if (hypot(hypot(pb.pos[0], pb.pos[1]), pb.pos[2]) <
            pa.scale * a->mass.r_max + pb.scale * b->mass.r_max)
            beyond_spheres++;
        int bad = 0;
        for (int k = 0; k < nt * np && !bad; k++) {
            double w[3], q[3];
            /* a's point in b's body frame */
            sh_pose_apply(&pa, a, xa + 3 * k, w);
            double R[9];
            sh_quat_to_mat(pb.q, R);
            for (int r = 0; r < 3; r++)
                q[r] = b->mass.centroid[r] +
                       (R[r] * (w[0] - pb.pos[0]) + R[3 + r] * (w[1] - pb.pos[1]) +
                        R[6 + r] * (w[2] - pb.pos[2])) / pb.scale;
            if (sh_proj_inside_radial(b, ixb, q, pw) < 0)
                bad = 1;
            sh_pose_apply(&pb, b, xb + 3 * k, w);
            sh_quat_to_mat(pa.q, R);
            for (int r = 0; r < 3; r++)
                q[r] = a->mass.centroid[r] +
                       (R[r] * (w[0] - pa.pos[0]) + R[3 + r] * (w[1] - pa.pos[1]) +
                        R[6 + r] * (w[2] - pa.pos[2])) / pa.scale;
            if (sh_proj_inside_radial(a, ixa, q, pw) < 0)
                bad = 1;
        }
        CHECK(!bad, "pose %d: accepted an overlapping pair", t);
    }
    CHECK(accepted >= 10, "only %d of 60 poses accepted", accepted);
    CHECK(beyond_spheres >= 3, "only %d accepted pairs inside the bounding "
          "spheres (the test is no better than spheres)", beyond_spheres);
    free(xa);
    free(xb);
    sh_eval_ws_free(ws);
    sh_proj_ws_free(pw);
    sh_proj_index_free(ixa);
    sh_proj_index_free(ixb);
    sh_hull_free(ha);
    sh_hull_free(hb);
    sh_shape_free(a);
    sh_shape_free(b);
}

static void test_pack(void)
{
    sh_scene *sc = sh_scene_alloc();
    sh_status st;
    sh_shape *s = grain(SAMPLE_OTTAWA("20076"), 6);
    sh_material m = {"sand", 2650, 0.5, 0};
    sh_scene_add_shape(sc, s, NULL, &st);
    sh_scene_add_material(sc, &m, NULL, &st);
    sh_shape_free(s);
    double c[3] = {0, 0, 0}, L[3] = {6, 6, 6};
    sh_scene_add_box(sc, c, L, 1, 0, &st);
    sh_pack_opts o;
    sh_pack_opts_default(&o);
    o.region.kind = SH_REGION_BOX;
    for (int d = 0; d < 3; d++) {
        o.region.lo[d] = -3;
        o.region.hi[d] = 3;
    }
    o.size = SH_SIZE_ESD;
    o.d = 1;
    o.n = 40;
    o.hull_level = 3;
    o.seed = 3;
    int id = 0;
    sh_pack_report rep;
    CHECK(sh_pack(sc, &id, 1, &o, &rep, &st) == SH_OK, "pack: %s", st.msg);
    CHECK(rep.placed == 40 && sc->n_bodies == 40, "placed %ld", rep.placed);
    /* ESD 1 m grains: volume pi/6 each, exactly */
    CHECK_CLOSE(rep.fraction, 40 * M_PI / 6 / 216, 1e-12, "fraction");
    CHECK(sh_scene_check_overlaps(sc, 0, &st) == SH_OK, "overlaps: %s",
          st.msg);
    for (int i = 0; i < sc->n_bodies; i++) {
        double bb[6];
        sh_scene_body_bbox(sc, i, bb);
        CHECK(sc->bodies[i].pose.pos[0] > -3 && sc->bodies[i].pose.pos[0] < 3,
              "body %d outside", i);
    }
    /* same seed, same scene */
    sh_scene *sc2 = sh_scene_alloc();
    s = grain(SAMPLE_OTTAWA("20076"), 6);
    sh_scene_add_shape(sc2, s, NULL, &st);
    sh_scene_add_material(sc2, &m, NULL, &st);
    sh_scene_add_box(sc2, c, L, 1, 0, &st);
    sh_shape_free(s);
    sh_pack(sc2, &id, 1, &o, &rep, &st);
    CHECK(sc2->n_bodies == 40 &&
              memcmp(sc2->bodies[39].pose.pos, sc->bodies[39].pose.pos,
                     3 * sizeof(double)) == 0,
          "not reproducible");
    /* an impossible target stops with how far it got */
    o.n = 0;
    o.target_fraction = 0.9;
    o.max_attempts = 200;
    CHECK(sh_pack(sc2, &id, 1, &o, &rep, &st) == SH_ENOCONV &&
              strstr(st.msg, "solid fraction"),
          "impossible target: %s", st.msg);
    /* negative size */
    o.size = SH_SIZE_ESD;
    o.d = -1;
    CHECK(sh_pack(sc2, &id, 1, &o, &rep, &st) == SH_EINVAL, "negative size");
    /* explicit overlapping grains */
    sh_scene_free(sc2);
    sh_scene *sc3 = sh_scene_alloc();
    s = grain(SAMPLE_OTTAWA("20076"), 6);
    sh_scene_add_shape(sc3, s, NULL, &st);
    sh_scene_add_material(sc3, &m, NULL, &st);
    sh_shape_free(s);
    sh_pack_opts_default(&o);
    double x[6] = {0, 0, 0, 0.3, 0, 0};
    o.place = SH_PACK_EXPLICIT;
    o.n_explicit = 2;
    o.x_explicit = x;
    o.hull_level = 3;
    CHECK(sh_pack(sc3, &id, 1, &o, &rep, &st) == SH_EINVAL &&
              strstr(st.msg, "overlaps body 0"),
          "overlapping explicit: %s", st.msg);
    sh_scene_free(sc3);
    sh_scene_free(sc);
}

int main(void)
{
    sh_init();
    RUN(test_walls);
    RUN(test_validate);
    RUN(test_roundtrip);
    RUN(test_radius_bound);
    RUN(test_overlap);
    RUN(test_pack);
    CHECK_EXIT();
}
