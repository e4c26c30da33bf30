/* Scene -> DDA model and initial state (see shdda/dda.h). */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "shdda/scene.h"
#include "shdda/mass.h"
#include "dda_internal.h"

void sh_dda_opts_default(sh_dda_opts *o)
{
    memset(o, 0, sizeof *o);
    o->dt = NAN;
    o->n_steps = -1;
    o->solver = -1;
    o->gamma = NAN;
    o->beta = NAN;
    o->d_contact = NAN;
    o->d_overlap = NAN;
    o->tol = NAN;
    o->max_iter = 1000;
    o->max_contacts = 0;
    o->nthreads = 1;
    o->overlap_k = 0.4;
    o->max_move = 0.25;
}

/* body-frame inertia of shape s scaled by `scale` with density rho */
static void body_inertia(const sh_mass *ms, double rho, double scale,
                         double *mass, double I[9])
{
    double s3 = scale * scale * scale, s5 = s3 * scale * scale;
    *mass = rho * s3 * ms->volume;
    for (int k = 0; k < 9; k++)
        I[k] = rho * s5 * ms->inertia[k];
}

static int inv3(const double A[9], double B[9])
{
    double d = A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) +
               A[2] * (A[3] * A[7] - A[4] * A[6]);
    if (!(fabs(d) > 0) || !isfinite(d))
        return -1;
    B[0] = (A[4] * A[8] - A[5] * A[7]) / d;
    B[1] = (A[2] * A[7] - A[1] * A[8]) / d;
    B[2] = (A[1] * A[5] - A[2] * A[4]) / d;
    B[3] = (A[5] * A[6] - A[3] * A[8]) / d;
    B[4] = (A[0] * A[8] - A[2] * A[6]) / d;
    B[5] = (A[2] * A[3] - A[0] * A[5]) / d;
    B[6] = (A[3] * A[7] - A[4] * A[6]) / d;
    B[7] = (A[1] * A[6] - A[0] * A[7]) / d;
    B[8] = (A[0] * A[4] - A[1] * A[3]) / d;
    return 0;
}

int dda_model_alloc_parts(sh_dda_model *m, sh_status *st); /* lib/dda.c */

