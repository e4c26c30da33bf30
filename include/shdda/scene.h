/* shdda/scene.h -- scenes (bodies, materials, walls, run settings), the
 * scene file (HDF5 "shdda-scene", version 1, docs/FORMATS.md section 3),
 * grain scaling, the packing overlap tests and packing (random real-like
 * grains: shdda/genshape.h).
 *
 * Units: SI everywhere in a scene (m, kg, s, rad, Pa); the scene file's
 * root attribute length_unit is "m".  Shapes are embedded unchanged in their
 * own length unit (s->length_unit, e.g. "file units"); a body's `scale` maps
 * shape lengths to metres:
 *     x_world = pos + scale * R(q) * (x_body - centroid)     (sh_pose)
 * so the body's volume is scale^3 * shape->mass.volume (m^3), its mass
 * density * volume (kg) and its inertia about its centroid
 * density * scale^5 * R inertia R^T (kg m^2).
 *
 * Conventions:
 *  - quaternions (w, x, y, z), unit, body -> world (as sh_pose);
 *  - body velocities: vel = centroid velocity (m/s), omega = angular
 *    velocity in the world frame (rad/s);
 *  - walls are one-sided: every wall primitive's unit `normal` points into
 *    the side where the bodies are (into the box, into the hourglass).  A
 *    plane is the boundary of the half-space {x : (x - point).normal >= 0}
 *    that the bodies occupy; a polygon is a planar convex polygon whose
 *    vertices are counter-clockwise seen from the side `normal` points to.
 *  - contact between materials a and b: the pair table entry (a, b) if the
 *    scene has one, else mu = min(mu_a, mu_b), cohesion = min(c_a, c_b)
 *    (sh_scene_contact_params).
 *  - "a scene holds only what it needs": no gravity unless has_gravity, no
 *    friction when every mu is 0, no walls unless added.
 *
 * The library never prints; every fallible call returns an SH_* status and
 * fills an optional sh_status with a message naming the body/wall and value.
 */
#ifndef SHDDA_SCENE_H
#define SHDDA_SCENE_H

#include <stddef.h>
#include <stdint.h>
#include "shdda/status.h"
#include "shdda/shape.h"
#include "shdda/io.h"
#include "shdda/pair.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SH_SCENE_FORMAT "shdda-scene"
#define SH_SCENE_FORMAT_VERSION 1
#define SH_SCENE_QUAT_TOL 1e-9    /* | |q| - 1 | allowed on reading */

/* ---- scene contents ------------------------------------------------------*/

enum sh_motion {
    SH_MOTION_FREE = 0,         /* dynamics (bodies only) */
    SH_MOTION_FIXED = 1,        /* infinite mass, never moves; vel = omega = 0 */
    SH_MOTION_PRESCRIBED = 2    /* infinite mass, moves with the constant
                                   vel (and, bodies only, omega) */
};

typedef struct sh_material {
    char name[64];      /* unique, non-empty */
    double density;     /* kg/m^3, > 0 */
    double mu;          /* Coulomb friction coefficient, >= 0 */
    double cohesion;    /* Pa, >= 0 */
} sh_material;

/* Optional override of the contact rule for one pair of materials. */
typedef struct sh_material_pair {
    int a, b;           /* material indices (order irrelevant) */
    double mu;          /* >= 0 */
    double cohesion;    /* Pa, >= 0 */
} sh_material_pair;

typedef struct sh_body {
    int shape;          /* index into scene->shapes */
    int material;       /* index into scene->materials */
    int motion;         /* enum sh_motion */
    sh_pose pose;       /* pos (m, world centroid), q, scale (m per shape
                           length unit, > 0) */
    double vel[3];      /* m/s */
    double omega[3];    /* rad/s, world frame */
} sh_body;

enum sh_scene_wall_kind {
    SH_SCENE_WALL_PLANE = 0,      /* infinite plane through point with normal */
    SH_SCENE_WALL_POLYGON = 1     /* convex planar polygon */
};

typedef struct sh_scene_wall {
    int kind;           /* enum sh_scene_wall_kind */
    int material;       /* index into scene->materials */
    int motion;         /* SH_MOTION_FIXED or SH_MOTION_PRESCRIBED */
    double vel[3];      /* m/s (prescribed translation; walls never rotate) */
    double point[3];    /* plane: a point on it; polygon: vertex mean, m */
    double normal[3];   /* unit, towards the bodies' side */
    int nvert;          /* polygon: >= 3; plane: 0 */
    double *vert;       /* polygon: 3 * nvert doubles (m), owned by the scene */
    int group;          /* index into scene->groups */
} sh_scene_wall;

