/* shdda/dda.h -- discontinuous deformation analysis of rigid SH-bodies
 * (Fan et al. 2019, Sec. 3; time step as in their Fig. 18, made explicit in
 * SPEC §2.5).
 *
 * Units: SI (m, kg, s, rad, N).  Each free body has six degrees of freedom
 * (paper Eq. 17): the centroid translation increment du (m) and a rotation
 * increment dr (rad, a rotation vector, world frame).  Per step
 *     du, dr  from Newmark (default gamma = 1, beta = 1/2, paper Eq. 16):
 *     dd = dt v0 + dt^2 (1/2 - beta) a0 + beta dt^2 M^-1 (f_ext + C p)
 *     v1 = v0 + dt (1 - gamma) a0 + gamma dt a1,  a1 = M^-1 (f_ext + C p)
 * with M = diag(m, m, m, I_world) (6 x 6, about the centroid, from the exact
 * mass properties), p the contact forces (constant over the step), and the
 * body moved rigidly by du and the exact rotation R(dr) (paper Eq. 18), so
 * that it never changes shape or volume.  Angular momentum L = I omega is
 * carried through the rotation of the inertia tensor (omega1 = I1^-1 I0 w),
 * so torque-free motion conserves L exactly.
 *
 * Contacts (paper Sec. 3.2): closest points A (body i) and B (body j > i, or
 * a wall), normal n from B into A, contact point (A + B)/2, initial gap
 * g0 = (A - B).n kept in the gap (SPEC §2.3); the end-of-step gap and the
 * tangential slip are affine in p.  Solvers:
 *   "cone"  (default): isotropic Coulomb cone |p_t| <= c + mu p_n with the
 *           exact (non-associated) Coulomb law, by its default method PGS:
 *   "pgs"   projected Gauss-Seidel, warm-started from the previous step's
 *           forces;
 *   "apgd"  the same law by accelerated projected gradient descent with
 *           restarts on De Saxce's fixed point (slower than PGS on the
 *           piles measured, docs/DDA.md);
 *   "paper": the paper's fixed tangent direction per contact (from the
 *           force-free relative motion), admissible set [0, inf) x [-tau,
 *           tau] (Eq. 39), projection-contraction (He & Liao 2002) inside
 *           the compatibility iteration on tau = c + mu p_n, and the
 *           paper's separation-based overlap correction (k = 0.4).
 * The default mode takes the rotation increment by the midpoint rule on the
 * angular momentum (second order; the paper mode keeps Eq. 16/18).
 * Frictionless contacts (mu = c = 0) carry only the normal row.
 *
 * Model and state: sh_dda_model is read-only during a run (shapes, masses,
 * materials, walls, settings); sh_dda_state holds everything that changes.
 * sh_dda_step allocates nothing (all buffers are sized at model build from
 * max_contacts and live in the workspace).
 */
#ifndef SHDDA_DDA_H
#define SHDDA_DDA_H

#include <stddef.h>
#include <stdint.h>
#include "shdda/status.h"
#include "shdda/shape.h"
#include "shdda/traj.h"

