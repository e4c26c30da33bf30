/* Scenes: building, validation, summaries and the HDF5 scene file
 * ("shdda-scene", version 1; layout in docs/FORMATS.md section 3).
 *
 * Not thread-safe (serial HDF5). */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <hdf5.h>
#include "h5util.h"
#include "shdda/scene.h"

static const char SH_CONVENTION[] =
    "real spherical harmonics of Fan et al. (2019) Eq. 2-4: "
    "Y_n^m(theta,phi) = K_n^|m| P_n^|m|(cos theta) cos(m phi) for m >= 0, "
    "K_n^|m| P_n^|m|(cos theta) sin(|m| phi) for m < 0; "
    "K_n^m = sqrt((2n+1)/(4 pi) (n-m)!/(n+m)!); "
    "P_n^m(x) = (-1)^m (1-x^2)^(m/2) d^m/dx^m P_n(x) (Condon-Shortley phase); "
    "no sqrt(2) for m != 0 (integral of Y_n^m^2 over the sphere is 1 for "
    "m = 0, 1/2 otherwise); theta in [0,pi] polar angle from +z, phi in "
    "[0,2pi) azimuth from +x, radians; surface x_d(theta,phi) = "
    "sum_k coef[d][k] Y_k(theta,phi), d = 0,1,2 for x,y,z";
static const char COEF_ORDERING[] = "k = n*n + n + m, m = -n..n";
static const char POSE_DESC[] =
    "x_world = position + scale * R(quaternion) * (x_body - centroid); "
    "quaternion (w,x,y,z) body->world; centroid = body-frame volume "
    "centroid of the shape; scale in m per shape length unit";
static const char WALL_DESC[] =
    "one-sided walls: normal points into the bodies' side; plane: bodies in "
    "(x - point).normal >= 0; polygon: convex, planar, vertices "
    "counter-clockwise seen from the normal side";
static const char CONTACT_RULE[] =
    "pair table if present, else mu = min(mu_a, mu_b), "
    "cohesion = min(c_a, c_b)";

/* ---- memory ---------------------------------------------------------------*/

void sh_run_default(sh_run *r)
{
    memset(r, 0, sizeof *r);
    r->present = 0;
    r->has_gravity = 0;
    r->dt = NAN;
    r->n_steps = -1;
    r->output_every = -1;
    r->checkpoint_every = -1;
    r->d_contact = NAN;
    r->d_overlap = NAN;
    snprintf(r->solver, sizeof r->solver, "cone");
    r->newmark_gamma = 1.0;
    r->newmark_beta = 0.5;
}

sh_scene *sh_scene_alloc(void)
{
    sh_scene *sc = calloc(1, sizeof *sc);
    if (!sc)
        return NULL;
    sh_run_default(&sc->run);
    sc->region.kind = SH_REGION_NONE;
    return sc;
}

void sh_scene_free(sh_scene *sc)
{
    if (!sc)
        return;
    for (int i = 0; i < sc->n_shapes; i++)
        sh_shape_free(sc->shapes[i]);
    free(sc->shapes);
    free(sc->r_bound);
    free(sc->materials);
    free(sc->pairs);
    free(sc->bodies);
    for (int i = 0; i < sc->n_walls; i++)
        free(sc->walls[i].vert);
    free(sc->walls);
    free(sc->groups);
    free(sc->history);
    free(sc);
}

/* grow *arr (elements of size sz) to hold need elements */
static int grow(void **arr, int *cap, int need, size_t sz)
{
    if (need <= *cap)
        return 0;
    int nc = *cap ? *cap : 8;
    while (nc < need)
        nc *= 2;
    void *p = realloc(*arr, (size_t)nc * sz);
    if (!p)
        return -1;
    *arr = p;
    *cap = nc;
    return 0;
}

double sh_region_volume(const sh_region *r)
{
    if (!r)
        return 0;
    if (r->kind == SH_REGION_BOX)
        return (r->hi[0] - r->lo[0]) * (r->hi[1] - r->lo[1]) *
               (r->hi[2] - r->lo[2]);
    if (r->kind == SH_REGION_CYLINDER)
        return M_PI * r->radius * r->radius * r->height;
    return 0;
}

/* ---- checks shared by the adders and sh_scene_validate ---------------------*/

static int fin3(const double v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

static int check_material(const sh_material *m, int i, sh_status *st)
{
    if (!m->name[0])
        return sh_status_set(st, SH_EINVAL, "material %d: empty name", i);
    if (!isfinite(m->density) || m->density <= 0)
        return sh_status_set(st, SH_EINVAL,
                             "material %d ('%s'): density %g is not positive",
                             i, m->name, m->density);
    if (!isfinite(m->mu) || m->mu < 0)
        return sh_status_set(st, SH_EINVAL,
                             "material %d ('%s'): friction coefficient %g is "
                             "negative or not finite",
                             i, m->name, m->mu);
    if (!isfinite(m->cohesion) || m->cohesion < 0)
        return sh_status_set(st, SH_EINVAL,
                             "material %d ('%s'): cohesion %g is negative or "
                             "not finite",
                             i, m->name, m->cohesion);
    return SH_OK;
}

static int check_pair(const sh_material_pair *p, int i, int nmat,
                      sh_status *st)
{
    if (p->a < 0 || p->a >= nmat || p->b < 0 || p->b >= nmat)
        return sh_status_set(st, SH_EINVAL,
                             "material pair %d: material index %d or %d "
                             "unknown (%d materials)",
                             i, p->a, p->b, nmat);
    if (!isfinite(p->mu) || p->mu < 0 || !isfinite(p->cohesion) ||
        p->cohesion < 0)
        return sh_status_set(st, SH_EINVAL,
                             "material pair %d: mu %g / cohesion %g negative "
                             "or not finite",
                             i, p->mu, p->cohesion);
    return SH_OK;
}

static int check_body(const sh_scene *sc, const sh_body *b, int i,
                      sh_status *st)
{
    if (b->shape < 0 || b->shape >= sc->n_shapes)
        return sh_status_set(st, SH_EINVAL,
                             "body %d: shape index %d unknown (%d shapes)", i,
                             b->shape, sc->n_shapes);
    if (b->material < 0 || b->material >= sc->n_materials)
        return sh_status_set(st, SH_EINVAL,
                             "body %d: material index %d unknown (%d "
                             "materials)",
                             i, b->material, sc->n_materials);
    if (b->motion < SH_MOTION_FREE || b->motion > SH_MOTION_PRESCRIBED)
        return sh_status_set(st, SH_EINVAL, "body %d: motion %d unknown "
                             "(0 free, 1 fixed, 2 prescribed)", i, b->motion);
    if (!fin3(b->pose.pos))
        return sh_status_set(st, SH_EINVAL,
                             "body %d: position (%g %g %g) not finite", i,
                             b->pose.pos[0], b->pose.pos[1], b->pose.pos[2]);
    if (!isfinite(b->pose.scale) || b->pose.scale <= 0)
        return sh_status_set(st, SH_EINVAL, "body %d: scale %g is not positive",
                             i, b->pose.scale);
    const double *q = b->pose.q;
    double qn = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (!isfinite(qn) || fabs(qn - 1) > SH_SCENE_QUAT_TOL)
        return sh_status_set(st, SH_EINVAL,
                             "body %d: quaternion (%g %g %g %g) has norm "
                             "%.12g, not 1 (tolerance %g)",
                             i, q[0], q[1], q[2], q[3], qn, SH_SCENE_QUAT_TOL);
    if (!fin3(b->vel) || !fin3(b->omega))
        return sh_status_set(st, SH_EINVAL,
                             "body %d: velocity or angular velocity not "
                             "finite",
                             i);
    if (b->motion == SH_MOTION_FIXED &&
        (b->vel[0] || b->vel[1] || b->vel[2] || b->omega[0] || b->omega[1] ||
         b->omega[2]))
        return sh_status_set(st, SH_EINVAL,
                             "body %d: fixed but velocity (%g %g %g) / angular "
                             "velocity (%g %g %g) not zero (use prescribed)",
                             i, b->vel[0], b->vel[1], b->vel[2], b->omega[0],
                             b->omega[1], b->omega[2]);
    return SH_OK;
}

static double dot3(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void cross3(const double a[3], const double b[3], double c[3])
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* Newell normal (unnormalised, length = 2 area) and vertex mean */
static void poly_normal(int n, const double *v, double nrm[3], double mean[3])
{
    nrm[0] = nrm[1] = nrm[2] = 0;
    mean[0] = mean[1] = mean[2] = 0;
    for (int i = 0; i < n; i++) {
        const double *a = v + 3 * i, *b = v + 3 * ((i + 1) % n);
        nrm[0] += (a[1] - b[1]) * (a[2] + b[2]);
        nrm[1] += (a[2] - b[2]) * (a[0] + b[0]);
        nrm[2] += (a[0] - b[0]) * (a[1] + b[1]);
        for (int d = 0; d < 3; d++)
            mean[d] += a[d] / n;
    }
}

/* planar (rel 1e-9 of the size), convex, non-degenerate, counter-clockwise
 * about nrm (unit) */
static int check_polygon(int n, const double *v, const double nrm[3],
                         int i, sh_status *st)
{
    if (n < 3 || !v)
        return sh_status_set(st, SH_EINVAL, "wall %d: polygon with %d "
                             "vertices (at least 3)", i, n);
    for (int k = 0; k < 3 * n; k++)
        if (!isfinite(v[k]))
            return sh_status_set(st, SH_EINVAL,
                                 "wall %d: vertex %d not finite", i, k / 3);
    double nn[3], mean[3], size = 0;
    poly_normal(n, v, nn, mean);
    for (int k = 0; k < n; k++)
        for (int d = 0; d < 3; d++)
            size = fmax(size, fabs(v[3 * k + d] - mean[d]));
    double len = sqrt(dot3(nn, nn));
    if (!(size > 0) || !(len > 1e-12 * size * size))
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: degenerate polygon (zero area)", i);
    for (int k = 0; k < n; k++) {
        double dv[3] = {v[3 * k] - mean[0], v[3 * k + 1] - mean[1],
                        v[3 * k + 2] - mean[2]};
        double off = dot3(dv, nrm);
        if (fabs(off) > 1e-9 * size)
            return sh_status_set(st, SH_EINVAL,
                                 "wall %d: polygon not planar (vertex %d is "
                                 "%g m off its plane)",
                                 i, k, off);
    }
    for (int k = 0; k < n; k++) {
        const double *a = v + 3 * k, *b = v + 3 * ((k + 1) % n),
                     *c = v + 3 * ((k + 2) % n);
        double e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        double e2[3] = {c[0] - b[0], c[1] - b[1], c[2] - b[2]}, cr[3];
        cross3(e1, e2, cr);
        if (dot3(cr, nrm) < -1e-12 * size * size)
            return sh_status_set(st, SH_EINVAL,
                                 "wall %d: polygon not convex or not "
                                 "counter-clockwise about its normal (at "
                                 "vertex %d)",
                                 i, (k + 1) % n);
    }
    if (dot3(nn, nrm) <= 0)
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: normal opposite to the vertex order", i);
    return SH_OK;
}

static int check_wall(const sh_scene *sc, const sh_scene_wall *w, int i,
                      sh_status *st)
{
    if (w->kind != SH_SCENE_WALL_PLANE && w->kind != SH_SCENE_WALL_POLYGON)
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: kind %d unknown (0 plane, 1 polygon)", i,
                             w->kind);
    if (w->material < 0 || w->material >= sc->n_materials)
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: material index %d unknown (%d "
                             "materials)",
                             i, w->material, sc->n_materials);
    if (w->motion != SH_MOTION_FIXED && w->motion != SH_MOTION_PRESCRIBED)
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: motion %d not allowed for a wall (1 "
                             "fixed, 2 prescribed)",
                             i, w->motion);
    if (!fin3(w->vel) || !fin3(w->point) || !fin3(w->normal))
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: point, normal or velocity not finite",
                             i);
    if (w->motion == SH_MOTION_FIXED && (w->vel[0] || w->vel[1] || w->vel[2]))
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: fixed but velocity (%g %g %g) not zero",
                             i, w->vel[0], w->vel[1], w->vel[2]);
    double nl = sqrt(dot3(w->normal, w->normal));
    if (fabs(nl - 1) > 1e-9)
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: normal (%g %g %g) is not a unit vector "
                             "(length %.12g)",
                             i, w->normal[0], w->normal[1], w->normal[2], nl);
    if (w->group < 0 || w->group >= sc->n_groups)
        return sh_status_set(st, SH_EINVAL,
                             "wall %d: group %d unknown (%d groups)", i,
                             w->group, sc->n_groups);
    if (w->kind == SH_SCENE_WALL_POLYGON)
        return check_polygon(w->nvert, w->vert, w->normal, i, st);
    if (w->nvert != 0)
        return sh_status_set(st, SH_EINVAL, "wall %d: a plane with %d "
                             "vertices", i, w->nvert);
    return SH_OK;
}

