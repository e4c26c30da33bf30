/* shdda/traj.h -- the trajectory file written by sh-dda (HDF5 "shdda-trajectory",
 * format version 1; layout in docs/FORMATS.md, section "Trajectory file").
 *
 * Units: SI (m, kg, s, rad, N, J).  Frames are appended as the run goes; the
 * file is written under a temporary name and renamed into place by
 * sh_traj_close (also after a failed run, so that the frames up to the last
 * good step survive; the root attribute "status" then says why it stopped).
 *
 * Per frame: step, time, body poses (pos = world centroid, unit quaternion
 * w,x,y,z body -> world, as sh_pose), velocities (m/s), angular velocities
 * (rad/s, world frame), energies, solver statistics, and the contacts of
 * that step (bodies, point, normal, gap, force).  Contacts are stored flat
 * with a per-frame offset (contact_start[f] .. contact_start[f] +
 * contact_count[f] - 1).
 */
#ifndef SHDDA_TRAJ_H
#define SHDDA_TRAJ_H

#include <stddef.h>
#include "shdda/status.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SH_TRAJ_FORMAT "shdda-trajectory"
#define SH_TRAJ_FORMAT_VERSION 1

/* Energy bookkeeping, J.  total = kinetic + potential; the work terms are
 * cumulative since the start of the run (dissipation is positive). */
typedef struct sh_energy {
    double kinetic;         /* 1/2 m v^2 + 1/2 omega . L, all free bodies */
    double potential;       /* -m g . x (0 without gravity) */
    double friction_work;   /* cumulative energy dissipated by friction */
    double wall_work;       /* cumulative work done BY prescribed walls */
    double contact_work;    /* cumulative normal-contact work (<= 0 means
                               the contact model dissipated energy) */
} sh_energy;

/* Solver statistics of one step. */
typedef struct sh_step_stats {
    int n_contacts;         /* active + speculative contacts this step */
    int n_active;           /* contacts carrying force */
    int iterations;         /* contact solver iterations */
    double residual;        /* final solver residual (m/s, a velocity) */
    double max_overlap;     /* largest overlap measured this step, m (>= 0) */
    int narrow_iter_max;    /* largest closest-point iteration count */
    int warm_runs;          /* narrow phase: Newton runs from the last step's
                               contacts that this step's vertex search had
                               not found again */
    int warm_found;         /* of those, contacts found (the vertex search
                               had lost them) */
} sh_step_stats;

/* One contact as stored (world frame). */
typedef struct sh_traj_contact {
    int body_a, body_b;     /* body_b < 0: wall number -1 - body_b */
    double point[3];        /* contact point (midpoint of AB), m */
    double normal[3];       /* unit, from B into A */
    double gap;             /* signed gap at the start of the step, m */
    double force[3];        /* force on A (on B: minus this), N */
} sh_traj_contact;

typedef struct sh_traj sh_traj;     /* an open trajectory being written */

/* Create path (via a temporary name), embed the scene file scene_path
 * byte for byte (provenance, and what --restart and sh-export read),
 * record the command line.  n_bodies fixes the frame layout. */
int sh_traj_create(sh_traj **t, const char *path, const char *scene_path,
                   int n_bodies, const char *command_line, sh_status *st);

/* Append a frame.  pos, vel, omega: 3*n_bodies; quat: 4*n_bodies;
 * contacts: n_contacts entries (may be NULL when 0). */
int sh_traj_append(sh_traj *t, long step, double time, const double *pos,
                   const double *quat, const double *vel, const double *omega,
                   const sh_energy *e, const sh_step_stats *s,
                   int n_contacts, const sh_traj_contact *contacts,
                   sh_status *st);

/* Finish: write the root "status" attribute ("complete" or the message of
 * the failure), close, rename into place.  Frees t.  status_msg NULL means
 * complete. */
int sh_traj_close(sh_traj *t, const char *status_msg, sh_status *st);

/* Abandon: close and remove the temporary file (t freed; NULL safe). */
void sh_traj_abort(sh_traj *t);

/* ---- reading (for sh-export, sh-info, tests) ------------------------------*/
typedef struct sh_traj_data {
    int n_bodies;
    long n_frames;
    long *step;             /* n_frames */
    double *time;           /* n_frames */
    double *pos, *quat, *vel, *omega;   /* n_frames x n_bodies x 3 (quat 4) */
    sh_energy *energy;      /* n_frames */
    sh_step_stats *stats;   /* n_frames */
    long *contact_start;    /* n_frames */
    int *contact_count;     /* n_frames */
    long n_contacts;
    sh_traj_contact *contacts;  /* n_contacts */
    unsigned char *scene_bytes; /* the embedded scene file */
    size_t scene_size;
    char status[256];       /* "complete" or why the run stopped */
} sh_traj_data;

int sh_traj_read(const char *path, sh_traj_data **out, sh_status *st);
void sh_traj_data_free(sh_traj_data *d);    /* NULL is safe */
/* Write the embedded scene to a file (e.g. a temporary path) so that
 * sh_scene_read can load it. */
int sh_traj_extract_scene(const sh_traj_data *d, const char *path,
                          sh_status *st);

#ifdef __cplusplus
}
#endif
#endif
