/* lib/dda_internal.h -- internal layout of the DDA model, state and
 * workspace (see shdda/dda.h).  Kept free of the scene and pair headers'
 * wall types so that scene conversion (lib/dda_scene.c) and the stepping
 * code (lib/dda.c) can each include what they need. */
#ifndef SHDDA_DDA_INTERNAL_H
#define SHDDA_DDA_INTERNAL_H

#include "shdda/dda.h"
#include "shdda/pair.h"

#define DDA_MAXV 16             /* wall polygon vertices */
#define DDA_PER_PAIR 8          /* contacts kept per body pair / wall */
/* default method for the cone law (docs/DDA.md, bench/bench_dda.c) */
#define DDA_CONE_DEFAULT SH_SOLVER_PGS

typedef struct dda_wall {
    int kind;                   /* 0 plane, 1 polygon */
    int material;
    int moving;                 /* prescribed velocity */
    double vel[3];
    double p[3], n[3];          /* initial point and unit normal */
    int nv;
    double v[DDA_MAXV][3];      /* initial vertices */
} dda_wall;

struct sh_pair_shape;

struct sh_dda_model {
    int nb, nshapes, nmat, nw;
    sh_shape **shapes;                  /* owned copies */
    struct sh_pair_shape **ps;          /* per shape contact data */
    int *shape, *material, *motion;     /* per body */
    double *scale;                      /* per body, m per shape unit */
    double *mass, *inv_mass;            /* kg, 1/kg (0 fixed/prescribed) */
    double *Ib;                         /* 9 per body: inertia about the
                                           centroid in the body frame, kg m^2 */
    double *Ib_inv;                     /* 9 per body (0 if fixed) */
    double *r_in, *r_out;               /* m: inner / outer radius bounds */
    double *presc_vel, *presc_omega;    /* prescribed bodies: 3 each */
    double *mu, *coh;                   /* nmat x nmat contact parameters
                                           (coh: cohesion, Pa; see dda.c) */
    dda_wall *walls;
    int has_gravity;
    double g[3];
    double dt, gamma, beta;
    long nsteps;
    int solver;                         /* SH_SOLVER_CONE or _PAPER */
    int cone_method;                    /* SH_SOLVER_PGS or _APGD */
    double d_contact;                   /* NAN: derived per step */
    double d_overlap, tol;
    int max_iter, max_contacts, nthreads;
    int both_sides;                     /* body-body seeds from both bodies */
    int correct_overlap;
    double overlap_k, max_move;
    double restitution;                 /* normal restitution (default 0) */
    double size_min;                    /* smallest free-grain inner radius */
    int any_friction;
};

/* A contact of the current step. */
typedef struct dda_contact {
    int a, b;                   /* bodies; b < 0: wall -1 - b */
    double pa[3], pb[3];        /* world points on A and B */
    double n[3], t1[3], t2[3];  /* frame: n from B into A */
    double g0;                  /* initial signed gap, m */
    double bias;                /* velocity bias max(g0, 0)/dt, m/s */
    double ra[3], rb[3];        /* lever arms pa - x_A, pb - x_B */
    double p[3];                /* force in (n, t1, t2), N, on A */
    double mu, coh;             /* friction coefficient, cohesion force */
    double Wn, Wt;              /* diagonal Delassus entries (m/N) */
    double ta, pha, tb, phb;    /* surface parameters (warm start) */
    int ca, cb, rows;           /* charts; rows 1 (frictionless) or 3 */
} dda_contact;

typedef struct dda_cache {      /* last step's forces, for warm starts */
    int a, b;
    double mid[3];
    double n[3];
    double p[3];
} dda_cache;


struct sh_dda_state {
    long step;
    double time;
    double *pos, *q, *vel, *omega;      /* 3, 4, 3, 3 per body */
    double *acc, *alpha;                /* last accelerations (Newmark) */
    int ncache;
    dda_cache *cache;                   /* capacity model->max_contacts */
    /* the narrow phase's warm seeds: the surface parameters of the last
     * step's body-body contacts, in (a, b) order (capacity max_contacts);
     * seed_ab holds (a, b) per seed */
    int nseed;
    int *seed_ab;
    sh_pair_warm *seed;
    sh_energy work;                     /* cumulative work terms */
};

#endif