static int check_run(const sh_run *r, sh_status *st)
{
    if (!r->present)
        return SH_OK;
    if (!isfinite(r->dt) || r->dt <= 0)
        return sh_status_set(st, SH_EINVAL, "run: time step dt %g is not "
                             "positive", r->dt);
    if (r->n_steps < 0)
        return sh_status_set(st, SH_EINVAL, "run: n_steps %ld is negative",
                             r->n_steps);
    if (r->output_every == 0 || r->output_every < -1)
        return sh_status_set(st, SH_EINVAL, "run: output_every %ld is not "
                             "positive", r->output_every);
    if (r->checkpoint_every == 0 || r->checkpoint_every < -1)
        return sh_status_set(st, SH_EINVAL, "run: checkpoint_every %ld is not "
                             "positive", r->checkpoint_every);
    if (r->has_gravity && !fin3(r->gravity))
        return sh_status_set(st, SH_EINVAL, "run: gravity not finite");
    if (!isnan(r->d_contact) && !(isfinite(r->d_contact) && r->d_contact > 0))
        return sh_status_set(st, SH_EINVAL, "run: d_contact %g is not "
                             "positive", r->d_contact);
    if (!isnan(r->d_overlap) && !(isfinite(r->d_overlap) && r->d_overlap > 0))
        return sh_status_set(st, SH_EINVAL, "run: d_overlap %g is not "
                             "positive", r->d_overlap);
    if (strcmp(r->solver, "cone") != 0 && strcmp(r->solver, "paper") != 0 &&
        strcmp(r->solver, "pgs") != 0 && strcmp(r->solver, "apgd") != 0)
        return sh_status_set(st, SH_EINVAL, "run: solver '%s' unknown (cone, "
                             "pgs, apgd, paper)", r->solver);
    if (!isfinite(r->newmark_gamma) || r->newmark_gamma <= 0 ||
        !isfinite(r->newmark_beta) || r->newmark_beta <= 0)
        return sh_status_set(st, SH_EINVAL,
                             "run: Newmark gamma %g / beta %g not positive",
                             r->newmark_gamma, r->newmark_beta);
    return SH_OK;
}

static int check_region(const sh_region *r, sh_status *st)
{
    if (r->kind == SH_REGION_NONE)
        return SH_OK;
    if (r->kind == SH_REGION_BOX) {
        for (int d = 0; d < 3; d++)
            if (!isfinite(r->lo[d]) || !isfinite(r->hi[d]) ||
                !(r->hi[d] > r->lo[d]))
                return sh_status_set(st, SH_EINVAL,
                                     "region: box side %c from %g to %g is "
                                     "empty or not finite",
                                     "xyz"[d], r->lo[d], r->hi[d]);
        return SH_OK;
    }
    if (r->kind == SH_REGION_CYLINDER) {
        if (!fin3(r->centre) || !isfinite(r->radius) || r->radius <= 0 ||
            !isfinite(r->height) || r->height <= 0)
            return sh_status_set(st, SH_EINVAL,
                                 "region: cylinder radius %g / height %g not "
                                 "positive",
                                 r->radius, r->height);
        return SH_OK;
    }
    return sh_status_set(st, SH_EINVAL, "region: kind %d unknown", r->kind);
}

int sh_scene_validate(const sh_scene *sc, sh_status *st)
{
    if (!sc)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_validate: NULL scene");
    int rc;
    for (int i = 0; i < sc->n_shapes; i++) {
        const sh_shape *s = sc->shapes[i];
        if (!s || !s->prepared)
            return sh_status_set(st, SH_EINVAL, "shape %d: missing or not "
                                 "prepared", i);
        if (!(s->mass.volume > 0))
            return sh_status_set(st, SH_EINVAL, "shape %d ('%s'): volume %g "
                                 "is not positive", i, s->name,
                                 s->mass.volume);
    }
    for (int i = 0; i < sc->n_materials; i++) {
        if ((rc = check_material(&sc->materials[i], i, st)))
            return rc;
        for (int j = 0; j < i; j++)
            if (strcmp(sc->materials[i].name, sc->materials[j].name) == 0)
                return sh_status_set(st, SH_EINVAL,
                                     "material %d: name '%s' already used by "
                                     "material %d",
                                     i, sc->materials[i].name, j);
    }
    for (int i = 0; i < sc->n_pairs; i++)
        if ((rc = check_pair(&sc->pairs[i], i, sc->n_materials, st)))
            return rc;
    for (int i = 0; i < sc->n_bodies; i++)
        if ((rc = check_body(sc, &sc->bodies[i], i, st)))
            return rc;
    for (int g = 0; g < sc->n_groups; g++) {
        const sh_wall_group *gr = &sc->groups[g];
        if (gr->first < 0 || gr->count < 0 ||
            gr->first + gr->count > sc->n_walls)
            return sh_status_set(st, SH_EINVAL,
                                 "wall group %d: walls %d..%d outside 0..%d",
                                 g, gr->first, gr->first + gr->count - 1,
                                 sc->n_walls - 1);
    }
    for (int i = 0; i < sc->n_walls; i++)
        if ((rc = check_wall(sc, &sc->walls[i], i, st)))
            return rc;
    if ((rc = check_region(&sc->region, st)))
        return rc;
    if ((rc = check_run(&sc->run, st)))
        return rc;
    sh_status_clear(st);
    return SH_OK;
}

/* ---- adders ----------------------------------------------------------------*/

int sh_scene_add_shape(sh_scene *sc, const sh_shape *s, int *index,
                       sh_status *st)
{
    if (!sc || !s)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_shape: NULL argument");
    if (!s->prepared)
        return sh_status_set(st, SH_EUSAGE, "shape '%s' is not prepared",
                             s->name);
    double rb;
    int rc = sh_shape_radius_bound(s, &rb, NULL, st);
    if (rc)
        return rc;
    int cap = sc->cap_shapes;
    if (grow((void **)&sc->shapes, &cap, sc->n_shapes + 1,
             sizeof *sc->shapes) < 0)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    int cap2 = sc->cap_shapes;
    if (grow((void **)&sc->r_bound, &cap2, sc->n_shapes + 1,
             sizeof *sc->r_bound) < 0)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    sc->cap_shapes = cap < cap2 ? cap : cap2;
    sh_shape *c = sh_shape_copy(s);
    if (!c)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    sc->shapes[sc->n_shapes] = c;
    sc->r_bound[sc->n_shapes] = rb;
    if (index)
        *index = sc->n_shapes;
    sc->n_shapes++;
    return SH_OK;
}

int sh_scene_find_shape(const sh_scene *sc, const char *name)
{
    for (int i = 0; sc && name && i < sc->n_shapes; i++)
        if (strcmp(sc->shapes[i]->name, name) == 0)
            return i;
    return -1;
}

int sh_scene_add_material(sh_scene *sc, const sh_material *m, int *index,
                          sh_status *st)
{
    if (!sc || !m)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_material: NULL");
    int rc = check_material(m, sc->n_materials, st);
    if (rc)
        return rc;
    if (memchr(m->name, 0, sizeof m->name) == NULL)
        return sh_status_set(st, SH_EINVAL, "material name too long");
    if (sh_scene_find_material(sc, m->name) >= 0)
        return sh_status_set(st, SH_EINVAL, "material '%s' defined twice",
                             m->name);
    if (grow((void **)&sc->materials, &sc->cap_materials, sc->n_materials + 1,
             sizeof *sc->materials) < 0)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    sc->materials[sc->n_materials] = *m;
    if (index)
        *index = sc->n_materials;
    sc->n_materials++;
    return SH_OK;
}

int sh_scene_find_material(const sh_scene *sc, const char *name)
{
    for (int i = 0; sc && name && i < sc->n_materials; i++)
        if (strcmp(sc->materials[i].name, name) == 0)
            return i;
    return -1;
}

int sh_scene_add_pair(sh_scene *sc, const sh_material_pair *p, sh_status *st)
{
    if (!sc || !p)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_pair: NULL");
    int rc = check_pair(p, sc->n_pairs, sc->n_materials, st);
    if (rc)
        return rc;
    if (grow((void **)&sc->pairs, &sc->cap_pairs, sc->n_pairs + 1,
             sizeof *sc->pairs) < 0)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    sc->pairs[sc->n_pairs++] = *p;
    return SH_OK;
}

void sh_scene_contact_params(const sh_scene *sc, int a, int b, double *mu,
                             double *cohesion)
{
    for (int i = sc->n_pairs - 1; i >= 0; i--) {
        const sh_material_pair *p = &sc->pairs[i];
        if ((p->a == a && p->b == b) || (p->a == b && p->b == a)) {
            if (mu)
                *mu = p->mu;
            if (cohesion)
                *cohesion = p->cohesion;
            return;
        }
    }
    const sh_material *ma = &sc->materials[a], *mb = &sc->materials[b];
    if (mu)
        *mu = fmin(ma->mu, mb->mu);
    if (cohesion)
        *cohesion = fmin(ma->cohesion, mb->cohesion);
}

int sh_scene_add_body(sh_scene *sc, const sh_body *b, int *index,
                      sh_status *st)
{
    if (!sc || !b)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_body: NULL");
    int rc = check_body(sc, b, sc->n_bodies, st);
    if (rc)
        return rc;
    if (grow((void **)&sc->bodies, &sc->cap_bodies, sc->n_bodies + 1,
             sizeof *sc->bodies) < 0)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    sc->bodies[sc->n_bodies] = *b;
    if (index)
        *index = sc->n_bodies;
    sc->n_bodies++;
    return SH_OK;
}

