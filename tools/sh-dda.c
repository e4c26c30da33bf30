/* sh-dda -- step a scene of SH-bodies by DDA and write a trajectory.
 * Thin main: options -> sh_dda_opts, the library steps, this file only
 * loops, writes frames/checkpoints and reports progress. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "cli.h"
#include "shdda/scene.h"
#include "shdda/dda.h"
#include "shdda/traj.h"

typedef struct dda_cli {
    sh_dda_opts o;
    long output_every;
    long checkpoint_every;
    const char *checkpoint;
    const char *restart;
} dda_cli;

enum { OPT_STEPS = CLI_OPT_TOOL, OPT_DT, OPT_SOLVER, OPT_OUT_EVERY, OPT_CK_EVERY, OPT_CK,
       OPT_RESTART, OPT_TOL, OPT_MAXIT, OPT_DCONTACT, OPT_DOVERLAP, OPT_GAMMA, OPT_BETA,
       OPT_SIMPLEX, OPT_MAXC, OPT_REST, OPT_ONESIDED };

static const char usage[] = "Usage: sh-dda SCENE.h5 -o TRAJ.h5 [options]\n";
static const char help[] =
"Run the discontinuous deformation analysis of the scene's SH-bodies (Fan et\n"
"al. 2019) and write the trajectory (docs/FORMATS.md).  Settings default to\n"
"the scene's run group; options override them.  Progress (steps/s, contacts,\n"
"largest overlap, energy) goes to stderr unless -q.  On a failure (non-finite\n"
"state, time step too large, solver not converging) the trajectory is kept up\n"
"to the last good step, its status attribute says why, and the exit status\n"
"is 1.\n"
"\n"
"Options:\n"
"      --steps N           number of steps (default: the scene's)\n"
"      --dt S              time step, s\n"
"      --solver KIND       cone (default: isotropic Coulomb cone, velocity-\n"
"                          level contacts, by its default method), pgs or\n"
"                          apgd (the same law by projected Gauss-Seidel or\n"
"                          by accelerated projected gradient descent with\n"
"                          restarts), or paper (the paper's position-level\n"
"                          gap condition, fixed tangent, projection-\n"
"                          contraction inside the compatibility iteration,\n"
"                          separation-based overlap correction, k = 0.4)\n"
"      --output-every K    write a frame every K steps (default: scene, or\n"
"                          every 10 steps)\n"
"      --checkpoint FILE   write checkpoints to FILE (overwritten each time)\n"
"      --checkpoint-every K  every K steps (default: scene's, else only at the end)\n"
"      --restart FILE      continue from a checkpoint (bit-identical to an\n"
"                          uninterrupted run); --steps counts from step 0\n"
"      --tol M             contact solver residual, m (default 1e-10 x the\n"
"                          smallest grain radius, per step)\n"
"      --max-iter N        contact solver iteration cap (default 1000)\n"
"      --d-contact M       contact detection distance, m (default: from the\n"
"                          predicted motion of each pair in the step)\n"
"      --d-overlap M       overlap warning threshold, m (default 1e-3 x the\n"
"                          smallest grain radius, per step)\n"
"      --gamma G, --beta B Newmark parameters (default 1 and 0.5, the paper's)\n"
"      --max-contacts N    contact capacity (default 64 per body)\n"
"      --paper-mass        mass properties by the paper's simplex integration\n"
"      --restitution E     normal restitution in [0, 1] (default 0, plastic\n"
"                          impacts; the paper's position-level contact with\n"
"                          --solver paper is close to elastic)\n"
"      --one-sided-search  seed body-body contacts from one body's vertices\n"
"                          only: about 1/3 less CPU, but penetrations of a\n"
"                          few % of a radius can go unseen in dense piles\n"
"                          (default: both bodies)\n";

static const struct option longopts[] = {
    {"steps", required_argument, NULL, OPT_STEPS},
    {"dt", required_argument, NULL, OPT_DT},
    {"solver", required_argument, NULL, OPT_SOLVER},
    {"output-every", required_argument, NULL, OPT_OUT_EVERY},
    {"checkpoint-every", required_argument, NULL, OPT_CK_EVERY},
    {"checkpoint", required_argument, NULL, OPT_CK},
    {"restart", required_argument, NULL, OPT_RESTART},
    {"tol", required_argument, NULL, OPT_TOL},
    {"max-iter", required_argument, NULL, OPT_MAXIT},
    {"d-contact", required_argument, NULL, OPT_DCONTACT},
    {"d-overlap", required_argument, NULL, OPT_DOVERLAP},
    {"gamma", required_argument, NULL, OPT_GAMMA},
    {"beta", required_argument, NULL, OPT_BETA},
    {"max-contacts", required_argument, NULL, OPT_MAXC},
    {"paper-mass", no_argument, NULL, OPT_SIMPLEX},
    {"restitution", required_argument, NULL, OPT_REST},
    {"one-sided-search", no_argument, NULL, OPT_ONESIDED},
    {NULL, 0, NULL, 0},
};

static int handle(cli_common *c, int id, const char *arg, void *ctx)
{
    dda_cli *d = ctx;
    long v;
    int rc = 0;
    switch (id) {
    case OPT_STEPS: rc = cli_parse_long(c, "--steps", arg, 0, 1000000000L, &d->o.n_steps); break;
    case OPT_DT: rc = cli_parse_double(c, "--dt", arg, 1e-300, 1e30, &d->o.dt); break;
    case OPT_SOLVER:
        if (!strcmp(arg, "cone")) d->o.solver = SH_SOLVER_CONE;
        else if (!strcmp(arg, "pgs")) d->o.solver = SH_SOLVER_PGS;
        else if (!strcmp(arg, "apgd")) d->o.solver = SH_SOLVER_APGD;
        else if (!strcmp(arg, "paper")) d->o.solver = SH_SOLVER_PAPER;
        else return cli_usage_error(c, "--solver: unknown solver (%s); use cone, pgs, apgd or paper", arg);
        break;
    case OPT_OUT_EVERY: rc = cli_parse_long(c, "--output-every", arg, 1, 1000000000L, &d->output_every); break;
    case OPT_CK_EVERY: rc = cli_parse_long(c, "--checkpoint-every", arg, 1, 1000000000L, &d->checkpoint_every); break;
    case OPT_CK: d->checkpoint = arg; break;
    case OPT_RESTART: d->restart = arg; break;
    case OPT_TOL: rc = cli_parse_double(c, "--tol", arg, 1e-300, 1e30, &d->o.tol); break;
    case OPT_MAXIT: rc = cli_parse_long(c, "--max-iter", arg, 1, 100000000L, &v); d->o.max_iter = (int)v; break;
    case OPT_DCONTACT: rc = cli_parse_double(c, "--d-contact", arg, 0, 1e30, &d->o.d_contact); break;
    case OPT_DOVERLAP: rc = cli_parse_double(c, "--d-overlap", arg, 1e-300, 1e30, &d->o.d_overlap); break;
    case OPT_GAMMA: rc = cli_parse_double(c, "--gamma", arg, 0.5, 10, &d->o.gamma); break;
    case OPT_BETA: rc = cli_parse_double(c, "--beta", arg, 0.0, 10, &d->o.beta); break;
    case OPT_MAXC: rc = cli_parse_long(c, "--max-contacts", arg, 1, 100000000L, &v); d->o.max_contacts = (int)v; break;
    case OPT_SIMPLEX: d->o.paper_simplex = 1; break;
    case OPT_REST: rc = cli_parse_double(c, "--restitution", arg, 0, 1, &d->o.restitution); break;
    case OPT_ONESIDED: d->o.one_sided_search = 1; break;
    default: return cli_usage_error(c, "unknown option");
    }
    return rc;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int write_frame(sh_traj *t, const sh_dda_model *m, const sh_dda_state *s, const sh_dda_ws *w,
                       const sh_step_stats *ss, sh_traj_contact *cbuf, int ccap, sh_status *st)
{
    sh_energy e;
    sh_dda_state_energy(m, s, &e);
    int nc = w ? sh_dda_last_contacts(w, s, cbuf, ccap) : 0;
    return sh_traj_append(t, sh_dda_state_step(s), sh_dda_state_time(s), sh_dda_state_pos(s),
                          sh_dda_state_quat(s), sh_dda_state_vel(s), sh_dda_state_omega(s), &e, ss, nc,
                          nc ? cbuf : NULL, st);
}

int main(int argc, char **argv)
{
    dda_cli d;
    memset(&d, 0, sizeof d);
    sh_dda_opts_default(&d.o);
    d.output_every = -1;
    d.checkpoint_every = -1;
    cli_common c;
    cli_tool tool = {"sh-dda", usage, help, "", longopts, handle, &d};
    int first;
    cli_parse(argc, argv, &tool, &c, &first);
    if (argc - first != 1) {
        int rc = cli_usage_error(&c, argc - first < 1 ? "no scene file given" : "one scene file only");
        cli_free(&c);
        return rc;
    }
    const char *scene_path = argv[first];
    if (!c.output) {
        int rc = cli_usage_error(&c, "no output file (-o TRAJ.h5)");
        cli_free(&c);
        return rc;
    }
    int rc = cli_check_input(&c, scene_path);
    if (!rc) rc = cli_check_output(&c, c.output);
    if (!rc && d.restart) rc = cli_check_input(&c, d.restart);
    if (rc) {
        cli_free(&c);
        return rc;
    }
    d.o.nthreads = c.threads > 0 ? c.threads : 1;
    sh_status st;
    sh_scene *sc = NULL;
    sh_dda_model *m = NULL;
    sh_dda_state *s = NULL;
    sh_dda_ws *w = NULL;
    sh_traj *t = NULL;
    sh_traj_contact *cbuf = NULL;
    int exit_code = 0;
    if ((rc = sh_scene_read(scene_path, &sc, &st))) {
        exit_code = cli_status(&c, scene_path, &st);
        goto done;
    }
    if ((rc = sh_dda_model_build(sc, &d.o, &m, &st)) || (rc = sh_dda_state_init(m, sc, &s, &st))) {
        exit_code = cli_status(&c, scene_path, &st);
        goto done;
    }
    if (!(w = sh_dda_ws_alloc(m))) {
        exit_code = cli_error(&c, scene_path, "out of memory for the workspace");
        goto done;
    }
    if (d.restart && (rc = sh_dda_checkpoint_read(d.restart, m, s, &st))) {
        exit_code = cli_status(&c, d.restart, &st);
        goto done;
    }
    long out_every = d.output_every > 0 ? d.output_every
                   : sc->run.output_every > 0 ? sc->run.output_every : 10;
    long ck_every = d.checkpoint_every > 0 ? d.checkpoint_every
                  : sc->run.checkpoint_every > 0 ? sc->run.checkpoint_every : -1;
    long nsteps = sh_dda_model_nsteps(m);
    int ccap = 64 * sh_dda_model_nbodies(m) + 1024;
    cbuf = malloc(ccap * sizeof *cbuf);
    if (!cbuf || (rc = sh_traj_create(&t, c.output, scene_path, sh_dda_model_nbodies(m), c.command_line, &st))) {
        exit_code = cbuf ? cli_status(&c, c.output, &st) : cli_error(&c, c.output, "out of memory");
        goto done;
    }
    sh_step_stats ss;
    memset(&ss, 0, sizeof ss);
    if (!d.restart && (rc = write_frame(t, m, s, NULL, &ss, cbuf, ccap, &st))) {
        exit_code = cli_status(&c, c.output, &st);
        goto done;
    }
    double t0 = now(), tlast = t0, max_ov = 0;
    /* the step of the trajectory's last frame (a restart's file starts
     * after the checkpoint's step); a failed step is never written */
    long last_frame = d.restart ? -1 : sh_dda_state_step(s);
    long done_steps = 0, warm_found = 0;
    int ov_warned = 0;
    const char *fail_msg = NULL;
    while (sh_dda_state_step(s) < nsteps) {
        rc = sh_dda_step(m, s, w, &ss, &st);
        if (rc) {
            fail_msg = st.msg;
            break;
        }
        done_steps++;
        warm_found += ss.warm_found;
        if (ss.max_overlap > max_ov) max_ov = ss.max_overlap;
        if (ss.max_overlap > sh_dda_model_d_overlap(m) && !ov_warned) {
            cli_warn(&c, scene_path, "step %ld: overlap %.3g m exceeds d_overlap %.3g m (smaller --dt?)",
                     sh_dda_state_step(s), ss.max_overlap, sh_dda_model_d_overlap(m));
            ov_warned = 1;
        }
        long k = sh_dda_state_step(s);
        if (k % out_every == 0 || k == nsteps) {
            if ((rc = write_frame(t, m, s, w, &ss, cbuf, ccap, &st))) {
                fail_msg = st.msg;
                break;
            }
            last_frame = k;
        }
        if (d.checkpoint && ck_every > 0 && k % ck_every == 0 &&
            (rc = sh_dda_checkpoint_write(d.checkpoint, m, s, &st))) {
            fail_msg = st.msg;
            break;
        }
        double tn = now();
        if (!c.quiet && (tn - tlast > 1.0 || k == nsteps)) {
            sh_energy e;
            sh_dda_state_energy(m, s, &e);
            fprintf(stderr, "sh-dda: step %ld/%ld  %.0f steps/s  contacts %d  overlap max %.3g m  "
                    "energy %.6g J  solver %d it, residual %.2g m/s  warm-seed contacts %ld\n",
                    k, nsteps, done_steps / (tn - t0), ss.n_contacts, max_ov, e.kinetic + e.potential,
                    ss.iterations, ss.residual, warm_found);
            tlast = tn;
        }
    }
    if (!fail_msg && d.checkpoint && (rc = sh_dda_checkpoint_write(d.checkpoint, m, s, &st)))
        fail_msg = st.msg;
    if (fail_msg) {
        char msg[SH_STATUS_MSG_LEN];
        snprintf(msg, sizeof msg, "%s", fail_msg);
        if (last_frame >= 0)
            exit_code = cli_error(&c, scene_path, "%s (trajectory kept up to step %ld)", msg, last_frame);
        else
            exit_code = cli_error(&c, scene_path, "%s (trajectory has no frame)", msg);
        sh_status st2;
        if (sh_traj_close(t, msg, &st2))
            cli_status(&c, c.output, &st2);
        t = NULL;
        goto done;
    }
    if ((rc = sh_traj_close(t, NULL, &st))) {
        t = NULL;
        exit_code = cli_status(&c, c.output, &st);
        goto done;
    }
    t = NULL;
    if (!c.quiet)
        fprintf(stderr, "sh-dda: %ld steps in %.2f s; largest overlap %.3g m; trajectory %s\n", done_steps,
                now() - t0, max_ov, c.output);
done:
    if (t)
        sh_traj_abort(t);
    free(cbuf);
    sh_dda_ws_free(w);
    sh_dda_state_free(s);
    sh_dda_model_free(m);
    sh_scene_free(sc);
    cli_free(&c);
    return exit_code;
}