#ifdef __cplusplus
extern "C" {
#endif

struct sh_scene;

/* SH_SOLVER_CONE: the isotropic cone with the default method (see
 * docs/DDA.md); SH_SOLVER_PGS / SH_SOLVER_APGD: the same law by projected
 * Gauss-Seidel / by accelerated projected gradient descent with restarts. */
enum { SH_SOLVER_CONE = 0, SH_SOLVER_PAPER = 1, SH_SOLVER_PGS = 2, SH_SOLVER_APGD = 3 };

typedef struct sh_dda_opts {
    double dt;              /* s; NAN: the scene's */
    long n_steps;           /* < 0: the scene's */
    int solver;             /* SH_SOLVER_*; < 0: the scene's */
    double gamma, beta;     /* Newmark; NAN: the scene's (default 1, 0.5) */
    double d_contact;       /* m; NAN: derived each step from the predicted
                               relative motion (speculative contacts) */
    double d_overlap;       /* m; overlap above this is warned about;
                               NAN: 1e-3 x smallest grain radius */
    double tol;             /* contact solver residual, m; NAN: 1e-9 x
                               smallest grain radius */
    int max_iter;           /* contact solver iteration cap (default 1000) */
    int max_contacts;       /* capacity for contacts (default 64 per body) */
    int nthreads;           /* narrow phase threads (default 1) */
    int paper_simplex;      /* 1: mass properties by the paper's simplex
                               integration on the 65 x 65 mesh */
    int correct_overlap;    /* 1: the paper's separation-based scheme
                               (k = overlap_k) in the default mode too
                               (always on in paper mode) */
    double overlap_k;       /* 0.4 */
    double max_move;        /* fail if a body's predicted step exceeds this
                               fraction of its inner radius (default 0.25) */
    int no_pair_cache;      /* no effect (kept for source compatibility):
                               every step runs the full contact search for
                               every pair (docs/DDA.md, 2026-12-18) */
    double restitution;     /* normal restitution coefficient e in [0, 1]
                               (default 0: plastic impacts; cone solver) */
    int one_sided_search;   /* 1: body-body contact seeds from one body's
                               vertices only (sh_pair_opts.both_sides = 0):
                               about 1/3 less CPU per step, but penetrations
                               of a few % of a radius can go unseen in dense
                               piles (docs/DDA.md); default 0: both bodies */
} sh_dda_opts;
void sh_dda_opts_default(sh_dda_opts *o);

typedef struct sh_dda_model sh_dda_model;   /* read-only during a run */
typedef struct sh_dda_state sh_dda_state;   /* mutable */
typedef struct sh_dda_ws sh_dda_ws;         /* per-run scratch */

/* Build the model from a validated scene and options (the scene may be freed
 * afterwards).  Fails with a message on bad settings (dt <= 0, ...). */
int sh_dda_model_build(const struct sh_scene *sc, const sh_dda_opts *o,
                       sh_dda_model **out, sh_status *st);
void sh_dda_model_free(sh_dda_model *m);
int sh_dda_model_nbodies(const sh_dda_model *m);
double sh_dda_model_dt(const sh_dda_model *m);
long sh_dda_model_nsteps(const sh_dda_model *m);
double sh_dda_model_d_overlap(const sh_dda_model *m);   /* m */

/* State from the scene's initial bodies (poses, velocities). */
int sh_dda_state_init(const sh_dda_model *m, const struct sh_scene *sc,
                      sh_dda_state **out, sh_status *st);
void sh_dda_state_free(sh_dda_state *s);
long sh_dda_state_step(const sh_dda_state *s);
double sh_dda_state_time(const sh_dda_state *s);
/* Views into the state: pos, vel, omega 3 x n; quat 4 x n. */
const double *sh_dda_state_pos(const sh_dda_state *s);
const double *sh_dda_state_quat(const sh_dda_state *s);
const double *sh_dda_state_vel(const sh_dda_state *s);
const double *sh_dda_state_omega(const sh_dda_state *s);
void sh_dda_state_energy(const sh_dda_model *m, const sh_dda_state *s,
                         sh_energy *e);

sh_dda_ws *sh_dda_ws_alloc(const sh_dda_model *m);
void sh_dda_ws_free(sh_dda_ws *w);

/* One time step.  stats filled.  Returns SH_OK; SH_EINVAL when the state
 * became non-finite or the step is too large for the scene (message names
 * the body and value; the state is left at the start of the step);
 * SH_ENOCONV when the contact solver stopped at its iteration cap with a
 * residual above 1e-4 of the smallest grain radius per step (the step is
 * taken, with the best forces found; a cap reached below that is accepted and
 * shows in the statistics). */
int sh_dda_step(const sh_dda_model *m, sh_dda_state *s, sh_dda_ws *w,
                sh_step_stats *stats, sh_status *st);

/* Solver details of the last step (diagnostics, benchmarks). */
typedef struct sh_dda_solve_info {
    int iterations;         /* PGS sweeps / APGD operator evaluations / PC
                               iterations */
    int outer;              /* APGD: friction (s) updates; paper:
                               compatibility iterations */
    double residual;        /* the solver's own stop measure, m/s */
    double cone_residual;   /* natural-map residual of the exact Coulomb law
                               at the final forces, m/s (cone law; NAN in
                               paper mode, whose law is the fixed tangent) */
    int proj_sweeps;        /* overlap projection sweeps (cone law) */
    int separations;        /* paper mode: separation cycles (k = 0.4) */
    double end_overlap;     /* largest linearised end-of-step overlap left
                               after the correction, m */
} sh_dda_solve_info;
void sh_dda_last_solve(const sh_dda_ws *w, sh_dda_solve_info *info);

/* Copy a state (same model): dst = src, bit for bit. */
void sh_dda_state_copy(const sh_dda_model *m, sh_dda_state *dst, const sh_dda_state *src);

/* Contacts of the last step (for output): up to max entries, returns the
 * number written. */
int sh_dda_last_contacts(const sh_dda_ws *w, const sh_dda_state *s,
                         sh_traj_contact *out, int max);

/* Checkpoint: the whole state (bit-exact) to/from an HDF5 file (written via
 * a temporary file + rename). */
int sh_dda_checkpoint_write(const char *path, const sh_dda_model *m,
                            const sh_dda_state *s, sh_status *st);
int sh_dda_checkpoint_read(const char *path, const sh_dda_model *m,
                           sh_dda_state *s, sh_status *st);

#ifdef __cplusplus
}
#endif
#endif