/* ---- walls -----------------------------------------------------------------*/

static int begin_group(sh_scene *sc, const char *kind, const char *desc,
                       sh_status *st)
{
    if (grow((void **)&sc->groups, &sc->cap_groups, sc->n_groups + 1,
             sizeof *sc->groups) < 0)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    sh_wall_group *g = &sc->groups[sc->n_groups];
    memset(g, 0, sizeof *g);
    snprintf(g->kind, sizeof g->kind, "%s", kind);
    snprintf(g->desc, sizeof g->desc, "%s", desc);
    g->first = sc->n_walls;
    g->count = 0;
    sc->n_groups++;
    return SH_OK;
}

/* undo a partially built group */
static void drop_group(sh_scene *sc)
{
    sh_wall_group *g = &sc->groups[sc->n_groups - 1];
    for (int i = g->first; i < sc->n_walls; i++)
        free(sc->walls[i].vert);
    sc->n_walls = g->first;
    sc->n_groups--;
}

static int push_wall(sh_scene *sc, const sh_scene_wall *w, sh_status *st)
{
    if (grow((void **)&sc->walls, &sc->cap_walls, sc->n_walls + 1,
             sizeof *sc->walls) < 0)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    sc->walls[sc->n_walls++] = *w;
    sc->groups[sc->n_groups - 1].count++;
    return SH_OK;
}

static int mat_ok(const sh_scene *sc, int material, sh_status *st)
{
    if (material < 0 || material >= sc->n_materials)
        return sh_status_set(st, SH_EINVAL,
                             "wall material index %d unknown (%d materials)",
                             material, sc->n_materials);
    return SH_OK;
}

static int add_polygon_prim(sh_scene *sc, int n, const double *vert,
                            int material, sh_status *st)
{
    sh_scene_wall w;
    memset(&w, 0, sizeof w);
    w.kind = SH_SCENE_WALL_POLYGON;
    w.material = material;
    w.motion = SH_MOTION_FIXED;
    w.group = sc->n_groups - 1;
    if (n < 3 || !vert)
        return sh_status_set(st, SH_EINVAL, "wall %d: polygon with %d "
                             "vertices (at least 3)", sc->n_walls, n);
    for (int k = 0; k < 3 * n; k++)
        if (!isfinite(vert[k]))
            return sh_status_set(st, SH_EINVAL, "wall %d: vertex %d not "
                                 "finite", sc->n_walls, k / 3);
    double nn[3];
    poly_normal(n, vert, nn, w.point);
    double len = sqrt(dot3(nn, nn));
    if (!(len > 0))
        return sh_status_set(st, SH_EINVAL, "wall %d: degenerate polygon "
                             "(zero area)", sc->n_walls);
    for (int d = 0; d < 3; d++)
        w.normal[d] = nn[d] / len;
    int rc = check_polygon(n, vert, w.normal, sc->n_walls, st);
    if (rc)
        return rc;
    w.nvert = n;
    if (!(w.vert = malloc(sizeof(double) * 3 * (size_t)n)))
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    memcpy(w.vert, vert, sizeof(double) * 3 * (size_t)n);
    if ((rc = push_wall(sc, &w, st))) {
        free(w.vert);
        return rc;
    }
    return SH_OK;
}

int sh_scene_add_plane(sh_scene *sc, const double point[3],
                       const double normal[3], int material, sh_status *st)
{
    if (!sc || !point || !normal)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_plane: NULL");
    int rc = mat_ok(sc, material, st);
    if (rc)
        return rc;
    double len = sqrt(dot3(normal, normal));
    if (!fin3(point) || !fin3(normal) || !(len > 0))
        return sh_status_set(st, SH_EINVAL,
                             "plane: point (%g %g %g) / normal (%g %g %g) not "
                             "finite or zero",
                             point[0], point[1], point[2], normal[0],
                             normal[1], normal[2]);
    char desc[160];
    snprintf(desc, sizeof desc, "plane through (%g %g %g) normal (%g %g %g)",
             point[0], point[1], point[2], normal[0] / len, normal[1] / len,
             normal[2] / len);
    if ((rc = begin_group(sc, "plane", desc, st)))
        return rc;
    sh_scene_wall w;
    memset(&w, 0, sizeof w);
    w.kind = SH_SCENE_WALL_PLANE;
    w.material = material;
    w.motion = SH_MOTION_FIXED;
    w.group = sc->n_groups - 1;
    for (int d = 0; d < 3; d++) {
        w.point[d] = point[d];
        w.normal[d] = normal[d] / len;
    }
    if ((rc = push_wall(sc, &w, st))) {
        drop_group(sc);
        return rc;
    }
    return SH_OK;
}

int sh_scene_add_polygon(sh_scene *sc, int n, const double *vert,
                         int material, sh_status *st)
{
    if (!sc)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_polygon: NULL");
    int rc = mat_ok(sc, material, st);
    if (rc)
        return rc;
    char desc[160];
    snprintf(desc, sizeof desc, "polygon with %d vertices", n);
    if ((rc = begin_group(sc, "polygon", desc, st)))
        return rc;
    if ((rc = add_polygon_prim(sc, n, vert, material, st))) {
        drop_group(sc);
        return rc;
    }
    return SH_OK;
}

int sh_scene_add_mesh(sh_scene *sc, int nv, const double *v, int nt,
                      const int *tri, int flip, int material,
                      const char *desc, int *skipped, sh_status *st)
{
    if (!sc || (nv > 0 && !v) || (nt > 0 && !tri))
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_mesh: NULL");
    if (skipped)
        *skipped = 0;
    int rc = mat_ok(sc, material, st);
    if (rc)
        return rc;
    if (nt < 1)
        return sh_status_set(st, SH_EINVAL, "mesh wall: no triangles");
    for (int i = 0; i < 3 * nv; i++)
        if (!isfinite(v[i]))
            return sh_status_set(st, SH_EINVAL, "mesh wall: vertex %d is not "
                                 "finite", i / 3);
    char d[160];
    snprintf(d, sizeof d, "%s", desc ? desc : "triangle mesh");
    if ((rc = begin_group(sc, "mesh", d, st)))
        return rc;
    int skip = 0;
    for (int k = 0; k < nt; k++) {
        int a = tri[3 * k], b = tri[3 * k + (flip ? 2 : 1)],
            c = tri[3 * k + (flip ? 1 : 2)];
        if (a < 0 || b < 0 || c < 0 || a >= nv || b >= nv || c >= nv) {
            drop_group(sc);
            return sh_status_set(st, SH_EINVAL, "mesh wall: triangle %d has "
                                 "vertex index outside 0..%d", k, nv - 1);
        }
        double t[9];
        memcpy(t, v + 3 * (size_t)a, 3 * sizeof(double));
        memcpy(t + 3, v + 3 * (size_t)b, 3 * sizeof(double));
        memcpy(t + 6, v + 3 * (size_t)c, 3 * sizeof(double));
        double e1[3], e2[3], cr[3], l2 = 0;
        for (int q = 0; q < 3; q++) {
            e1[q] = t[3 + q] - t[q];
            e2[q] = t[6 + q] - t[q];
            l2 = fmax(l2, fmax(e1[q] * e1[q], e2[q] * e2[q]));
        }
        cr[0] = e1[1] * e2[2] - e1[2] * e2[1];
        cr[1] = e1[2] * e2[0] - e1[0] * e2[2];
        cr[2] = e1[0] * e2[1] - e1[1] * e2[0];
        double ar = sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]);
        if (!(ar > 1e-12 * l2)) {
            skip++;
            continue;
        }
        if ((rc = add_polygon_prim(sc, 3, t, material, st))) {
            drop_group(sc);
            return rc;
        }
    }
    if (skipped)
        *skipped = skip;
    if (sc->groups[sc->n_groups - 1].count == 0) {
        drop_group(sc);
        return sh_status_set(st, SH_EINVAL, "mesh wall: every triangle has "
                             "zero area");
    }
    return SH_OK;
}

int sh_scene_add_box(sh_scene *sc, const double c[3], const double L[3],
                     int open_top, int material, sh_status *st)
{
    if (!sc || !c || !L)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_box: NULL");
    int rc = mat_ok(sc, material, st);
    if (rc)
        return rc;
    if (!fin3(c) || !fin3(L) || !(L[0] > 0 && L[1] > 0 && L[2] > 0))
        return sh_status_set(st, SH_EINVAL,
                             "box: size %g x %g x %g is not positive", L[0],
                             L[1], L[2]);
    char desc[160];
    snprintf(desc, sizeof desc, "box %g x %g x %g m centre (%g %g %g)%s",
             L[0], L[1], L[2], c[0], c[1], c[2], open_top ? ", open top" : "");
    if ((rc = begin_group(sc, "box", desc, st)))
        return rc;
    double lo[3], hi[3];
    for (int d = 0; d < 3; d++) {
        lo[d] = c[d] - L[d] / 2;
        hi[d] = c[d] + L[d] / 2;
    }
    /* each face counter-clockwise seen from inside (normal inward) */
    for (int axis = 0; axis < 3; axis++)
        for (int side = 0; side < 2; side++) {
            if (open_top && axis == 2 && side == 1)
                continue;
            int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
            double v[12];
            double u1[4] = {lo[a1], hi[a1], hi[a1], lo[a1]};
            double u2[4] = {lo[a2], lo[a2], hi[a2], hi[a2]};
            for (int k = 0; k < 4; k++) {
                int kk = side == 0 ? k : 3 - k;
                v[3 * k + axis] = side == 0 ? lo[axis] : hi[axis];
                v[3 * k + a1] = u1[kk];
                v[3 * k + a2] = u2[kk];
            }
            /* (a1, a2) counter-clockwise has normal +axis: right for the
             * low face (inward = +axis), reversed for the high face */
            if ((rc = add_polygon_prim(sc, 4, v, material, st))) {
                drop_group(sc);
                return rc;
            }
        }
    return SH_OK;
}

int sh_scene_add_hourglass(sh_scene *sc, const double base[3], double top,
                           double bottom, double height, int material,
                           sh_status *st)
{
    if (!sc || !base)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_add_hourglass: NULL");
    int rc = mat_ok(sc, material, st);
    if (rc)
        return rc;
    if (!fin3(base) || !isfinite(top) || !isfinite(bottom) ||
        !isfinite(height) || !(top > 0) || !(bottom > 0) || !(height > 0))
        return sh_status_set(st, SH_EINVAL,
                             "hourglass: top edge %g, bottom edge %g, height "
                             "%g must be positive",
                             top, bottom, height);
    if (top == bottom)
        return sh_status_set(st, SH_EINVAL,
                             "hourglass: top and bottom edges are equal (%g): "
                             "use a box",
                             top);
    char desc[160];
    snprintf(desc, sizeof desc,
             "hourglass top edge %g m, bottom edge %g m, height %g m, base "
             "centre (%g %g %g), open top and bottom",
             top, bottom, height, base[0], base[1], base[2]);
    if ((rc = begin_group(sc, "hourglass", desc, st)))
        return rc;
    double b = bottom / 2, t = top / 2, z0 = base[2], z1 = base[2] + height;
    /* corners counter-clockwise about +z, bottom then top */
    double cx[4] = {-1, 1, 1, -1}, cy[4] = {-1, -1, 1, 1};
    for (int k = 0; k < 4; k++) {
        int k2 = (k + 1) % 4;
        /* trapezoid: bottom k, bottom k2, top k2, top k has its normal
         * outward; reverse for inward */
        double v[12] = {
            base[0] + t * cx[k], base[1] + t * cy[k], z1,
            base[0] + t * cx[k2], base[1] + t * cy[k2], z1,
            base[0] + b * cx[k2], base[1] + b * cy[k2], z0,
            base[0] + b * cx[k], base[1] + b * cy[k], z0,
        };
        if ((rc = add_polygon_prim(sc, 4, v, material, st))) {
            drop_group(sc);
            return rc;
        }
    }
    /* check: normals point towards the axis */
    for (int i = sc->groups[sc->n_groups - 1].first; i < sc->n_walls; i++) {
        const sh_scene_wall *w = &sc->walls[i];
        double to_axis[3] = {base[0] - w->point[0], base[1] - w->point[1], 0};
        if (dot3(to_axis, w->normal) <= 0) {
            drop_group(sc);
            return sh_status_set(st, SH_EINVAL, "hourglass: internal error "
                                 "(outward normal)");
        }
    }
    return SH_OK;
}