int sh_dda_model_build(const struct sh_scene *sc, const sh_dda_opts *o,
                       sh_dda_model **out, sh_status *st)
{
    sh_init();
    *out = NULL;
    sh_dda_opts def;
    if (!o) {
        sh_dda_opts_default(&def);
        o = &def;
    }
    int rc = sh_scene_validate(sc, st);
    if (rc)
        return rc;
    if (sc->n_bodies < 1)
        return sh_status_set(st, SH_EINVAL, "the scene has no bodies");
    const sh_run *run = &sc->run;
    double dt = isfinite(o->dt) ? o->dt : run->dt;
    long nsteps = o->n_steps >= 0 ? o->n_steps : run->n_steps;
    if (!(dt > 0) || !isfinite(dt))
        return sh_status_set(st, SH_EINVAL, "time step dt %g is not positive (set it in the scene or with --dt)", dt);
    if (nsteps < 0)
        return sh_status_set(st, SH_EINVAL, "number of steps not set (scene or --steps)");
    double gamma = isfinite(o->gamma) ? o->gamma : run->newmark_gamma;
    double beta = isfinite(o->beta) ? o->beta : run->newmark_beta;
    if (!isfinite(gamma)) gamma = 1.0;
    if (!isfinite(beta)) beta = 0.5;
    if (!(gamma >= 0.5) || !(beta >= 0.5 * gamma - 1e-12) || !isfinite(gamma) || !isfinite(beta))
        return sh_status_set(st, SH_EINVAL,
                             "Newmark gamma %g, beta %g: need gamma >= 1/2 and beta >= gamma/2 "
                             "(unconditionally stable)", gamma, beta);
    sh_dda_model *m = calloc(1, sizeof *m);
    if (!m)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    m->nb = sc->n_bodies;
    m->nshapes = sc->n_shapes;
    m->nmat = sc->n_materials;
    m->nw = sc->n_walls;
    m->dt = dt;
    m->nsteps = nsteps;
    m->gamma = gamma;
    m->beta = beta;
    m->solver = o->solver >= 0 ? o->solver
              : !strcmp(run->solver, "paper") ? SH_SOLVER_PAPER
              : !strcmp(run->solver, "pgs")   ? SH_SOLVER_PGS
              : !strcmp(run->solver, "apgd")  ? SH_SOLVER_APGD
                                              : SH_SOLVER_CONE;
    if (m->solver < 0 || m->solver > SH_SOLVER_APGD) {
        free(m);
        return sh_status_set(st, SH_EINVAL, "solver %d unknown", o->solver);
    }
    /* the cone law by its default method unless one is named */
    m->cone_method = m->solver == SH_SOLVER_PGS || m->solver == SH_SOLVER_APGD ? m->solver : DDA_CONE_DEFAULT;
    if (m->solver != SH_SOLVER_PAPER)
        m->solver = SH_SOLVER_CONE;
    m->has_gravity = run->has_gravity;
    for (int k = 0; k < 3; k++)
        m->g[k] = run->has_gravity ? run->gravity[k] : 0.0;
    m->max_iter = o->max_iter > 0 ? o->max_iter : 1000;
    /* the narrow phase keeps no per-pair cache since 2026-12-18 (the cached
     * search never hit and widened every search, docs/DDA.md):
     * o->no_pair_cache has no effect; the last step's contacts seed it
     * instead (state seeds) */
    m->both_sides = !o->one_sided_search;
    m->nthreads = o->nthreads > 0 ? o->nthreads : 1;
    m->correct_overlap = o->correct_overlap;
    m->overlap_k = o->overlap_k > 0 ? o->overlap_k : 0.4;
    m->max_move = o->max_move > 0 ? o->max_move : 0.25;
    if (!(o->restitution >= 0 && o->restitution <= 1)) {
        free(m);
        return sh_status_set(st, SH_EINVAL, "restitution %g is not in [0, 1]", o->restitution);
    }
    m->restitution = o->restitution;
    m->max_contacts = o->max_contacts > 0 ? o->max_contacts : 64 * m->nb + 16 * m->nw + 64;

    int nb = m->nb;
    m->shapes = calloc(m->nshapes, sizeof *m->shapes);
    m->shape = calloc(3 * (size_t)nb, sizeof(int));
    m->scale = calloc((size_t)nb * 28, sizeof(double));
    m->mu = calloc(2 * (size_t)m->nmat * m->nmat, sizeof(double));
    m->walls = calloc(m->nw ? m->nw : 1, sizeof *m->walls);
    if (!m->shapes || !m->shape || !m->scale || !m->mu || !m->walls) {
        sh_dda_model_free(m);
        return sh_status_set(st, SH_ENOMEM, "out of memory for %d bodies", nb);
    }
    m->material = m->shape + nb;
    m->motion = m->material + nb;
    m->mass = m->scale + nb;
    m->inv_mass = m->mass + nb;
    m->r_in = m->inv_mass + nb;
    m->r_out = m->r_in + nb;
    m->Ib = m->r_out + nb;
    m->Ib_inv = m->Ib + 9 * (size_t)nb;
    m->presc_vel = m->Ib_inv + 9 * (size_t)nb;
    m->presc_omega = m->presc_vel + 3 * (size_t)nb;
    m->coh = m->mu + (size_t)m->nmat * m->nmat;
    for (int i = 0; i < m->nshapes; i++) {
        m->shapes[i] = sh_shape_copy(sc->shapes[i]);
        if (!m->shapes[i]) {
            sh_dda_model_free(m);
            return sh_status_set(st, SH_ENOMEM, "out of memory copying shape %d", i);
        }
        if (o->paper_simplex) {
            /* paper's simplex integration on the 65 x 65 mesh (for
             * reproduction); keep the exact centroid convention of the
             * pose (the pose refers to the exact centroid) */
            sh_mass ms;
            if ((rc = sh_mass_simplex(m->shapes[i], 65, 65, &ms, st))) {
                sh_dda_model_free(m);
                return rc;
            }
            m->shapes[i]->mass.volume = ms.volume;
            memcpy(m->shapes[i]->mass.inertia, ms.inertia, sizeof ms.inertia);
        }
    }
    double size_min = INFINITY;
    for (int i = 0; i < nb; i++) {
        const sh_body *b = &sc->bodies[i];
        const sh_shape *s = m->shapes[b->shape];
        m->shape[i] = b->shape;
        m->material[i] = b->material;
        m->motion[i] = b->motion;
        m->scale[i] = b->pose.scale;
        double rho = sc->materials[b->material].density;
        body_inertia(&s->mass, rho, b->pose.scale, &m->mass[i], m->Ib + 9 * (size_t)i);
        double rb = sc->r_bound ? sc->r_bound[b->shape] : s->mass.r_max;
        m->r_out[i] = b->pose.scale * (rb > 0 ? rb : s->mass.r_max);
        m->r_in[i] = b->pose.scale * s->mass.r_min;
        if (b->motion == SH_MOTION_FREE) {
            m->inv_mass[i] = 1.0 / m->mass[i];
            if (inv3(m->Ib + 9 * (size_t)i, m->Ib_inv + 9 * (size_t)i)) {
                sh_dda_model_free(m);
                return sh_status_set(st, SH_EINVAL, "body %d: singular inertia tensor", i);
            }
            if (m->r_in[i] < size_min)
                size_min = m->r_in[i];
        } else {
            m->inv_mass[i] = 0.0;
            memset(m->Ib_inv + 9 * (size_t)i, 0, 9 * sizeof(double));
            if (b->motion == SH_MOTION_PRESCRIBED) {
                memcpy(m->presc_vel + 3 * (size_t)i, b->vel, 3 * sizeof(double));
                memcpy(m->presc_omega + 3 * (size_t)i, b->omega, 3 * sizeof(double));
            }
        }
    }
    if (!isfinite(size_min)) { /* no free body: use the smallest body */
        for (int i = 0; i < nb; i++)
            if (m->r_in[i] < size_min) size_min = m->r_in[i];
    }
    m->size_min = size_min;
    m->d_contact = o->d_contact;
    m->d_overlap = isfinite(o->d_overlap) ? o->d_overlap
                 : isfinite(run->d_overlap) ? run->d_overlap : 1e-3 * size_min;
    if (!isfinite(m->d_contact) && isfinite(run->d_contact))
        m->d_contact = run->d_contact;
    m->tol = isfinite(o->tol) && o->tol > 0 ? o->tol : 1e-10 * size_min;
    m->any_friction = 0;
    for (int a = 0; a < m->nmat; a++)
        for (int b = 0; b < m->nmat; b++) {
            double mu, c;
            sh_scene_contact_params(sc, a, b, &mu, &c);
            m->mu[a * m->nmat + b] = mu;
            m->coh[a * m->nmat + b] = c;
            if (mu > 0 || c > 0)
                m->any_friction = 1;
        }
    for (int k = 0; k < m->nw; k++) {
        const sh_scene_wall *w = &sc->walls[k];
        dda_wall *d = &m->walls[k];
        d->kind = w->kind == SH_SCENE_WALL_PLANE ? 0 : 1;
        d->material = w->material;
        d->moving = w->motion == SH_MOTION_PRESCRIBED;
        memcpy(d->vel, w->vel, sizeof d->vel);
        memcpy(d->p, w->point, sizeof d->p);
        memcpy(d->n, w->normal, sizeof d->n);
        d->nv = 0;
        if (d->kind == 1) {
            if (w->nvert > DDA_MAXV) {
                sh_dda_model_free(m);
                return sh_status_set(st, SH_EINVAL, "wall %d: %d vertices (at most %d)", k, w->nvert, DDA_MAXV);
            }
            d->nv = w->nvert;
            memcpy(d->v, w->vert, 3 * (size_t)w->nvert * sizeof(double));
        }
    }
    if ((rc = dda_model_alloc_parts(m, st))) {
        sh_dda_model_free(m);
        return rc;
    }
    *out = m;
    return SH_OK;
}