/* What a set of wall primitives was built from (for sh-info and
 * provenance; the simulator needs only the primitives). */
typedef struct sh_wall_group {
    char kind[16];      /* "plane", "polygon", "box", "hourglass", "mesh" */
    char desc[160];     /* e.g. "box 3.6 x 2 x 2 m centre (0 0 0), closed" */
    int first, count;   /* walls first .. first+count-1 */
} sh_wall_group;

/* Region the bodies were packed into (informational: used for the solid
 * fraction).  SH_REGION_NONE: none recorded. */
enum sh_region_kind { SH_REGION_NONE = 0, SH_REGION_BOX = 1,
                      SH_REGION_CYLINDER = 2 };
typedef struct sh_region {
    int kind;
    double lo[3], hi[3];    /* box: corners, m */
    double centre[3];       /* cylinder: centre of its bottom disc, m */
    double radius, height;  /* cylinder (axis +z), m */
} sh_region;
double sh_region_volume(const sh_region *r);    /* m^3, 0 for NONE */

/* Run settings (the file's optional /run group).  Any value that is NAN
 * (doubles) or < 0 (counts) is "absent": the simulator uses its default. */
typedef struct sh_run {
    int present;            /* 1: the scene has run settings */
    int has_gravity;        /* 0: no gravity at all */
    double gravity[3];      /* m/s^2 */
    double dt;              /* s, > 0 (required when present) */
    long n_steps;           /* >= 0 (required when present) */
    long output_every;      /* steps between trajectory frames, > 0, or -1 */
    long checkpoint_every;  /* steps between checkpoints, > 0, or -1 */
    double d_contact;       /* m, contact detection distance, > 0, or NAN */
    double d_overlap;       /* m, allowed overlap, > 0, or NAN */
    char solver[16];        /* "cone" (default: the isotropic Coulomb cone
                               by its default method), "pgs", "apgd" (the
                               same law by that method) or "paper" */
    double newmark_gamma;   /* default 1 */
    double newmark_beta;    /* default 0.5 */
} sh_run;
/* present = 0, no gravity, dt = NAN, n_steps = -1, output/checkpoint -1,
 * tolerances NAN, solver "cone", gamma 1, beta 0.5. */
void sh_run_default(sh_run *r);

typedef struct sh_scene {
    int n_shapes;
    sh_shape **shapes;          /* prepared, owned */
    int n_materials;
    sh_material *materials;
    int n_pairs;
    sh_material_pair *pairs;
    int n_bodies;
    sh_body *bodies;
    int n_walls;
    sh_scene_wall *walls;
    int n_groups;
    sh_wall_group *groups;
    sh_region region;
    sh_run run;
    char *history;              /* provenance read from a file (may be NULL) */
    double *r_bound;            /* per shape: rigorous bound on the distance
                                   centroid -> surface (shape length unit),
                                   sh_shape_radius_bound; filled by
                                   sh_scene_add_shape and sh_scene_read */
    /* internal: capacities */
    int cap_shapes, cap_materials, cap_pairs, cap_bodies, cap_walls,
        cap_groups;
} sh_scene;

sh_scene *sh_scene_alloc(void);         /* empty scene, run defaults */
void sh_scene_free(sh_scene *sc);       /* NULL is safe */

/* Adders copy their input and return the new index in *index (may be NULL).
 * They validate what they add (same rules and messages as
 * sh_scene_validate). */
int sh_scene_add_shape(sh_scene *sc, const sh_shape *s, int *index,
                       sh_status *st);              /* s must be prepared */
int sh_scene_find_shape(const sh_scene *sc, const char *name); /* -1 */
int sh_scene_add_material(sh_scene *sc, const sh_material *m, int *index,
                          sh_status *st);
int sh_scene_find_material(const sh_scene *sc, const char *name); /* -1 */
int sh_scene_add_pair(sh_scene *sc, const sh_material_pair *p,
                      sh_status *st);
int sh_scene_add_body(sh_scene *sc, const sh_body *b, int *index,
                      sh_status *st);
/* Contact parameters of materials a and b (pair table, else min rule). */
void sh_scene_contact_params(const sh_scene *sc, int a, int b, double *mu,
                             double *cohesion);

/* ---- walls: each builder appends primitives and one group ---------------*/
int sh_scene_add_plane(sh_scene *sc, const double point[3],
                       const double normal[3], int material, sh_status *st);