int sh_scene_set_group_velocity(sh_scene *sc, int g, const double vel[3],
                                sh_status *st)
{
    if (!sc || !vel || g < 0 || g >= sc->n_groups)
        return sh_status_set(st, SH_EUSAGE, "wall group %d unknown", g);
    if (!fin3(vel))
        return sh_status_set(st, SH_EINVAL, "wall group %d: velocity not "
                             "finite", g);
    const sh_wall_group *gr = &sc->groups[g];
    int moving = vel[0] != 0 || vel[1] != 0 || vel[2] != 0;
    for (int i = gr->first; i < gr->first + gr->count; i++) {
        sh_scene_wall *w = &sc->walls[i];
        w->motion = moving ? SH_MOTION_PRESCRIBED : SH_MOTION_FIXED;
        for (int d = 0; d < 3; d++)
            w->vel[d] = vel[d];
    }
    return SH_OK;
}

/* ---- summaries -------------------------------------------------------------*/

double sh_scene_body_volume(const sh_scene *sc, int i)
{
    const sh_body *b = &sc->bodies[i];
    double s = b->pose.scale;
    return s * s * s * sc->shapes[b->shape]->mass.volume;
}

double sh_scene_solids_volume(const sh_scene *sc)
{
    double v = 0;
    for (int i = 0; i < sc->n_bodies; i++)
        v += sh_scene_body_volume(sc, i);
    return v;
}

void sh_scene_body_bbox(const sh_scene *sc, int i, double bb[6])
{
    const sh_body *b = &sc->bodies[i];
    double r = b->pose.scale * sc->r_bound[b->shape];
    for (int d = 0; d < 3; d++) {
        bb[2 * d] = b->pose.pos[d] - r;
        bb[2 * d + 1] = b->pose.pos[d] + r;
    }
}

void sh_scene_bbox(const sh_scene *sc, int walls, double bb[6])
{
    for (int d = 0; d < 3; d++) {
        bb[2 * d] = INFINITY;
        bb[2 * d + 1] = -INFINITY;
    }
    for (int i = 0; i < sc->n_bodies; i++) {
        double b[6];
        sh_scene_body_bbox(sc, i, b);
        for (int d = 0; d < 3; d++) {
            bb[2 * d] = fmin(bb[2 * d], b[2 * d]);
            bb[2 * d + 1] = fmax(bb[2 * d + 1], b[2 * d + 1]);
        }
    }
    for (int i = 0; walls && i < sc->n_walls; i++) {
        const sh_scene_wall *w = &sc->walls[i];
        for (int k = 0; k < w->nvert; k++)
            for (int d = 0; d < 3; d++) {
                bb[2 * d] = fmin(bb[2 * d], w->vert[3 * k + d]);
                bb[2 * d + 1] = fmax(bb[2 * d + 1], w->vert[3 * k + d]);
            }
    }
}

/* ---- HDF5 helpers (the rest are in lib/h5util.c) -------------------------*/

static int write_idset(hid_t loc, const char *name, int rank,
                       const hsize_t *dims, const int *data)
{
    return h5u_write_dset(loc, name, rank, dims, H5T_STD_I32LE,
                          H5T_NATIVE_INT, data);
}

/* 1-D dataset of n variable-length UTF-8 strings */
static int write_sdset(hid_t loc, const char *name, int n,
                       const char *const *s)
{
    hid_t t = -1;
    int ok = -1;
    hsize_t dim = (hsize_t)n;
    if ((t = H5Tcopy(H5T_C_S1)) >= 0 && H5Tset_size(t, H5T_VARIABLE) >= 0 &&
        H5Tset_cset(t, H5T_CSET_UTF8) >= 0)
        ok = h5u_write_dset(loc, name, 1, &dim, t, t, s);
    h5u_close_id(&t, H5Tclose);
    return ok;
}

/* ---- writing ---------------------------------------------------------------*/

static int write_shape_group(hid_t gsh, int i, const sh_shape *s)
{
    char nm[32];
    snprintf(nm, sizeof nm, "%d", i);
    hid_t g = h5u_make_group(gsh, nm), gm = -1;
    int ok = 0;
    hsize_t dims[2] = {3, (hsize_t)s->nc}, d3 = 3, d33[2] = {3, 3}, d6 = 6;
    const sh_mass *m = &s->mass;
    if (g >= 0 && h5u_write_int_attr(g, "degree", s->N) >= 0 &&
        h5u_write_str_attr(g, "name", s->name) >= 0 &&
        h5u_write_str_attr(g, "length_unit", s->length_unit) >= 0 &&
        h5u_write_str_attr(g, "source", s->source ? s->source : "") >= 0 &&
        h5u_write_dbl_dset(g, "coef", 2, dims, s->coef) >= 0 &&
        h5u_write_dbl_dset(g, "coef_chart2", 2, dims, s->coef2) >= 0 &&
        (gm = h5u_make_group(g, "mass")) >= 0 &&
        h5u_write_str_attr(gm, "description",
                       "unit density, body frame, shape length unit; "
                       "informational, recomputed from coef on reading") >= 0 &&
        h5u_write_dbl_dset(gm, "volume", 0, NULL, &m->volume) >= 0 &&
        h5u_write_dbl_dset(gm, "centroid", 1, &d3, m->centroid) >= 0 &&
        h5u_write_dbl_dset(gm, "inertia", 2, d33, m->inertia) >= 0 &&
        h5u_write_dbl_dset(gm, "area", 0, NULL, &m->area) >= 0 &&
        h5u_write_dbl_dset(gm, "bbox", 1, &d6, m->bbox) >= 0 &&
        h5u_write_dbl_dset(gm, "r_min", 0, NULL, &m->r_min) >= 0 &&
        h5u_write_dbl_dset(gm, "r_max", 0, NULL, &m->r_max) >= 0 &&
        h5u_write_dbl_dset(gm, "esd", 0, NULL, &m->esd) >= 0)
        ok = 1;
    h5u_close_id(&gm, H5Gclose);
    h5u_close_id(&g, H5Gclose);
    return ok ? 0 : -1;
}

static const char *const MOTION_NAMES = "0 free, 1 fixed, 2 prescribed";