int dda_state_alloc(const sh_dda_model *m, sh_dda_state **out); /* lib/dda.c */

int sh_dda_state_init(const sh_dda_model *m, const struct sh_scene *sc,
                      sh_dda_state **out, sh_status *st)
{
    *out = NULL;
    if (sc->n_bodies != m->nb)
        return sh_status_set(st, SH_EUSAGE, "scene has %d bodies, model %d", sc->n_bodies, m->nb);
    sh_dda_state *s;
    if (dda_state_alloc(m, &s))
        return sh_status_set(st, SH_ENOMEM, "out of memory for the state");
    for (int i = 0; i < m->nb; i++) {
        const sh_body *b = &sc->bodies[i];
        memcpy(s->pos + 3 * i, b->pose.pos, 3 * sizeof(double));
        double qn = sqrt(b->pose.q[0] * b->pose.q[0] + b->pose.q[1] * b->pose.q[1] +
                         b->pose.q[2] * b->pose.q[2] + b->pose.q[3] * b->pose.q[3]);
        for (int k = 0; k < 4; k++)
            s->q[4 * i + k] = b->pose.q[k] / qn;
        if (b->motion == SH_MOTION_FIXED) {
            memset(s->vel + 3 * i, 0, 3 * sizeof(double));
            memset(s->omega + 3 * i, 0, 3 * sizeof(double));
        } else {
            memcpy(s->vel + 3 * i, b->vel, 3 * sizeof(double));
            memcpy(s->omega + 3 * i, b->omega, 3 * sizeof(double));
        }
    }
    *out = s;
    return SH_OK;
}