/* n >= 3 vertices (3n doubles); normal from their order (counter-clockwise
 * seen from the bodies' side).  Must be planar (rel. 1e-9) and convex. */
int sh_scene_add_polygon(sh_scene *sc, int n, const double *vert,
                         int material, sh_status *st);
/* Triangle mesh (e.g. read by sh_mesh_read, shdda/fit.h, through the meshio
 * helper): triangle k = vertices tri[3k..3k+2] of v (3 nv doubles, m), one
 * polygon wall each, normal by the right-hand rule of its vertex order
 * (towards the bodies; flip = 1 reverses every triangle).  Zero-area
 * triangles are skipped (*skipped, may be NULL).  One group "mesh" with
 * description desc (NULL: "triangle mesh"). */
int sh_scene_add_mesh(sh_scene *sc, int nv, const double *v, int nt,
                      const int *tri, int flip, int material,
                      const char *desc, int *skipped, sh_status *st);
/* Axis-aligned box L[0] x L[1] x L[2] centred at centre; 6 rectangles
 * (5 with open_top: no +z face), normals inward. */
int sh_scene_add_box(sh_scene *sc, const double centre[3], const double L[3],
                     int open_top, int material, sh_status *st);
/* The paper's hourglass (Sec. 5.3): a square frustum with axis +z, open at
 * top and bottom; bottom square of edge `bottom` at height z = base[2],
 * centred on (base[0], base[1]); top square of edge `top` at
 * base[2] + height.  4 trapezoids, normals inward. */
int sh_scene_add_hourglass(sh_scene *sc, const double base[3], double top,
                           double bottom, double height, int material,
                           sh_status *st);
/* Give every wall of group g the prescribed velocity vel (m/s). */
int sh_scene_set_group_velocity(sh_scene *sc, int g, const double vel[3],
                                sh_status *st);

/* ---- checks and summaries -----------------------------------------------*/

/* Everything: indices known, finite numbers, density/scale > 0, mu and
 * cohesion >= 0, | |q| - 1 | <= SH_SCENE_QUAT_TOL, fixed bodies/walls at
 * rest, unit wall normals, planar convex polygons, run settings (dt > 0,
 * n_steps >= 0, intervals > 0 or absent, tolerances > 0 or absent, solver
 * known, gamma/beta finite > 0), unique material names, region sane. */
int sh_scene_validate(const sh_scene *sc, sh_status *st);

/* World volume of body i (m^3) and sum over all bodies. */
double sh_scene_body_volume(const sh_scene *sc, int i);
double sh_scene_solids_volume(const sh_scene *sc);
/* Conservative world bounding box of body i (xmin xmax ymin ymax zmin zmax):
 * pos +- scale * r_bound(shape), r_bound from sh_shape_radius_bound. */
void sh_scene_body_bbox(const sh_scene *sc, int i, double bb[6]);
/* Bounding box of all bodies (and polygon walls if walls != 0). */
void sh_scene_bbox(const sh_scene *sc, int walls, double bb[6]);

/* ---- the scene file -----------------------------------------------------*/
/* Validates, then writes (temporary file + rename).  prov as for shapes. */
int sh_scene_write(const char *path, const sh_scene *sc,
                   const sh_provenance *prov, sh_status *st);
/* Reads and validates (shapes are prepared).  *out is NULL on error. */
int sh_scene_read(const char *path, sh_scene **out, sh_status *st);

/* ---- grain size ----------------------------------------------------------*/
/* Rigorous upper bound on the distance centroid -> surface of a prepared
 * shape (shape length unit): the maximum over a fine grid plus a bound on
 * the surface's deviation between grid points (see docs/FORMATS.md 3.6).
 * Also returns the sampled maximum (r_sample, may be NULL); r_bound -
 * r_sample <= 1e-6 * r_sample after the Newton polish. */
int sh_shape_radius_bound(const sh_shape *s, double *r_bound,
                          double *r_sample, sh_status *st);
/* The paper's Sec. 5.1 rule: farthest surface point at distance 1 from the
 * centroid: returns 1 / (polished maximum radius). */
int sh_shape_unit_sphere_scale(const sh_shape *s, double *scale,
                               sh_status *st);