static int write_contents(hid_t fid, const sh_scene *sc)
{
    hid_t g = -1, g2 = -1;
    int n, ok = 0;
    int *iv = NULL;
    double *dv = NULL;
    const char **sv = NULL;
    size_t big = (size_t)(sc->n_bodies > sc->n_walls ? sc->n_bodies
                                                      : sc->n_walls) + 8;
    if (sc->n_materials > (int)big)
        big = (size_t)sc->n_materials + 8;
    if (sc->n_pairs > (int)big)
        big = (size_t)sc->n_pairs + 8;
    if (sc->n_groups > (int)big)
        big = (size_t)sc->n_groups + 8;
    size_t nv = 0;
    for (int i = 0; i < sc->n_walls; i++)
        nv += (size_t)sc->walls[i].nvert;
    iv = malloc(sizeof(int) * (2 * big + 2));
    dv = malloc(sizeof(double) * (4 * big + 3 * nv + 8));
    sv = malloc(sizeof(char *) * big);
    if (!iv || !dv || !sv)
        goto done;
    /* shapes */
    if ((g = h5u_make_group(fid, "shapes")) < 0)
        goto done;
    for (int i = 0; i < sc->n_shapes; i++)
        if (write_shape_group(g, i, sc->shapes[i]) < 0)
            goto done;
    h5u_close_id(&g, H5Gclose);
    /* materials */
    if ((n = sc->n_materials) > 0) {
        hsize_t dn = (hsize_t)n;
        if ((g = h5u_make_group(fid, "materials")) < 0 ||
            h5u_write_str_attr(g, "contact_rule", CONTACT_RULE) < 0)
            goto done;
        for (int i = 0; i < n; i++)
            sv[i] = sc->materials[i].name;
        if (write_sdset(g, "name", n, sv) < 0)
            goto done;
        for (int i = 0; i < n; i++)
            dv[i] = sc->materials[i].density;
        if (h5u_write_dbl_dset(g, "density", 1, &dn, dv) < 0)
            goto done;
        for (int i = 0; i < n; i++)
            dv[i] = sc->materials[i].mu;
        if (h5u_write_dbl_dset(g, "mu", 1, &dn, dv) < 0)
            goto done;
        for (int i = 0; i < n; i++)
            dv[i] = sc->materials[i].cohesion;
        if (h5u_write_dbl_dset(g, "cohesion", 1, &dn, dv) < 0)
            goto done;
        if (sc->n_pairs > 0) {
            int p = sc->n_pairs;
            hsize_t dp = (hsize_t)p, dp2[2] = {(hsize_t)p, 2};
            if ((g2 = h5u_make_group(g, "pairs")) < 0)
                goto done;
            for (int i = 0; i < p; i++) {
                iv[2 * i] = sc->pairs[i].a;
                iv[2 * i + 1] = sc->pairs[i].b;
            }
            if (write_idset(g2, "materials", 2, dp2, iv) < 0)
                goto done;
            for (int i = 0; i < p; i++)
                dv[i] = sc->pairs[i].mu;
            if (h5u_write_dbl_dset(g2, "mu", 1, &dp, dv) < 0)
                goto done;
            for (int i = 0; i < p; i++)
                dv[i] = sc->pairs[i].cohesion;
            if (h5u_write_dbl_dset(g2, "cohesion", 1, &dp, dv) < 0)
                goto done;
            h5u_close_id(&g2, H5Gclose);
        }
        h5u_close_id(&g, H5Gclose);
    }
    /* bodies */
    if ((n = sc->n_bodies) > 0) {
        hsize_t dn = (hsize_t)n, d3[2] = {(hsize_t)n, 3}, d4[2] = {(hsize_t)n, 4};
        double *big3 = malloc(sizeof(double) * 4 * (size_t)n);
        int okb = 0;
        if (!big3)
            goto done;
        if ((g = h5u_make_group(fid, "bodies")) >= 0 &&
            h5u_write_str_attr(g, "pose", POSE_DESC) >= 0 &&
            h5u_write_str_attr(g, "motion_codes", MOTION_NAMES) >= 0) {
            okb = 1;
            int *ib = (int *)malloc(sizeof(int) * (size_t)n);
            if (!ib)
                okb = 0;
            for (int f = 0; okb && f < 3; f++) {
                for (int i = 0; i < n; i++)
                    ib[i] = f == 0 ? sc->bodies[i].shape
                            : f == 1 ? sc->bodies[i].material
                                     : sc->bodies[i].motion;
                if (write_idset(g, f == 0 ? "shape" : f == 1 ? "material"
                                                             : "motion",
                                1, &dn, ib) < 0)
                    okb = 0;
            }
            free(ib);
            for (int f = 0; okb && f < 3; f++) {
                for (int i = 0; i < n; i++)
                    for (int d = 0; d < 3; d++)
                        big3[3 * i + d] = f == 0   ? sc->bodies[i].pose.pos[d]
                                          : f == 1 ? sc->bodies[i].vel[d]
                                                   : sc->bodies[i].omega[d];
                if (h5u_write_dbl_dset(g, f == 0   ? "position"
                                          : f == 1 ? "velocity"
                                                   : "angular_velocity",
                                       2, d3, big3) < 0)
                    okb = 0;
            }
            if (okb) {
                for (int i = 0; i < n; i++)
                    for (int d = 0; d < 4; d++)
                        big3[4 * i + d] = sc->bodies[i].pose.q[d];
                if (h5u_write_dbl_dset(g, "quaternion", 2, d4, big3) < 0)
                    okb = 0;
            }
            if (okb) {
                for (int i = 0; i < n; i++)
                    big3[i] = sc->bodies[i].pose.scale;
                if (h5u_write_dbl_dset(g, "scale", 1, &dn, big3) < 0)
                    okb = 0;
            }
        }
        free(big3);
        if (!okb)
            goto done;
        h5u_close_id(&g, H5Gclose);
    }
    /* walls */
    if ((n = sc->n_walls) > 0) {
        hsize_t dn = (hsize_t)n, d3[2] = {(hsize_t)n, 3}, dn1 = (hsize_t)n + 1,
                dv3[2] = {(hsize_t)nv, 3};
        if ((g = h5u_make_group(fid, "walls")) < 0 ||
            h5u_write_str_attr(g, "convention", WALL_DESC) < 0 ||
            h5u_write_str_attr(g, "kind_codes", "0 plane, 1 polygon") < 0 ||
            h5u_write_str_attr(g, "motion_codes", "1 fixed, 2 prescribed") < 0)
            goto done;
        const char *inames[4] = {"kind", "material", "motion", "group"};
        for (int f = 0; f < 4; f++) {
            for (int i = 0; i < n; i++) {
                const sh_scene_wall *w = &sc->walls[i];
                iv[i] = f == 0 ? w->kind : f == 1 ? w->material
                        : f == 2 ? w->motion : w->group;
            }
            if (write_idset(g, inames[f], 1, &dn, iv) < 0)
                goto done;
        }
        const char *dnames[3] = {"point", "normal", "velocity"};
        for (int f = 0; f < 3; f++) {
            for (int i = 0; i < n; i++)
                for (int d = 0; d < 3; d++)
                    dv[3 * i + d] = f == 0   ? sc->walls[i].point[d]
                                    : f == 1 ? sc->walls[i].normal[d]
                                             : sc->walls[i].vel[d];
            if (h5u_write_dbl_dset(g, dnames[f], 2, d3, dv) < 0)
                goto done;
        }
        iv[0] = 0;
        for (int i = 0; i < n; i++)
            iv[i + 1] = iv[i] + sc->walls[i].nvert;
        if (write_idset(g, "vertex_offset", 1, &dn1, iv) < 0)
            goto done;
        size_t k = 0;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < 3 * sc->walls[i].nvert; j++)
                dv[k++] = sc->walls[i].vert[j];
        if (nv > 0 && h5u_write_dbl_dset(g, "vertices", 2, dv3, dv) < 0)
            goto done;
        int ng = sc->n_groups;
        hsize_t dg = (hsize_t)ng;
        if ((g2 = h5u_make_group(g, "groups")) < 0)
            goto done;
        for (int i = 0; i < ng; i++)
            sv[i] = sc->groups[i].kind;
        if (write_sdset(g2, "kind", ng, sv) < 0)
            goto done;
        for (int i = 0; i < ng; i++)
            sv[i] = sc->groups[i].desc;
        if (write_sdset(g2, "description", ng, sv) < 0)
            goto done;
        for (int i = 0; i < ng; i++) {
            iv[2 * i] = sc->groups[i].first;
            iv[2 * i + 1] = sc->groups[i].count;
        }
        hsize_t dg2[2] = {dg, 2};
        if (write_idset(g2, "walls", 2, dg2, iv) < 0)
            goto done;
        h5u_close_id(&g2, H5Gclose);
        h5u_close_id(&g, H5Gclose);
    }
    /* region */
    if (sc->region.kind != SH_REGION_NONE) {
        const sh_region *r = &sc->region;
        if ((g = h5u_make_group(fid, "region")) < 0)
            goto done;
        if (r->kind == SH_REGION_BOX) {
            if (h5u_write_str_attr(g, "kind", "box") < 0 ||
                h5u_write_dbl_attr(g, "lo", 3, r->lo) < 0 ||
                h5u_write_dbl_attr(g, "hi", 3, r->hi) < 0)
                goto done;
        } else if (h5u_write_str_attr(g, "kind", "cylinder") < 0 ||
                   h5u_write_dbl_attr(g, "centre", 3, r->centre) < 0 ||
                   h5u_write_dbl_attr(g, "radius", 0, &r->radius) < 0 ||
                   h5u_write_dbl_attr(g, "height", 0, &r->height) < 0)
            goto done;
        h5u_close_id(&g, H5Gclose);
    }
    /* run settings */
    if (sc->run.present) {
        const sh_run *r = &sc->run;
        if ((g = h5u_make_group(fid, "run")) < 0 ||
            h5u_write_dbl_attr(g, "dt", 0, &r->dt) < 0 ||
            h5u_write_int64_attr(g, "n_steps", r->n_steps) < 0 ||
            h5u_write_str_attr(g, "solver", r->solver) < 0 ||
            h5u_write_dbl_attr(g, "newmark_gamma", 0, &r->newmark_gamma) < 0 ||
            h5u_write_dbl_attr(g, "newmark_beta", 0, &r->newmark_beta) < 0)
            goto done;
        if (r->has_gravity &&
            h5u_write_dbl_attr(g, "gravity", 3, r->gravity) < 0)
            goto done;
        if (r->output_every > 0 &&
            h5u_write_int64_attr(g, "output_every", r->output_every) < 0)
            goto done;
        if (r->checkpoint_every > 0 &&
            h5u_write_int64_attr(g, "checkpoint_every",
                                 r->checkpoint_every) < 0)
            goto done;
        if (!isnan(r->d_contact) &&
            h5u_write_dbl_attr(g, "d_contact", 0, &r->d_contact) < 0)
            goto done;
        if (!isnan(r->d_overlap) &&
            h5u_write_dbl_attr(g, "d_overlap", 0, &r->d_overlap) < 0)
            goto done;
        h5u_close_id(&g, H5Gclose);
    }
    ok = 1;
done:
    h5u_close_id(&g2, H5Gclose);
    h5u_close_id(&g, H5Gclose);
    free(iv);
    free(dv);
    free(sv);
    return ok ? 0 : -1;
}

int sh_scene_write(const char *path, const sh_scene *sc,
                   const sh_provenance *prov, sh_status *st)
{
    sh_init();
    if (!path || !*path || !sc)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_write: NULL argument");
    sh_status vs;
    sh_status_clear(&vs);
    if (sh_scene_validate(sc, &vs) != SH_OK)
        return sh_status_set(st, vs.code, "%s: not written: %s", path, vs.msg);
    char *hist = h5u_make_history(prov ? prov->history : NULL,
                                  prov ? prov->command_line : NULL);
    size_t tl = strlen(path) + 64;
    char *tmp = malloc(tl);
    int rc = SH_OK;
    if (!hist || !tmp) {
        free(hist);
        free(tmp);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    static unsigned counter = 0;
    hid_t fid = -1;
    for (int attempt = 0; attempt < 100 && fid < 0; attempt++) {
        unsigned c;
        #pragma omp atomic capture
        c = counter++;
        snprintf(tmp, tl, "%s.tmp.%ld.%u", path, (long)getpid(), c);
        if (access(tmp, F_OK) == 0)
            continue;
        fid = H5Fcreate(tmp, H5F_ACC_EXCL, H5P_DEFAULT, H5P_DEFAULT);
        if (fid < 0) {
            if (access(tmp, F_OK) == 0)
                continue;
            char dir[4096], why[200];
            h5u_reason(why, sizeof why);
            h5u_dir_of(path, dir, sizeof dir);
            if (access(dir, W_OK | X_OK) != 0)
                rc = sh_status_set(st, SH_EIO, "%s: cannot create: %s: %s",
                                   path, dir, strerror(errno));
            else
                rc = sh_status_set(st, SH_EIO, "%s: cannot create (HDF5: %s)",
                                   path, why);
            free(hist);
            free(tmp);
            return rc;
        }
    }
    if (fid < 0) {
        free(hist);
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: cannot create a temporary file",
                             path);
    }
    char creator[64];
    snprintf(creator, sizeof creator, "shdda %s", sh_version());
    if (h5u_write_str_attr(fid, "format", SH_SCENE_FORMAT) < 0 ||
        h5u_write_int_attr(fid, "format_version", SH_SCENE_FORMAT_VERSION) < 0 ||
        h5u_write_str_attr(fid, "sh_convention", SH_CONVENTION) < 0 ||
        h5u_write_str_attr(fid, "coef_ordering", COEF_ORDERING) < 0 ||
        h5u_write_str_attr(fid, "length_unit", "m") < 0 ||
        h5u_write_str_attr(fid, "mass_unit", "kg") < 0 ||
        h5u_write_str_attr(fid, "time_unit", "s") < 0 ||
        h5u_write_str_attr(fid, "history", hist) < 0 ||
        h5u_write_str_attr(fid, "creator", creator) < 0 ||
        h5u_write_str_attr(fid, "inputs",
                       prov && prov->inputs ? prov->inputs : "") < 0 ||
        write_contents(fid, sc) < 0)
        goto fail;
    {
        herr_t e = H5Fclose(fid);
        fid = -1;
        if (e < 0)
            goto fail;
    }
    if (rename(tmp, path) != 0) {
        rc = sh_status_set(st, SH_EIO, "%s: cannot rename %s into place: %s",
                           path, tmp, strerror(errno));
        unlink(tmp);
        free(hist);
        free(tmp);
        return rc;
    }
    free(hist);
    free(tmp);
    sh_status_clear(st);
    return SH_OK;
fail: {
        char why[200];
        h5u_reason(why, sizeof why);
        if (fid >= 0)
            H5Fclose(fid);
        unlink(tmp);
        rc = sh_status_set(st, SH_EIO, "%s: cannot write the scene (HDF5: %s)",
                           path, why);
        free(hist);
        free(tmp);
        return rc;
    }
}

/* ---- reading ---------------------------------------------------------------*/

typedef struct rctx {
    const char *path;
    sh_status *st;
    char why[200];      /* h5u_reason() */
    sh_status ae;       /* the h5u_read_*_attr() failures */
} rctx;

