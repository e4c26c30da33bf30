/* lib/ccp.h -- internal: contact force solvers of the DDA step.
 *
 * Unknowns: per contact k the force p = (p_n, p_t1, p_t2) on body A in the
 * frame (n, t1, t2) (B gets -p), constant over the step.  End-of-step body
 * velocities (translation, rotation) are affine in p:
 *     v_i = v_f,i + h M_i^-1 sum_k J_ik^T p_k          (h = gamma dt)
 * and so are the contacts' relative velocities y = J v (A relative to B,
 * along n, t1, t2).  Conditions (velocity level, Moreau-Jean style; the
 * bias lets a speculative contact close its gap g0 within the step):
 *   normal   0 <= p_n  _|_  bias + y_n >= 0,   bias = max(g0, 0) / dt
 *   friction cone:  |p_t| <= c + mu p_n, p_t = -(c + mu p_n) y_t/|y_t| when
 *            sliding (y_t != 0), y_t = 0 when sticking    (ccp_solve_cone)
 *   paper:   one fixed tangent t per contact (from the force-free relative
 *            motion), p_t in [-tau, tau], tau = c + mu p_n    (ccp_solve_paper)
 * v (6 per body) is updated in place.
 *
 * ccp_project: the position correction after the step ("split" projection):
 * mass-weighted displacements that remove what remains of the linearised
 * end-of-step overlaps g_k + J_k dd < 0 without changing any velocity, so it
 * adds no kinetic energy. */
#ifndef SHDDA_CCP_H
#define SHDDA_CCP_H
#include "dda_internal.h"

typedef struct ccp_problem {
    int nb, nc;
    dda_contact *c;             /* contacts; p filled on return */
    double *v;                  /* 6 per body, in: force-free end velocities
                                   (m/s, rad/s); out: with contact forces */
    const double *inv_mass;     /* per body (0: fixed/prescribed) */
    const double *Iw_inv;       /* 9 per body, world frame */
    double h;                   /* gamma dt: velocity change per unit
                                   force per unit inverse mass */
    double dt;                  /* s (work terms) */
    double tol;                 /* residual tolerance, m/s */
    int max_iter;
    double omega;               /* over-relaxation of the normal update
                                   (1 = plain Gauss-Seidel) */
    const dda_cache *cache;     /* previous step's forces (warm start) */
    int ncache;
    double match_dist;          /* m: a cached force is reused within this */
    const double *wall_vel;     /* 3 per wall: wall velocity (m/s),
                                   NULL: all walls fixed */
} ccp_problem;

typedef struct ccp_result {
    int iterations;             /* sweeps (cone) / PC iterations (paper) /
                                   operator evaluations (apgd) */
    int outer;                  /* paper: compatibility iterations; apgd:
                                   updates of the friction term s */
    double residual;            /* m/s */
    int n_active;               /* contacts with p_n > 0 */
    double friction_work;       /* J dissipated this step (>= 0) */
    double normal_work;         /* J done by normal forces this step */
    double wall_work;           /* J done by moving walls this step */
} ccp_result;

typedef struct ccp_ws ccp_ws;
ccp_ws *ccp_ws_alloc(int max_contacts, int nb);
void ccp_ws_free(ccp_ws *w);

/* Return 0 on convergence, 1 if max_iter was reached (best forces kept). */
int ccp_solve_cone(ccp_problem *pr, ccp_ws *w, ccp_result *res);
int ccp_solve_paper(ccp_problem *pr, ccp_ws *w, ccp_result *res);
/* The same law as ccp_solve_cone (exact Coulomb, isotropic cone) by
 * accelerated projected gradient descent with restarts (APGD) on De Saxce's
 * fixed point; stops on the natural-map residual (ccp_cone_residual) <= tol.
 * iterations counts operator evaluations (each about one PGS sweep). */
int ccp_solve_apgd(ccp_problem *pr, ccp_ws *w, ccp_result *res);
/* Natural-map residual (m/s) of the exact Coulomb law at the contacts'
 * forces p and the velocities pr->v (after any solve). */
double ccp_cone_residual(const ccp_problem *pr);

/* Position correction: dd (6 per body: the step's increments) is changed
 * so that every contact's linearised end gap g0 + J dd >= -tol_pos.
 * Returns the number of sweeps. */
int ccp_project(ccp_problem *pr, double *dd, double tol_pos, int max_iter);

/* Store this step's forces (world vectors) for the next warm start; returns
 * the number stored (<= cap), in contact order. */
int ccp_store_cache(const ccp_problem *pr, dda_cache *cache, int cap);

#endif