/* ---- overlap tests ---------------------------------------------------------
 * Between grains, packing (sh_pack) and sh_scene_check_overlaps decide each
 * pair whose bounding spheres (rigorous r_outer) meet by, in turn:
 *   1. inner balls: centres closer than the sum of the rigorous inner radii
 *      (min over the cover balls of |x_c - c| - h) -> overlap;
 *   2. a separating plane from the support functions (sh_pair_support,
 *      upper bounds), normal to the centre line and then hill-climbed over
 *      directions -> disjoint (rigorous);
 *   3. the centre-line segments inside the bodies, or a level-0 cover
 *      centre of one surface inside the other, by the sampled inner radial
 *      tables -> overlap (may refuse a pair that would fit by a hair; never
 *      accepts);
 *   4. the exact SH surface test of shdda/pair.h: sh_pair_closest with
 *      d_max = gap + 1e-9 size; "nothing within d_max" (a rigorous early
 *      exit by the vertex covering radii, else Newton on the common-normal
 *      equations from the closest vertex pairs plus the fine-grid contact
 *      search, penetrations included) and neither body able to contain the
 *      other -> disjoint, else overlap.
 * Walls and the region use the conservative hull cover below (never
 * accepts a body that touches a wall; resolution 1-3 % of the radius).
 *
 * sh_hull_disjoint, the earlier conservative pair certificate, is kept:
 * returns 1 only if the bodies are proven disjoint with clearance >= gap
 * (m); 0 means "overlap or not proven".  It never returns 1 for an
 * overlapping pair.  Method: per-shape outer radial hull (upper bound of the
 * radius over direction cells, from a sampled surface plus a rigorous
 * deviation bound) and a hierarchical cover of each surface by balls; see
 * docs/FORMATS.md 3.6. */
typedef struct sh_hull sh_hull;     /* per-shape, read-only after build */
sh_hull *sh_hull_build(const sh_shape *s, int level, sh_status *st);
void sh_hull_free(sh_hull *h);      /* NULL is safe */
double sh_hull_r_outer(const sh_hull *h);   /* rigorous max radius bound */
double sh_hull_r_inner(const sh_hull *h);   /* sampled min radius (approx.) */
int sh_hull_disjoint(const sh_hull *ha, const sh_pose *pa,
                     const sh_hull *hb, const sh_pose *pb, double gap);

/* ---- packing --------------------------------------------------------------*/
enum sh_pack_place { SH_PACK_EXPLICIT = 0, SH_PACK_LATTICE = 1,
                     SH_PACK_RSA = 2 };
enum sh_pack_size { SH_SIZE_UNIT_SPHERE = 0, SH_SIZE_ESD = 1,
                    SH_SIZE_LIST = 2, SH_SIZE_UNIFORM = 3,
                    SH_SIZE_LOGNORMAL = 4, SH_SIZE_SIEVE = 5 };

typedef struct sh_pack_opts {
    int place;              /* enum sh_pack_place */
    sh_region region;       /* lattice / RSA: box or cylinder (m) */
    long n;                 /* number of grains (lattice, RSA); 0: use
                               target_fraction */
    double target_fraction; /* RSA/lattice: stop at this solid fraction
                               (0: use n) */
    /* sizes (equivalent-sphere diameter d, m) */
    int size;               /* enum sh_pack_size */
    double unit_radius;     /* UNIT_SPHERE: farthest point at this distance
                               (default 1) */
    double d, d_min, d_max; /* ESD: d; UNIFORM: [d_min, d_max] */
    double ln_mu, ln_sigma; /* LOGNORMAL: ln d ~ N(ln_mu, ln_sigma) (d in m),
                               optionally truncated to [d_min, d_max] (0 =
                               none) */
    int n_list;             /* LIST: cycle through d_list */
    const double *d_list;
    int n_sieve;            /* SIEVE: sizes (m, ascending) and cumulative */
    const double *sieve_d;  /* mass fraction passing (0..1, ascending) */
    const double *sieve_p;
    /* orientation */
    int random_orientation; /* 1: uniform on SO(3), else identity */
    /* placement */
    double jitter;          /* lattice: jitter as a fraction of the spacing */
    double gap;             /* minimum clearance between grains and walls, m */
    long max_attempts;      /* RSA: consecutive failed attempts before giving
                               up (default 20000) */
    int material;           /* material index of the new bodies */
    uint64_t seed;          /* mt19937 seed */
    int hull_level;         /* overlap-test resolution (default 0 = auto) */
    int nthreads;           /* OpenMP threads for hull building */
    /* explicit */
    long n_explicit;
    const double *x_explicit;   /* 3 per grain, m */
    const double *q_explicit;   /* 4 per grain, or NULL (identity/random) */
    const int *shape_explicit;  /* shape index per grain, or NULL (cycle) */
    const double *d_explicit;   /* ESD per grain (m), or NULL (size rule) */
} sh_pack_opts;
void sh_pack_opts_default(sh_pack_opts *o);