/* dataset `name` in g with rank and dims; dims[0] = n rows (checked if
 * n >= 0; filled if n < 0 via *rows); cols (0: rank 1).  Reads as doubles
 * or ints.  Returns 0, or an SH_* code with a message. */
static int read_arr(rctx *c, hid_t g, const char *gname, const char *name,
                    long n, int cols, int as_int, void *out, long *rows,
                    int optional)
{
    htri_t ex = H5Lexists(g, name, H5P_DEFAULT);
    if (ex <= 0) {
        if (optional)
            return -1;
        return sh_status_set(c->st, SH_EFORMAT, "%s: no dataset %s/%s",
                             c->path, gname, name);
    }
    hid_t d = H5Dopen2(g, name, H5P_DEFAULT), t = -1, sp = -1;
    int rc = SH_OK;
    if (d < 0 || (t = H5Dget_type(d)) < 0 || (sp = H5Dget_space(d)) < 0) {
        rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s/%s is not a readable "
                           "dataset", c->path, gname, name);
        goto done;
    }
    H5T_class_t cl = H5Tget_class(t);
    if (cl != H5T_INTEGER && (as_int || cl != H5T_FLOAT)) {
        rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s/%s is not %s", c->path,
                           gname, name, as_int ? "integer" : "numeric");
        goto done;
    }
    int rank = H5Sget_simple_extent_ndims(sp);
    hsize_t dims[H5S_MAX_RANK];
    int want = cols ? 2 : 1;
    if (rank != want || H5Sget_simple_extent_dims(sp, dims, NULL) != want ||
        (n >= 0 && dims[0] != (hsize_t)n) ||
        (cols && dims[1] != (hsize_t)cols)) {
        rc = sh_status_set(c->st, SH_EFORMAT,
                           "%s: %s/%s has rank %d, shape %llu x %llu; "
                           "expected %ld x %d",
                           c->path, gname, name, rank,
                           rank >= 1 ? (unsigned long long)dims[0] : 0ULL,
                           rank >= 2 ? (unsigned long long)dims[1] : 1ULL, n,
                           cols ? cols : 1);
        goto done;
    }
    if (rows)
        *rows = (long)dims[0];
    if (out && dims[0] > 0 &&
        H5Dread(d, as_int ? H5T_NATIVE_INT : H5T_NATIVE_DOUBLE, H5S_ALL,
                H5S_ALL, H5P_DEFAULT, out) < 0) {
        h5u_reason(c->why, sizeof c->why);
        rc = sh_status_set(c->st, SH_EFORMAT,
                           "%s: %s/%s cannot be read (HDF5: %s)", c->path,
                           gname, name, c->why);
    }
    if (!as_int && out && rc == SH_OK) {
        size_t cnt = (size_t)dims[0] * (size_t)(cols ? cols : 1);
        for (size_t k = 0; k < cnt; k++)
            if (!isfinite(((double *)out)[k])) {
                rc = sh_status_set(c->st, SH_EINVAL,
                                   "%s: %s/%s: row %zu: %s value", c->path,
                                   gname, name, k / (size_t)(cols ? cols : 1),
                                   isnan(((double *)out)[k]) ? "NaN"
                                                             : "infinite");
                break;
            }
    }
done:
    h5u_close_id(&sp, H5Sclose);
    h5u_close_id(&t, H5Tclose);
    h5u_close_id(&d, H5Dclose);
    return rc;
}

/* size of a 1-D or 2-D dataset's first dimension, -1 if absent */
static long arr_rows(hid_t g, const char *name)
{
    if (H5Lexists(g, name, H5P_DEFAULT) <= 0)
        return -1;
    hid_t d = H5Dopen2(g, name, H5P_DEFAULT), sp = -1;
    long r = -1;
    hsize_t dims[H5S_MAX_RANK];
    if (d >= 0 && (sp = H5Dget_space(d)) >= 0 &&
        H5Sget_simple_extent_ndims(sp) >= 1 &&
        H5Sget_simple_extent_dims(sp, dims, NULL) >= 1)
        r = (long)dims[0];
    h5u_close_id(&sp, H5Sclose);
    h5u_close_id(&d, H5Dclose);
    return r;
}

/* 1-D string dataset of n strings into out[i] (each of size len) */
static int read_strs(rctx *c, hid_t g, const char *gname, const char *name,
                     long n, char *out, size_t len)
{
    if (H5Lexists(g, name, H5P_DEFAULT) <= 0)
        return sh_status_set(c->st, SH_EFORMAT, "%s: no dataset %s/%s",
                             c->path, gname, name);
    hid_t d = H5Dopen2(g, name, H5P_DEFAULT), t = -1, sp = -1, mt = -1;
    int rc = SH_OK;
    hsize_t dims[H5S_MAX_RANK];
    if (d < 0 || (t = H5Dget_type(d)) < 0 || (sp = H5Dget_space(d)) < 0 ||
        H5Tget_class(t) != H5T_STRING) {
        rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s/%s is not a string "
                           "dataset", c->path, gname, name);
        goto done;
    }
    if (H5Sget_simple_extent_ndims(sp) != 1 ||
        H5Sget_simple_extent_dims(sp, dims, NULL) != 1 ||
        dims[0] != (hsize_t)n) {
        rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s/%s: expected %ld "
                           "strings", c->path, gname, name, n);
        goto done;
    }
    if (n == 0)
        goto done;
    htri_t var = H5Tis_variable_str(t);
    if (var > 0) {
        char **p = calloc((size_t)n, sizeof *p);
        if (!p || (mt = H5Tcopy(H5T_C_S1)) < 0 ||
            H5Tset_size(mt, H5T_VARIABLE) < 0 ||
            H5Tset_cset(mt, H5Tget_cset(t)) < 0 ||
            H5Dread(d, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, p) < 0) {
            free(p);
            rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s/%s cannot be read",
                               c->path, gname, name);
            goto done;
        }
        for (long i = 0; i < n; i++) {
            snprintf(out + (size_t)i * len, len, "%s", p[i] ? p[i] : "");
            if (p[i])
                H5free_memory(p[i]);
        }
        free(p);
    } else {
        size_t sz = H5Tget_size(t);
        char *buf = calloc((size_t)n, sz + 1);
        if (!buf || (mt = H5Tcopy(t)) < 0 ||
            H5Dread(d, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0) {
            free(buf);
            rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s/%s cannot be read",
                               c->path, gname, name);
            goto done;
        }
        for (long i = 0; i < n; i++)
            snprintf(out + (size_t)i * len, len, "%.*s", (int)sz,
                     buf + (size_t)i * sz);
        free(buf);
    }
done:
    h5u_close_id(&mt, H5Tclose);
    h5u_close_id(&sp, H5Sclose);
    h5u_close_id(&t, H5Tclose);
    h5u_close_id(&d, H5Dclose);
    return rc;
}

/* the embedded shapes: reuse the shape-file layout */
static int read_shape_group(rctx *c, hid_t gsh, int i, sh_shape **out)
{
    char nm[32];
    snprintf(nm, sizeof nm, "%d", i);
    *out = NULL;
    if (H5Lexists(gsh, nm, H5P_DEFAULT) <= 0)
        return sh_status_set(c->st, SH_EFORMAT,
                             "%s: no group /shapes/%s (numbered 0, 1, ... "
                             "without gaps)", c->path, nm);
    hid_t g = H5Gopen2(gsh, nm, H5P_DEFAULT);
    if (g < 0)
        return sh_status_set(c->st, SH_EFORMAT, "%s: /shapes/%s is not a "
                             "group", c->path, nm);
    char gname[48], *str = NULL;
    snprintf(gname, sizeof gname, "/shapes/%s", nm);
    double deg;
    int rc = SH_OK;
    sh_shape *s = NULL;
    int r = h5u_read_num_attr(g, "degree", 1, &deg, 1, &c->ae);
    if (r <= 0) {
        rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s: %s", c->path, gname,
                           r < 0 ? c->ae.msg : "no 'degree' attribute");
        goto done;
    }
    if (deg < 0 || deg > SH_NMAX) {
        rc = sh_status_set(c->st, SH_ERANGE, "%s: %s: degree %g outside "
                           "0..%d", c->path, gname, deg, SH_NMAX);
        goto done;
    }
    if (!(s = sh_shape_alloc((int)deg))) {
        rc = sh_status_set(c->st, SH_ENOMEM, "out of memory");
        goto done;
    }
    /* coef: (3, nc) */
    {
        hid_t d = -1, sp = -1;
        hsize_t dims[H5S_MAX_RANK];
        int bad = H5Lexists(g, "coef", H5P_DEFAULT) <= 0 ||
                  (d = H5Dopen2(g, "coef", H5P_DEFAULT)) < 0 ||
                  (sp = H5Dget_space(d)) < 0 ||
                  H5Sget_simple_extent_ndims(sp) != 2 ||
                  H5Sget_simple_extent_dims(sp, dims, NULL) != 2 ||
                  dims[0] != 3 || dims[1] != (hsize_t)s->nc;
        if (!bad && H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL,
                            H5P_DEFAULT, s->coef) < 0)
            bad = 1;
        h5u_close_id(&sp, H5Sclose);
        h5u_close_id(&d, H5Dclose);
        if (bad) {
            rc = sh_status_set(c->st, SH_EFORMAT,
                               "%s: %s/coef missing, unreadable or not 3 x %d",
                               c->path, gname, s->nc);
            goto done;
        }
        for (int k = 0; k < 3 * s->nc; k++)
            if (!isfinite(s->coef[k])) {
                rc = sh_status_set(c->st, SH_EINVAL, "%s: %s/coef: non-finite "
                                   "coefficient (row %d, index %d)", c->path,
                                   gname, k / s->nc, k % s->nc);
                goto done;
            }
    }
    r = h5u_read_str_attr(g, "name", &str, &c->ae);
    if (r < 0) {
        rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s: %s", c->path, gname,
                           c->ae.msg);
        goto done;
    }
    snprintf(s->name, sizeof s->name, "%s", r ? str : nm);
    free(str);
    str = NULL;
    r = h5u_read_str_attr(g, "length_unit", &str, &c->ae);
    if (r < 0) {
        rc = sh_status_set(c->st, SH_EFORMAT, "%s: %s: %s", c->path, gname,
                           c->ae.msg);
        goto done;
    }
    snprintf(s->length_unit, sizeof s->length_unit, "%s", r ? str : "unknown");
    free(str);
    str = NULL;
    r = h5u_read_str_attr(g, "source", &str, &c->ae);
    if (r > 0 && str[0]) {
        s->source = str;
        str = NULL;
    }
    {
        sh_status tmp;
        sh_status_clear(&tmp);
        if (sh_shape_prepare(s, &tmp) != SH_OK) {
            rc = sh_status_set(c->st, tmp.code ? tmp.code : SH_EINVAL,
                               "%s: %s ('%s'): %s", c->path, gname, s->name,
                               tmp.msg);
            goto done;
        }
    }
done:
    free(str);
    h5u_close_id(&g, H5Gclose);
    if (rc)
        sh_shape_free(s);
    else
        *out = s;
    return rc;
}

static int read_contents(rctx *c, hid_t fid, sh_scene *sc)
{
    hid_t g = -1, g2 = -1;
    int rc = SH_OK;
    double *dv = NULL;
    int *iv = NULL;
    char *names = NULL;
    sh_status *st = c->st;
    /* shapes */
    if (H5Lexists(fid, "shapes", H5P_DEFAULT) > 0) {
        H5G_info_t info;
        if ((g = H5Gopen2(fid, "shapes", H5P_DEFAULT)) < 0 ||
            H5Gget_info(g, &info) < 0) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes is not a group",
                               c->path);
            goto done;
        }
        if (info.nlinks > 10000000) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /shapes holds %llu "
                               "objects", c->path,
                               (unsigned long long)info.nlinks);
            goto done;
        }
        for (int i = 0; i < (int)info.nlinks; i++) {
            sh_shape *s;
            if ((rc = read_shape_group(c, g, i, &s)))
                goto done;
            sh_status tmp;
            rc = sh_scene_add_shape(sc, s, NULL, &tmp);
            sh_shape_free(s);
            if (rc) {
                rc = sh_status_set(st, rc, "%s: /shapes/%d: %s", c->path, i,
                                   tmp.msg);
                goto done;
            }
        }
        h5u_close_id(&g, H5Gclose);
    }
    /* materials */
    if (H5Lexists(fid, "materials", H5P_DEFAULT) > 0) {
        if ((g = H5Gopen2(fid, "materials", H5P_DEFAULT)) < 0) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /materials is not a "
                               "group", c->path);
            goto done;
        }
        long n = arr_rows(g, "density");
        if (n < 0) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: no dataset "
                               "/materials/density", c->path);
            goto done;
        }
        if (n > 1000000) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: %ld materials", c->path, n);
            goto done;
        }
        dv = malloc(sizeof(double) * 3 * (size_t)(n + 1));
        names = calloc((size_t)n + 1, 64);
        if (!dv || !names) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        if ((rc = read_strs(c, g, "/materials", "name", n, names, 64)) ||
            (rc = read_arr(c, g, "/materials", "density", n, 0, 0, dv, NULL,
                           0)) ||
            (rc = read_arr(c, g, "/materials", "mu", n, 0, 0, dv + n, NULL,
                           0)) ||
            (rc = read_arr(c, g, "/materials", "cohesion", n, 0, 0, dv + 2 * n,
                           NULL, 0)))
            goto done;
        for (long i = 0; i < n; i++) {
            sh_material m;
            memset(&m, 0, sizeof m);
            snprintf(m.name, sizeof m.name, "%s", names + 64 * i);
            m.density = dv[i];
            m.mu = dv[n + i];
            m.cohesion = dv[2 * n + i];
            sh_status tmp;
            if ((rc = sh_scene_add_material(sc, &m, NULL, &tmp))) {
                rc = sh_status_set(st, rc, "%s: /materials: %s", c->path,
                                   tmp.msg);
                goto done;
            }
        }
        free(dv);
        dv = NULL;
        if (H5Lexists(g, "pairs", H5P_DEFAULT) > 0) {
            if ((g2 = H5Gopen2(g, "pairs", H5P_DEFAULT)) < 0) {
                rc = sh_status_set(st, SH_EFORMAT, "%s: /materials/pairs is "
                                   "not a group", c->path);
                goto done;
            }
            long p = arr_rows(g2, "mu");
            if (p < 0 || p > 1000000) {
                rc = sh_status_set(st, SH_EFORMAT, "%s: /materials/pairs/mu "
                                   "missing", c->path);
                goto done;
            }
            dv = malloc(sizeof(double) * 2 * (size_t)(p + 1));
            iv = malloc(sizeof(int) * 2 * (size_t)(p + 1));
            if (!dv || !iv) {
                rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                goto done;
            }
            if ((rc = read_arr(c, g2, "/materials/pairs", "materials", p, 2, 1,
                               iv, NULL, 0)) ||
                (rc = read_arr(c, g2, "/materials/pairs", "mu", p, 0, 0, dv,
                               NULL, 0)) ||
                (rc = read_arr(c, g2, "/materials/pairs", "cohesion", p, 0, 0,
                               dv + p, NULL, 0)))
                goto done;
            for (long i = 0; i < p; i++) {
                sh_material_pair mp = {iv[2 * i], iv[2 * i + 1], dv[i],
                                       dv[p + i]};
                sh_status tmp;
                if ((rc = sh_scene_add_pair(sc, &mp, &tmp))) {
                    rc = sh_status_set(st, rc, "%s: /materials/pairs: %s",
                                       c->path, tmp.msg);
                    goto done;
                }
            }
            free(dv);
            free(iv);
            dv = NULL;
            iv = NULL;
            h5u_close_id(&g2, H5Gclose);
        }
        h5u_close_id(&g, H5Gclose);
    }
    /* bodies */
    if (H5Lexists(fid, "bodies", H5P_DEFAULT) > 0) {
        if ((g = H5Gopen2(fid, "bodies", H5P_DEFAULT)) < 0) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /bodies is not a group",
                               c->path);
            goto done;
        }
        long n = arr_rows(g, "shape");
        if (n < 0 || n > 100000000) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: no dataset /bodies/shape",
                               c->path);
            goto done;
        }
        dv = malloc(sizeof(double) * 14 * (size_t)(n + 1));
        iv = malloc(sizeof(int) * 3 * (size_t)(n + 1));
        if (!dv || !iv) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        double *pos = dv, *q = dv + 3 * n, *sc_ = dv + 7 * n,
               *vel = dv + 8 * n, *om = dv + 11 * n;
        int *shp = iv, *mat = iv + n, *mot = iv + 2 * n;
        if ((rc = read_arr(c, g, "/bodies", "shape", n, 0, 1, shp, NULL, 0)) ||
            (rc = read_arr(c, g, "/bodies", "material", n, 0, 1, mat, NULL,
                           0)) ||
            (rc = read_arr(c, g, "/bodies", "position", n, 3, 0, pos, NULL,
                           0)) ||
            (rc = read_arr(c, g, "/bodies", "quaternion", n, 4, 0, q, NULL,
                           0)) ||
            (rc = read_arr(c, g, "/bodies", "scale", n, 0, 0, sc_, NULL, 0)))
            goto done;
        /* optional: motion (default free), velocities (default 0) */
        int r;
        if ((r = read_arr(c, g, "/bodies", "motion", n, 0, 1, mot, NULL, 1)) >
            0)
            goto fail_r;
        if (r < 0)
            for (long i = 0; i < n; i++)
                mot[i] = SH_MOTION_FREE;
        if ((r = read_arr(c, g, "/bodies", "velocity", n, 3, 0, vel, NULL,
                          1)) > 0)
            goto fail_r;
        if (r < 0)
            memset(vel, 0, sizeof(double) * 3 * (size_t)n);
        if ((r = read_arr(c, g, "/bodies", "angular_velocity", n, 3, 0, om,
                          NULL, 1)) > 0)
            goto fail_r;
        if (r < 0)
            memset(om, 0, sizeof(double) * 3 * (size_t)n);
        if (grow((void **)&sc->bodies, &sc->cap_bodies, (int)n,
                 sizeof *sc->bodies) < 0) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        for (long i = 0; i < n; i++) {
            sh_body b;
            memset(&b, 0, sizeof b);
            b.shape = shp[i];
            b.material = mat[i];
            b.motion = mot[i];
            for (int d = 0; d < 3; d++) {
                b.pose.pos[d] = pos[3 * i + d];
                b.vel[d] = vel[3 * i + d];
                b.omega[d] = om[3 * i + d];
            }
            for (int d = 0; d < 4; d++)
                b.pose.q[d] = q[4 * i + d];
            b.pose.scale = sc_[i];
            sh_status tmp;
            if ((rc = sh_scene_add_body(sc, &b, NULL, &tmp))) {
                rc = sh_status_set(st, rc, "%s: /bodies: %s", c->path,
                                   tmp.msg);
                goto done;
            }
        }
        free(dv);
        free(iv);
        dv = NULL;
        iv = NULL;
        h5u_close_id(&g, H5Gclose);
    }
    /* walls */
    if (H5Lexists(fid, "walls", H5P_DEFAULT) > 0) {
        if ((g = H5Gopen2(fid, "walls", H5P_DEFAULT)) < 0) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /walls is not a group",
                               c->path);
            goto done;
        }
        long n = arr_rows(g, "kind");
        if (n < 0 || n > 100000000) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: no dataset /walls/kind",
                               c->path);
            goto done;
        }
        long nv = arr_rows(g, "vertices");
        if (nv < 0)
            nv = 0;
        if (nv > 1000000000L) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /walls/vertices too big",
                               c->path);
            goto done;
        }
        dv = malloc(sizeof(double) * (9 * (size_t)n + 3 * (size_t)nv + 3));
        iv = malloc(sizeof(int) * (5 * (size_t)n + 2));
        if (!dv || !iv) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        int *kind = iv, *mat = iv + n, *mot = iv + 2 * n, *grp = iv + 3 * n,
            *off = iv + 4 * n;
        double *pt = dv, *nr = dv + 3 * n, *vel = dv + 6 * n,
               *vert = dv + 9 * n;
        if ((rc = read_arr(c, g, "/walls", "kind", n, 0, 1, kind, NULL, 0)) ||
            (rc = read_arr(c, g, "/walls", "material", n, 0, 1, mat, NULL,
                           0)) ||
            (rc = read_arr(c, g, "/walls", "point", n, 3, 0, pt, NULL, 0)) ||
            (rc = read_arr(c, g, "/walls", "normal", n, 3, 0, nr, NULL, 0)) ||
            (rc = read_arr(c, g, "/walls", "vertex_offset", n + 1, 0, 1, off,
                           NULL, 0)))
            goto done;
        if (nv > 0 &&
            (rc = read_arr(c, g, "/walls", "vertices", nv, 3, 0, vert, NULL,
                           0)))
            goto done;
        int r;
        if ((r = read_arr(c, g, "/walls", "motion", n, 0, 1, mot, NULL, 1)) > 0)
            goto fail_r;
        if (r < 0)
            for (long i = 0; i < n; i++)
                mot[i] = SH_MOTION_FIXED;
        if ((r = read_arr(c, g, "/walls", "velocity", n, 3, 0, vel, NULL, 1)) >
            0)
            goto fail_r;
        if (r < 0)
            memset(vel, 0, sizeof(double) * 3 * (size_t)n);
        if ((r = read_arr(c, g, "/walls", "group", n, 0, 1, grp, NULL, 1)) > 0)
            goto fail_r;
        int have_groups = r == 0;
        if (off[0] != 0 || off[n] != nv) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /walls/vertex_offset must "
                               "run from 0 to the number of vertices (%ld), "
                               "got %d .. %d", c->path, nv, off[0], off[n]);
            goto done;
        }
        for (long i = 0; i < n; i++)
            if (off[i + 1] < off[i]) {
                rc = sh_status_set(st, SH_EFORMAT, "%s: /walls/vertex_offset "
                                   "decreases at wall %ld", c->path, i);
                goto done;
            }
        /* groups */
        long ng = 0;
        sh_wall_group *groups = NULL;
        if (H5Lexists(g, "groups", H5P_DEFAULT) > 0 && have_groups) {
            if ((g2 = H5Gopen2(g, "groups", H5P_DEFAULT)) < 0 ||
                (ng = arr_rows(g2, "walls")) < 0 || ng > n) {
                rc = sh_status_set(st, SH_EFORMAT, "%s: /walls/groups is "
                                   "malformed", c->path);
                goto done;
            }
            groups = calloc((size_t)ng + 1, sizeof *groups);
            char *k16 = calloc((size_t)ng + 1, 16),
                 *d160 = calloc((size_t)ng + 1, 160);
            int *fc = malloc(sizeof(int) * 2 * ((size_t)ng + 1));
            if (!groups || !k16 || !d160 || !fc)
                rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            if (!rc)
                rc = read_strs(c, g2, "/walls/groups", "kind", ng, k16, 16);
            if (!rc)
                rc = read_strs(c, g2, "/walls/groups", "description", ng, d160,
                               160);
            if (!rc)
                rc = read_arr(c, g2, "/walls/groups", "walls", ng, 2, 1, fc,
                              NULL, 0);
            for (long i = 0; !rc && i < ng; i++) {
                snprintf(groups[i].kind, 16, "%s", k16 + 16 * i);
                snprintf(groups[i].desc, 160, "%s", d160 + 160 * i);
                groups[i].first = fc[2 * i];
                groups[i].count = fc[2 * i + 1];
            }
            free(k16);
            free(d160);
            free(fc);
            h5u_close_id(&g2, H5Gclose);
            if (rc) {
                free(groups);
                goto done;
            }
        } else {
            /* no group table: one group per wall */
            ng = n;
            groups = calloc((size_t)n + 1, sizeof *groups);
            if (!groups) {
                rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                goto done;
            }
            for (long i = 0; i < n; i++) {
                snprintf(groups[i].kind, 16, "%s",
                         kind[i] == SH_SCENE_WALL_PLANE ? "plane" : "polygon");
                snprintf(groups[i].desc, 160, "wall %ld", i);
                groups[i].first = (int)i;
                groups[i].count = 1;
                grp[i] = (int)i;
            }
        }
        sc->groups = groups;
        sc->n_groups = sc->cap_groups = (int)ng;
        if (grow((void **)&sc->walls, &sc->cap_walls, (int)n,
                 sizeof *sc->walls) < 0) {
            rc = sh_status_set(st, SH_ENOMEM, "out of memory");
            goto done;
        }
        for (long i = 0; i < n; i++) {
            sh_scene_wall *w = &sc->walls[sc->n_walls];
            memset(w, 0, sizeof *w);
            w->kind = kind[i];
            w->material = mat[i];
            w->motion = mot[i];
            w->group = grp[i];
            for (int d = 0; d < 3; d++) {
                w->point[d] = pt[3 * i + d];
                w->normal[d] = nr[3 * i + d];
                w->vel[d] = vel[3 * i + d];
            }
            w->nvert = off[i + 1] - off[i];
            if (w->nvert > 0) {
                w->vert = malloc(sizeof(double) * 3 * (size_t)w->nvert);
                if (!w->vert) {
                    rc = sh_status_set(st, SH_ENOMEM, "out of memory");
                    goto done;
                }
                memcpy(w->vert, vert + 3 * (size_t)off[i],
                       sizeof(double) * 3 * (size_t)w->nvert);
            }
            sc->n_walls++;
        }
        free(dv);
        free(iv);
        dv = NULL;
        iv = NULL;
        h5u_close_id(&g, H5Gclose);
    }
    /* region */
    if (H5Lexists(fid, "region", H5P_DEFAULT) > 0) {
        char *k = NULL;
        sh_region *r = &sc->region;
        if ((g = H5Gopen2(fid, "region", H5P_DEFAULT)) < 0 ||
            h5u_read_str_attr(g, "kind", &k, &c->ae) <= 0) {
            free(k);
            rc = sh_status_set(st, SH_EFORMAT, "%s: /region has no 'kind'",
                               c->path);
            goto done;
        }
        int bad = 0;
        if (strcmp(k, "box") == 0) {
            r->kind = SH_REGION_BOX;
            bad = h5u_read_num_attr(g, "lo", 3, r->lo, 0, &c->ae) <= 0 ||
                  h5u_read_num_attr(g, "hi", 3, r->hi, 0, &c->ae) <= 0;
        } else if (strcmp(k, "cylinder") == 0) {
            r->kind = SH_REGION_CYLINDER;
            bad =
                h5u_read_num_attr(g, "centre", 3, r->centre, 0, &c->ae) <= 0 ||
                h5u_read_num_attr(g, "radius", 1, &r->radius, 0, &c->ae) <= 0 ||
                h5u_read_num_attr(g, "height", 1, &r->height, 0, &c->ae) <= 0;
        } else {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /region kind '%s' unknown "
                               "(box, cylinder)", c->path, k);
            free(k);
            goto done;
        }
        free(k);
        if (bad) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /region: missing or bad "
                               "attributes", c->path);
            goto done;
        }
        h5u_close_id(&g, H5Gclose);
    }
    /* run */
    if (H5Lexists(fid, "run", H5P_DEFAULT) > 0) {
        sh_run *r = &sc->run;
        double v[3];
        int x;
        if ((g = H5Gopen2(fid, "run", H5P_DEFAULT)) < 0) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /run is not a group",
                               c->path);
            goto done;
        }
        r->present = 1;