typedef struct sh_pack_report {
    long placed;            /* grains added */
    long attempts;          /* RSA: candidate positions tried */
    long exact_tests;       /* pairs that needed the exact surface test
                               (sh_pair_closest) */
    long exact_overlaps;    /* ... of which overlapped or were too close */
    long cheap_accepts;     /* pairs inside each other's bounding spheres
                               proven disjoint by a support-function plane */
    long cheap_rejects;     /* ... refused by the inner radial bounds */
    double solids_volume;   /* m^3 of the added grains */
    double region_volume;   /* m^3 */
    double fraction;        /* solids_volume / region_volume */
    int complete;           /* 1: target met */
} sh_pack_report;

/* Placement.  RSA: uniform positions in the region, largest grains first,
 * until n grains or the target (jams near 27 % for elongated sand grains
 * in small boxes).  LATTICE: a rectangular lattice inset from the region by
 * the largest grain's equivalent radius, node counts per axis grown until
 * there are 3 % more nodes than grains; each node tries up to 60 random
 * orientations (nodes on the lattice's faces that touch the region are
 * moved inwards by up to 0.45 spacings after 10 tries), skipped nodes get a
 * second pass of 200 jittered tries; every placement is verified by the
 * tests above.  The accepted orientations are those that fit, so they are
 * not uniform on SO(3) at high fractions.  Reaches 30 % for 10,000 Ottawa
 * grains in a box (bench/bench_pack.c).
 *
 * Add grains of the scene's shapes (those with index in shape_ids[0..n-1],
 * chosen in turn -- or at random for RSA -- weighted equally) to sc, sized,
 * oriented and placed by o, non-overlapping with each other, with the
 * scene's existing bodies and inside the region and the scene's walls.
 * On a target that cannot be met: SH_ENOCONV with a message saying how far
 * it got (the scene then holds the grains placed so far; rep filled). */
int sh_pack(sh_scene *sc, const int *shape_ids, int n_ids,
            const sh_pack_opts *o, sh_pack_report *rep, sh_status *st);

/* Check that no two bodies overlap and that every body is on the bodies'
 * side of every wall (conservative: an unproven pair is reported).
 * Returns SH_EINVAL naming the first bad pair. */
int sh_scene_check_overlaps(const sh_scene *sc, double gap, sh_status *st);

/* ---- contacts of a scene at its poses (sh-contact SCENE) -------------------
 * Every body-body and body-wall contact of the scene as it stands (poses
 * and walls of the file, time 0): broad phase by sort-and-sweep over the
 * external boxes grown by d_contact, then sh_pair_contacts /
 * sh_wall_contacts for every candidate (every local minimum of the distance
 * with gap < d_contact is its own contact; penetrations are searched to
 * max_pen).  Pairs of two fixed or prescribed bodies are included (a
 * listing, unlike the simulator).  World frame, metres. */
typedef struct sh_scene_contacts_opts {
    double d_contact;   /* m, > 0; NAN: the scene's run d_contact if set,
                           else 1 % of the smallest body size
                           (scale x r_max) */
    double max_pen;     /* m, >= 0; NAN: 5 % of each pair's size (the
                           larger scale x r_max; the body's for walls) */
    int one_sided;      /* 1: seeds from body A's vertices only
                           (sh_pair_opts.both_sides = 0); default 0 */
    int walls;          /* 1 (default): also body-wall contacts */
    int nthreads;       /* 0: OpenMP default; results identical at any
                           thread count */
} sh_scene_contacts_opts;
void sh_scene_contacts_opts_default(sh_scene_contacts_opts *o);

typedef struct sh_scene_contact {
    int body_a;         /* the body with the smaller index ("A") */
    int body_b;         /* >= 0: body B (> body_a); < 0: wall -1 - body_b */
    sh_pair_contact c;  /* a on A, b on B (or the wall), n into A, gap < 0
                           overlap (shdda/pair.h) */
} sh_scene_contact;

/* All contacts, ordered by (body_a, body_b) -- walls after bodies, by wall
 * index -- then by gap.  *out is malloc'ed (NULL when *n = 0); free() it.
 * *d_used receives the detection distance applied (may be NULL).
 * Returns SH_OK, SH_EUSAGE (bad options), SH_EINVAL (a body or wall the
 * contact code rejects), SH_ENOMEM. */
int sh_scene_contacts(const sh_scene *sc, const sh_scene_contacts_opts *o,
                      sh_scene_contact **out, size_t *n, double *d_used,
                      sh_status *st);

#ifdef __cplusplus
}
#endif
#endif