#define RUN_NUM(nm, cnt, isint, dst, req)                                     \
        x = h5u_read_num_attr(g, nm, cnt, v, isint, &c->ae);                  \
        if (x < 0 || (x == 0 && (req))) {                                     \
            rc = sh_status_set(st, SH_EFORMAT, "%s: /run: %s", c->path,       \
                               x < 0 ? c->ae.msg : "no attribute '" nm "'");  \
            goto done;                                                        \
        }                                                                     \
        if (x > 0) { dst; }
        RUN_NUM("dt", 1, 0, r->dt = v[0], 1)
        RUN_NUM("n_steps", 1, 1, r->n_steps = (long)v[0], 1)
        RUN_NUM("output_every", 1, 1, r->output_every = (long)v[0], 0)
        RUN_NUM("checkpoint_every", 1, 1, r->checkpoint_every = (long)v[0], 0)
        RUN_NUM("d_contact", 1, 0, r->d_contact = v[0], 0)
        RUN_NUM("d_overlap", 1, 0, r->d_overlap = v[0], 0)
        RUN_NUM("newmark_gamma", 1, 0, r->newmark_gamma = v[0], 0)
        RUN_NUM("newmark_beta", 1, 0, r->newmark_beta = v[0], 0)
        RUN_NUM("gravity", 3, 0,
                (r->has_gravity = 1, memcpy(r->gravity, v, sizeof v)), 0)
#undef RUN_NUM
        char *s = NULL;
        x = h5u_read_str_attr(g, "solver", &s, &c->ae);
        if (x < 0) {
            rc = sh_status_set(st, SH_EFORMAT, "%s: /run: %s", c->path,
                               c->ae.msg);
            goto done;
        }
        if (x > 0) {
            if (strlen(s) >= sizeof r->solver) {
                rc = sh_status_set(st, SH_EINVAL, "%s: run: solver '%.40s' "
                                   "unknown (cone, paper)", c->path, s);
                free(s);
                goto done;
            }
            snprintf(r->solver, sizeof r->solver, "%s", s);
        }
        free(s);
        h5u_close_id(&g, H5Gclose);
    }
    goto done;
fail_r:
    rc = st ? st->code : SH_EFORMAT;
    if (!rc)
        rc = SH_EFORMAT;
done:
    h5u_close_id(&g2, H5Gclose);
    h5u_close_id(&g, H5Gclose);
    free(dv);
    free(iv);
    free(names);
    return rc;
}

int sh_scene_read(const char *path, sh_scene **out, sh_status *st)
{
    sh_init();
    if (out)
        *out = NULL;
    if (!path || !out)
        return sh_status_set(st, SH_EUSAGE, "sh_scene_read: NULL argument");
    if (access(path, R_OK) != 0)
        return sh_status_set(st, SH_EIO, "%s: cannot open: %s", path,
                             strerror(errno));
    hid_t fid = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (fid < 0) {
        char why[200];
        h5u_reason(why, sizeof why);
        if (h5u_has_signature(path))
            return sh_status_set(st, SH_EFORMAT,
                                 "%s: damaged or truncated HDF5 file (HDF5: %s)",
                                 path, why);
        return sh_status_set(st, SH_EFORMAT, "%s: not an HDF5 file", path);
    }
    rctx c = {path, st, "", {SH_OK, ""}};
    sh_status local;
    if (!c.st) {
        sh_status_clear(&local);
        c.st = &local;
    }
    int rc = SH_OK;
    char *s = NULL;
    sh_scene *sc = NULL;
    int r = h5u_read_str_attr(fid, "format", &s, &c.ae);
    if (r <= 0) {
        rc = sh_status_set(c.st, SH_EFORMAT, "%s: %s", path,
                           r < 0 ? c.ae.msg
                                 : "no root 'format' attribute: not an shdda "
                                   "file");
        goto done;
    }
    if (strcmp(s, SH_SCENE_FORMAT) != 0) {
        rc = sh_status_set(c.st, SH_EFORMAT,
                           "%s: format '%s', expected '" SH_SCENE_FORMAT "'",
                           path, s);
        goto done;
    }
    free(s);
    s = NULL;
    double ver;
    r = h5u_read_num_attr(fid, "format_version", 1, &ver, 1, &c.ae);
    if (r <= 0) {
        rc = sh_status_set(c.st, SH_EFORMAT, "%s: %s", path,
                           r < 0 ? c.ae.msg : "no 'format_version' attribute");
        goto done;
    }
    if (ver != SH_SCENE_FORMAT_VERSION) {
        rc = sh_status_set(c.st, SH_EFORMAT,
                           "%s: format_version %g not supported (this version "
                           "of shdda reads " SH_SCENE_FORMAT " version %d)",
                           path, ver, SH_SCENE_FORMAT_VERSION);
        goto done;
    }
    r = h5u_read_str_attr(fid, "length_unit", &s, &c.ae);
    if (r <= 0 || strcmp(s, "m") != 0) {
        rc = sh_status_set(c.st, SH_EFORMAT,
                           "%s: length_unit '%s': a scene must be in metres "
                           "(\"m\")",
                           path, r > 0 ? s : "(absent)");
        goto done;
    }
    free(s);
    s = NULL;
    if (!(sc = sh_scene_alloc())) {
        rc = sh_status_set(c.st, SH_ENOMEM, "out of memory");
        goto done;
    }
    if ((rc = read_contents(&c, fid, sc)))
        goto done;
    r = h5u_read_str_attr(fid, "history", &s, &c.ae);
    if (r > 0) {
        sc->history = s;
        s = NULL;
    }
    {
        sh_status vs;
        sh_status_clear(&vs);
        if ((rc = sh_scene_validate(sc, &vs)))
            rc = sh_status_set(c.st, rc, "%s: %s", path, vs.msg);
    }
done:
    free(s);
    if (H5Fclose(fid) < 0 && rc == SH_OK)
        rc = sh_status_set(c.st, SH_EIO, "%s: error closing the file", path);
    if (rc) {
        sh_scene_free(sc);
        return rc;
    }
    *out = sc;
    sh_status_clear(st);
    return SH_OK;
}
