/* The shdda trajectory file, HDF5 "shdda-trajectory" format version 1
 * (layout: docs/FORMATS.md, section "Trajectory file"; API: shdda/traj.h).
 *
 * Every per-frame and per-contact array is an extendible chunked dataset
 * whose first axis grows by one frame (or by the frame's contacts) per
 * sh_traj_append.  The writer keeps the number of committed frames and
 * contacts; a failed append leaves them unchanged and sh_traj_close trims
 * every dataset back to them, so the file is consistent even after a write
 * error half-way through a frame.
 *
 * Not thread-safe: the serial HDF5 library must not be entered from two
 * threads at once. */
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <hdf5.h>
#include "h5util.h"
#include "shdda/io.h"
#include "shdda/status.h"
#include "shdda/traj.h"

#define QUAT_TOL 1e-6   /* | |q| - 1 | accepted on reading */

static const char UNITS_DESC[] =
    "SI: length m, time s, mass kg, angle rad, force N, energy J; "
    "frames/pos = world centroid (m), frames/quat = unit quaternion "
    "(w, x, y, z) body -> world (x_world = pos + scale R(q) (x_body - "
    "centroid), scale from the embedded scene), frames/vel = centroid "
    "velocity (m/s), frames/omega = angular velocity, world frame (rad/s); "
    "contacts: point (m), unit normal from B into A, gap (m), force on A (N)";

/* ---- the dataset table -----------------------------------------------------
 * One row per extendible dataset: path, element type, per-row shape
 * (rank-1 trailing dims: 0 = none, -3 = (n_bodies, 3), -4 = (n_bodies, 4),
 * 3 = (3)), and which axis it grows along (frames or contacts). */
enum { T_F64, T_I64, T_I32 };
enum { ROW_SCALAR = 0, ROW_BODY3 = -3, ROW_BODY4 = -4, ROW_VEC3 = 3 };

typedef struct dspec {
    const char *group, *name;
    int type;
    int row;
    int per_contact;
} dspec;

enum {
    D_STEP, D_TIME, D_POS, D_QUAT, D_VEL, D_OMEGA, D_CSTART, D_CCOUNT,
    D_EKIN, D_EPOT, D_EFRIC, D_EWALL, D_ECONT,
    D_SNC, D_SNA, D_SIT, D_SRES, D_SOVL, D_SNIT,
    D_CA, D_CB, D_CPOINT, D_CNORMAL, D_CGAP, D_CFORCE,
    D_COUNT
};

static const dspec SPEC[D_COUNT] = {
    [D_STEP] = {"frames", "step", T_I64, ROW_SCALAR, 0},
    [D_TIME] = {"frames", "time", T_F64, ROW_SCALAR, 0},
    [D_POS] = {"frames", "pos", T_F64, ROW_BODY3, 0},
    [D_QUAT] = {"frames", "quat", T_F64, ROW_BODY4, 0},
    [D_VEL] = {"frames", "vel", T_F64, ROW_BODY3, 0},
    [D_OMEGA] = {"frames", "omega", T_F64, ROW_BODY3, 0},
    [D_CSTART] = {"frames", "contact_start", T_I64, ROW_SCALAR, 0},
    [D_CCOUNT] = {"frames", "contact_count", T_I32, ROW_SCALAR, 0},
    [D_EKIN] = {"energy", "kinetic", T_F64, ROW_SCALAR, 0},
    [D_EPOT] = {"energy", "potential", T_F64, ROW_SCALAR, 0},
    [D_EFRIC] = {"energy", "friction_work", T_F64, ROW_SCALAR, 0},
    [D_EWALL] = {"energy", "wall_work", T_F64, ROW_SCALAR, 0},
    [D_ECONT] = {"energy", "contact_work", T_F64, ROW_SCALAR, 0},
    [D_SNC] = {"stats", "n_contacts", T_I32, ROW_SCALAR, 0},
    [D_SNA] = {"stats", "n_active", T_I32, ROW_SCALAR, 0},
    [D_SIT] = {"stats", "iterations", T_I32, ROW_SCALAR, 0},
    [D_SRES] = {"stats", "residual", T_F64, ROW_SCALAR, 0},
    [D_SOVL] = {"stats", "max_overlap", T_F64, ROW_SCALAR, 0},
    [D_SNIT] = {"stats", "narrow_iter_max", T_I32, ROW_SCALAR, 0},
    [D_CA] = {"contacts", "body_a", T_I32, ROW_SCALAR, 1},
    [D_CB] = {"contacts", "body_b", T_I32, ROW_SCALAR, 1},
    [D_CPOINT] = {"contacts", "point", T_F64, ROW_VEC3, 1},
    [D_CNORMAL] = {"contacts", "normal", T_F64, ROW_VEC3, 1},
    [D_CGAP] = {"contacts", "gap", T_F64, ROW_SCALAR, 1},
    [D_CFORCE] = {"contacts", "force", T_F64, ROW_VEC3, 1},
};

static const char *const GROUPS[] = {"frames", "energy", "stats", "contacts"};
#define N_GROUPS 4

static hid_t file_type(int t)
{
    return t == T_F64 ? H5T_IEEE_F64LE : t == T_I64 ? H5T_STD_I64LE
                                                    : H5T_STD_I32LE;
}

static hid_t mem_type(int t)
{
    return t == T_F64 ? H5T_NATIVE_DOUBLE : t == T_I64 ? H5T_NATIVE_INT64
                                                       : H5T_NATIVE_INT32;
}

static size_t type_size(int t)
{
    return t == T_I32 ? 4 : 8;
}

/* Rank and trailing dims of a dataset for n bodies. */
static int spec_dims(const dspec *s, int n, hsize_t tail[2])
{
    switch (s->row) {
    case ROW_BODY3:
        tail[0] = (hsize_t)n;
        tail[1] = 3;
        return 3;
    case ROW_BODY4:
        tail[0] = (hsize_t)n;
        tail[1] = 4;
        return 3;
    case ROW_VEC3:
        tail[0] = 3;
        return 2;
    default:
        return 1;
    }
}

struct sh_traj {
    hid_t fid;
    hid_t d[D_COUNT];
    int n_bodies;
    hsize_t n_frames;       /* committed */
    hsize_t n_contacts;     /* committed */
    long last_step;
    double last_time;
    char *path, *tmp;
};

/* Set the first axis of dataset k to len. */
static int set_len(sh_traj *t, int k, hsize_t len)
{
    hsize_t dims[3], tail[2];
    int rank = spec_dims(&SPEC[k], t->n_bodies, tail);
    dims[0] = len;
    for (int j = 1; j < rank; j++)
        dims[j] = tail[j - 1];
    return H5Dset_extent(t->d[k], dims) < 0 ? -1 : 0;
}

/* Write `rows` rows at row offset `at` of dataset k (extent already set). */
static int write_rows(sh_traj *t, int k, hsize_t at, hsize_t rows,
                      const void *buf)
{
    if (rows == 0)
        return 0;
    hsize_t start[3] = {at, 0, 0}, count[3], tail[2];
    int rank = spec_dims(&SPEC[k], t->n_bodies, tail);
    count[0] = rows;
    for (int j = 1; j < rank; j++)
        count[j] = tail[j - 1];
    hid_t fs = -1, ms = -1;
    int ok = 0;
    if ((fs = H5Dget_space(t->d[k])) >= 0 &&
        H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, NULL, count, NULL) >= 0 &&
        (ms = H5Screate_simple(rank, count, NULL)) >= 0 &&
        H5Dwrite(t->d[k], mem_type(SPEC[k].type), ms, fs, H5P_DEFAULT, buf) >= 0)
        ok = 1;
    h5u_close_id(&ms, H5Sclose);
    h5u_close_id(&fs, H5Sclose);
    return ok ? 0 : -1;
}

static int create_dset(sh_traj *t, hid_t grp, int k)
{
    const dspec *s = &SPEC[k];
    hsize_t tail[2], dims[3], maxd[3], chunk[3];
    int rank = spec_dims(s, t->n_bodies, tail);
    size_t row_elems = 1;
    dims[0] = 0;
    maxd[0] = H5S_UNLIMITED;
    for (int j = 1; j < rank; j++) {
        dims[j] = maxd[j] = chunk[j] = tail[j - 1];
        row_elems *= tail[j - 1];
    }
    /* up to 16 KiB and 256 rows per chunk along the growing axis (chunks are
     * allocated whole: small runs stay small); a row larger than 1 MiB is
     * also chunked along the bodies */
    size_t row_bytes = row_elems * type_size(s->type);
    hsize_t k0 = (hsize_t)(16384 / row_bytes);
    chunk[0] = k0 < 1 ? 1 : k0 > 256 ? 256 : k0;
    if (rank == 3 && row_bytes > (1u << 20))
        chunk[1] = (hsize_t)((1u << 20) / (tail[1] * type_size(s->type)));
    hid_t sp = -1, pl = -1, d = -1;
    if ((sp = H5Screate_simple(rank, dims, maxd)) >= 0 &&
        (pl = H5Pcreate(H5P_DATASET_CREATE)) >= 0 &&
        H5Pset_obj_track_times(pl, 0) >= 0 &&
        H5Pset_chunk(pl, rank, chunk) >= 0)
        d = H5Dcreate2(grp, s->name, file_type(s->type), sp, H5P_DEFAULT, pl,
                       H5P_DEFAULT);
    h5u_close_id(&pl, H5Pclose);
    h5u_close_id(&sp, H5Sclose);
    t->d[k] = d;
    return d < 0 ? -1 : 0;
}

/* Read a whole (small) file into memory. */
static int slurp(const char *path, unsigned char **buf, size_t *size,
                 sh_status *st)
{
    *buf = NULL;
    *size = 0;
    FILE *f = fopen(path, "rb");
    if (!f)
        return sh_status_set(st, SH_EIO, "%s: cannot open: %s", path,
                             strerror(errno));
    struct stat sb;
    if (fstat(fileno(f), &sb) != 0 || !S_ISREG(sb.st_mode)) {
        fclose(f);
        return sh_status_set(st, SH_EIO, "%s: not a regular file", path);
    }
    size_t n = (size_t)sb.st_size;
    unsigned char *b = malloc(n ? n : 1);
    if (!b) {
        fclose(f);
        return sh_status_set(st, SH_ENOMEM, "%s: out of memory (%zu bytes)",
                             path, n);
    }
    if (n && fread(b, 1, n, f) != n) {
        int e = errno;
        free(b);
        fclose(f);
        return sh_status_set(st, SH_EIO, "%s: read error: %s", path,
                             e ? strerror(e) : "short read");
    }
    fclose(f);
    *buf = b;
    *size = n;
    return SH_OK;
}

static void traj_free(sh_traj *t)
{
    if (!t)
        return;
    for (int k = 0; k < D_COUNT; k++)
        h5u_close_id(&t->d[k], H5Dclose);
    h5u_close_id(&t->fid, H5Fclose);
    free(t->path);
    free(t->tmp);
    free(t);
}

/* ---- writing -------------------------------------------------------------*/

int sh_traj_create(sh_traj **out, const char *path, const char *scene_path,
                   int n_bodies, const char *command_line, sh_status *st)
{
    sh_init();
    if (out)
        *out = NULL;
    if (!out || !path || !*path)
        return sh_status_set(st, SH_EUSAGE, "sh_traj_create: NULL argument");
    if (n_bodies < 1)
        return sh_status_set(st, SH_EUSAGE,
                             "%s: number of bodies %d is not positive", path,
                             n_bodies);
    if ((size_t)n_bodies > (size_t)INT32_MAX / 8)
        return sh_status_set(st, SH_ERANGE, "%s: %d bodies is too many", path,
                             n_bodies);
    unsigned char *scene = NULL;
    size_t scene_size = 0;
    int rc;
    char *scene_hist = NULL;
    if (scene_path) {
        if ((rc = slurp(scene_path, &scene, &scene_size, st)) != SH_OK)
            return rc;
        sh_status hs;
        if (sh_h5_read_history(scene_path, &scene_hist, &hs) != SH_OK)
            scene_hist = NULL; /* not an shdda file: no history to pass on */
    }
    sh_traj *t = calloc(1, sizeof *t);
    if (t) {
        t->fid = -1;
        for (int k = 0; k < D_COUNT; k++)
            t->d[k] = -1;
    }
    size_t tl = strlen(path) + 64;
    char *hist = h5u_make_history(scene_hist, command_line);
    free(scene_hist);
    if (!t || !(t->tmp = malloc(tl)) || !(t->path = strdup(path)) || !hist) {
        free(hist);
        free(scene);
        traj_free(t);
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    }
    t->n_bodies = n_bodies;
    t->last_step = -1;
    t->last_time = -INFINITY;

    static unsigned counter = 0;
    for (int attempt = 0; attempt < 100 && t->fid < 0; attempt++) {
        unsigned c;
        #pragma omp atomic capture
        c = counter++;
        snprintf(t->tmp, tl, "%s.tmp.%ld.%u", path, (long)getpid(), c);
        if (access(t->tmp, F_OK) == 0)
            continue;
        t->fid = H5Fcreate(t->tmp, H5F_ACC_EXCL, H5P_DEFAULT, H5P_DEFAULT);
        if (t->fid < 0) {
            if (access(t->tmp, F_OK) == 0)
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
            free(scene);
            traj_free(t);
            return rc;
        }
    }
    if (t->fid < 0) {
        free(hist);
        free(scene);
        traj_free(t);
        return sh_status_set(st, SH_EIO, "%s: cannot create a temporary file",
                             path);
    }
    char creator[64];
    snprintf(creator, sizeof creator, "shdda %s", sh_version());
    const char *stage = "root attributes";
    hid_t g = -1, sp = -1, pl = -1, d = -1;
    if (h5u_write_str_attr(t->fid, "format", SH_TRAJ_FORMAT) < 0 ||
        h5u_write_int_attr(t->fid, "format_version",
                           SH_TRAJ_FORMAT_VERSION) < 0 ||
        h5u_write_str_attr(t->fid, "length_unit", "m") < 0 ||
        h5u_write_str_attr(t->fid, "units", UNITS_DESC) < 0 ||
        h5u_write_str_attr(t->fid, "history", hist) < 0 ||
        h5u_write_str_attr(t->fid, "creator", creator) < 0 ||
        h5u_write_str_attr(t->fid, "scene_source", scene_path ? scene_path : "") < 0 ||
        h5u_write_str_attr(t->fid, "status", "incomplete (being written)") < 0 ||
        h5u_write_int_attr(t->fid, "n_bodies", n_bodies) < 0)
        goto fail;
    stage = "/scene_file";
    {
        hsize_t n = scene_size;
        if ((sp = H5Screate_simple(1, &n, NULL)) < 0 ||
            (pl = H5Pcreate(H5P_DATASET_CREATE)) < 0 ||
            H5Pset_obj_track_times(pl, 0) < 0 ||
            (d = H5Dcreate2(t->fid, "scene_file", H5T_STD_U8LE, sp,
                            H5P_DEFAULT, pl, H5P_DEFAULT)) < 0 ||
            (n && H5Dwrite(d, H5T_NATIVE_UCHAR, H5S_ALL, H5S_ALL, H5P_DEFAULT,
                           scene) < 0))
            goto fail;
        h5u_close_id(&d, H5Dclose);
        h5u_close_id(&pl, H5Pclose);
        h5u_close_id(&sp, H5Sclose);
    }
    stage = "the datasets";
    for (int gi = 0; gi < N_GROUPS; gi++) {
        if ((g = h5u_make_group(t->fid, GROUPS[gi])) < 0)
            goto fail;
        for (int k = 0; k < D_COUNT; k++)
            if (strcmp(SPEC[k].group, GROUPS[gi]) == 0 &&
                create_dset(t, g, k) < 0)
                goto fail;
        h5u_close_id(&g, H5Gclose);
    }
    free(hist);
    free(scene);
    *out = t;
    sh_status_clear(st);
    return SH_OK;
fail: {
        char why[200];
        h5u_reason(why, sizeof why);
        h5u_close_id(&d, H5Dclose);
        h5u_close_id(&pl, H5Pclose);
        h5u_close_id(&sp, H5Sclose);
        h5u_close_id(&g, H5Gclose);
        rc = sh_status_set(st, SH_EIO, "%s: cannot write %s (HDF5: %s)", path,
                           stage, why);
        char *tmp = strdup(t->tmp);
        traj_free(t);
        if (tmp)
            unlink(tmp);
        free(tmp);
        free(hist);
        free(scene);
        return rc;
    }
}

static int finite_all(const double *v, size_t n, size_t *bad)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i])) {
            *bad = i;
            return 0;
        }
    return 1;
}

int sh_traj_append(sh_traj *t, long step, double time, const double *pos,
                   const double *quat, const double *vel, const double *omega,
                   const sh_energy *e, const sh_step_stats *s,
                   int n_contacts, const sh_traj_contact *contacts,
                   sh_status *st)
{
    if (!t || !pos || !quat || !vel || !omega || !e || !s)
        return sh_status_set(st, SH_EUSAGE, "sh_traj_append: NULL argument");
    if (n_contacts < 0 || (n_contacts > 0 && !contacts))
        return sh_status_set(st, SH_EUSAGE,
                             "sh_traj_append: bad contact list (%d)",
                             n_contacts);
    const char *path = t->path;
    long fr = (long)t->n_frames;
    int n = t->n_bodies;
    /* validate everything before touching the file */
    if (!isfinite(time))
        return sh_status_set(st, SH_EINVAL, "%s: frame %ld: time is %g", path,
                             fr, time);
    if (t->n_frames > 0 && (step <= t->last_step || time < t->last_time))
        return sh_status_set(st, SH_EINVAL,
                             "%s: frame %ld: step %ld / time %g does not "
                             "follow step %ld / time %g",
                             path, fr, step, time, t->last_step, t->last_time);
    static const char *const vn[4] = {"position", "quaternion", "velocity",
                                      "angular velocity"};
    const double *va[4] = {pos, quat, vel, omega};
    for (int a = 0; a < 4; a++) {
        size_t bad, w = a == 1 ? 4 : 3;
        if (!finite_all(va[a], w * (size_t)n, &bad))
            return sh_status_set(st, SH_EINVAL,
                                 "%s: frame %ld (step %ld): body %zu: %s "
                                 "component %zu is %g",
                                 path, fr, step, bad / w, vn[a], bad % w,
                                 va[a][bad]);
    }
    for (int i = 0; i < n; i++) {
        const double *q = quat + 4 * i;
        double nq = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        if (fabs(nq - 1) > QUAT_TOL)
            return sh_status_set(st, SH_EINVAL,
                                 "%s: frame %ld (step %ld): body %d: "
                                 "quaternion norm %.9g is not 1",
                                 path, fr, step, i, nq);
    }
    const double ev[5] = {e->kinetic, e->potential, e->friction_work,
                          e->wall_work, e->contact_work};
    static const char *const en[5] = {"kinetic", "potential", "friction_work",
                                      "wall_work", "contact_work"};
    for (int k = 0; k < 5; k++)
        if (!isfinite(ev[k]))
            return sh_status_set(st, SH_EINVAL,
                                 "%s: frame %ld (step %ld): energy %s is %g",
                                 path, fr, step, en[k], ev[k]);
    if (s->n_contacts < 0 || s->n_active < 0 || s->iterations < 0 ||
        s->narrow_iter_max < 0 || !(s->max_overlap >= 0) ||
        !isfinite(s->max_overlap) || isinf(s->residual))
        return sh_status_set(st, SH_EINVAL,
                             "%s: frame %ld (step %ld): bad solver statistics "
                             "(contacts %d, active %d, iterations %d, "
                             "residual %g, max_overlap %g, narrow %d)",
                             path, fr, step, s->n_contacts, s->n_active,
                             s->iterations, s->residual, s->max_overlap,
                             s->narrow_iter_max);
    for (int c = 0; c < n_contacts; c++) {
        const sh_traj_contact *k = &contacts[c];
        if (k->body_a < 0 || k->body_a >= n || k->body_b >= n ||
            k->body_b == k->body_a)
            return sh_status_set(st, SH_EINVAL,
                                 "%s: frame %ld (step %ld): contact %d: bad "
                                 "bodies %d, %d (%d bodies)",
                                 path, fr, step, c, k->body_a, k->body_b, n);
        double v[10];
        memcpy(v, k->point, sizeof k->point);
        memcpy(v + 3, k->normal, sizeof k->normal);
        v[6] = k->gap;
        memcpy(v + 7, k->force, sizeof k->force);
        size_t bad;
        if (!finite_all(v, 10, &bad))
            return sh_status_set(st, SH_EINVAL,
                                 "%s: frame %ld (step %ld): contact %d: %s is "
                                 "%g",
                                 path, fr, step, c,
                                 bad < 3 ? "point" : bad < 6 ? "normal"
                                 : bad == 6 ? "gap" : "force",
                                 v[bad]);
    }
    if ((hsize_t)n_contacts > (hsize_t)INT32_MAX - t->n_contacts)
        return sh_status_set(st, SH_ERANGE, "%s: too many contacts", path);

    /* gather the contact columns */
    int *ia = NULL, *ib = NULL;
    double *cp = NULL, *cn = NULL, *cg = NULL, *cf = NULL;
    if (n_contacts > 0) {
        size_t m = (size_t)n_contacts;
        ia = malloc(m * sizeof *ia);
        ib = malloc(m * sizeof *ib);
        cp = malloc(3 * m * sizeof *cp);
        cn = malloc(3 * m * sizeof *cn);
        cg = malloc(m * sizeof *cg);
        cf = malloc(3 * m * sizeof *cf);
        if (!ia || !ib || !cp || !cn || !cg || !cf) {
            free(ia), free(ib), free(cp), free(cn), free(cg), free(cf);
            return sh_status_set(st, SH_ENOMEM, "out of memory");
        }
        for (size_t c = 0; c < m; c++) {
            ia[c] = contacts[c].body_a;
            ib[c] = contacts[c].body_b;
            memcpy(cp + 3 * c, contacts[c].point, 3 * sizeof(double));
            memcpy(cn + 3 * c, contacts[c].normal, 3 * sizeof(double));
            cg[c] = contacts[c].gap;
            memcpy(cf + 3 * c, contacts[c].force, 3 * sizeof(double));
        }
    }
    int64_t step64 = step, cstart = (int64_t)t->n_contacts;
    int32_t ccount = n_contacts;
    int32_t sv[4] = {s->n_contacts, s->n_active, s->iterations,
                     s->narrow_iter_max};
    double res = s->residual, ovl = s->max_overlap;
    const void *fbuf[D_COUNT] = {
        [D_STEP] = &step64, [D_TIME] = &time, [D_POS] = pos, [D_QUAT] = quat,
        [D_VEL] = vel, [D_OMEGA] = omega, [D_CSTART] = &cstart,
        [D_CCOUNT] = &ccount, [D_EKIN] = &ev[0], [D_EPOT] = &ev[1],
        [D_EFRIC] = &ev[2], [D_EWALL] = &ev[3], [D_ECONT] = &ev[4],
        [D_SNC] = &sv[0], [D_SNA] = &sv[1], [D_SIT] = &sv[2],
        [D_SRES] = &res, [D_SOVL] = &ovl, [D_SNIT] = &sv[3],
        [D_CA] = ia, [D_CB] = ib, [D_CPOINT] = cp, [D_CNORMAL] = cn,
        [D_CGAP] = cg, [D_CFORCE] = cf};
    int rc = SH_OK;
    for (int k = 0; k < D_COUNT; k++) {
        hsize_t at = SPEC[k].per_contact ? t->n_contacts : t->n_frames;
        hsize_t rows = SPEC[k].per_contact ? (hsize_t)n_contacts : 1;
        if (rows == 0)
            continue;
        if (set_len(t, k, at + rows) < 0 || write_rows(t, k, at, rows,
                                                      fbuf[k]) < 0) {
            char why[200];
            h5u_reason(why, sizeof why);
            rc = sh_status_set(st, SH_EIO,
                               "%s: cannot write frame %ld (%s/%s; HDF5: %s)",
                               path, fr, SPEC[k].group, SPEC[k].name, why);
            break;
        }
    }
    free(ia), free(ib), free(cp), free(cn), free(cg), free(cf);
    if (rc != SH_OK) {
        /* roll back whatever was extended; close trims again anyway */
        for (int k = 0; k < D_COUNT; k++)
            set_len(t, k, SPEC[k].per_contact ? t->n_contacts : t->n_frames);
        return rc;
    }
    t->n_frames++;
    t->n_contacts += (hsize_t)n_contacts;
    t->last_step = step;
    t->last_time = time;
    sh_status_clear(st);
    return SH_OK;
}

int sh_traj_close(sh_traj *t, const char *status_msg, sh_status *st)
{
    if (!t)
        return sh_status_set(st, SH_EUSAGE, "sh_traj_close: NULL trajectory");
    int rc = SH_OK;
    const char *stage = "the datasets";
    for (int k = 0; k < D_COUNT; k++)
        if (set_len(t, k, SPEC[k].per_contact ? t->n_contacts : t->n_frames) < 0)
            goto fail;
    for (int k = 0; k < D_COUNT; k++)
        h5u_close_id(&t->d[k], H5Dclose);
    stage = "the status attribute";
    if (h5u_write_str_attr(t->fid, "status",
                       status_msg && *status_msg ? status_msg : "complete") < 0)
        goto fail;
    stage = "the file (closing)";
    {
        herr_t e = H5Fclose(t->fid);
        t->fid = -1;
        if (e < 0)
            goto fail;
    }
    if (rename(t->tmp, t->path) != 0) {
        rc = sh_status_set(st, SH_EIO, "%s: cannot rename %s into place: %s",
                           t->path, t->tmp, strerror(errno));
        unlink(t->tmp);
        traj_free(t);
        return rc;
    }
    traj_free(t);
    sh_status_clear(st);
    return SH_OK;
fail: {
        char why[200];
        h5u_reason(why, sizeof why);
        rc = sh_status_set(st, SH_EIO, "%s: cannot write %s (HDF5: %s)",
                           t->path, stage, why);
        char *tmp = strdup(t->tmp);
        traj_free(t);
        if (tmp)
            unlink(tmp);
        free(tmp);
        return rc;
    }
}

void sh_traj_abort(sh_traj *t)
{
    if (!t)
        return;
    char *tmp = t->tmp;
    t->tmp = NULL;
    traj_free(t);
    if (tmp)
        unlink(tmp);
    free(tmp);
}

/* ---- reading -------------------------------------------------------------*/

void sh_traj_data_free(sh_traj_data *d)
{
    if (!d)
        return;
    free(d->step);
    free(d->time);
    free(d->pos);
    free(d->quat);
    free(d->vel);
    free(d->omega);
    free(d->energy);
    free(d->stats);
    free(d->contact_start);
    free(d->contact_count);
    free(d->contacts);
    free(d->scene_bytes);
    free(d);
}

/* Open dataset group/name, check class, rank and trailing dims, return the
 * length of the first axis in *len.  Returns the dataset id or -1 (st set). */
static hid_t open_checked(hid_t fid, const char *path, const dspec *s, int n,
                          hsize_t *len, sh_status *st)
{
    char full[64];
    snprintf(full, sizeof full, "%s/%s", s->group, s->name);
    if (H5Lexists(fid, s->group, H5P_DEFAULT) <= 0 ||
        H5Lexists(fid, full, H5P_DEFAULT) <= 0) {
        sh_status_set(st, SH_EFORMAT, "%s: no dataset /%s", path, full);
        return -1;
    }
    hid_t d = H5Dopen2(fid, full, H5P_DEFAULT), t = -1, sp = -1;
    if (d < 0) {
        sh_status_set(st, SH_EFORMAT, "%s: /%s is not a dataset", path, full);
        return -1;
    }
    hsize_t tail[2], dims[H5S_MAX_RANK];
    int want = spec_dims(s, n, tail), ok = 0, rank = -1;
    H5T_class_t cls = H5T_NO_CLASS;
    if ((t = H5Dget_type(d)) >= 0)
        cls = H5Tget_class(t);
    if ((sp = H5Dget_space(d)) >= 0)
        rank = H5Sget_simple_extent_ndims(sp);
    if (cls != (s->type == T_F64 ? H5T_FLOAT : H5T_INTEGER)) {
        sh_status_set(st, SH_EFORMAT, "%s: /%s is not %s", path, full,
                      s->type == T_F64 ? "floating point" : "integer");
    } else if (rank != want ||
               H5Sget_simple_extent_dims(sp, dims, NULL) != rank) {
        sh_status_set(st, SH_EFORMAT, "%s: /%s has rank %d, expected %d", path,
                      full, rank, want);
    } else {
        ok = 1;
        for (int j = 1; j < rank; j++)
            if (dims[j] != tail[j - 1])
                ok = 0;
        if (!ok)
            sh_status_set(st, SH_EFORMAT,
                          "%s: /%s has shape (%llu, %llu%s%s); expected "
                          "(rows, %llu%s%s) for %d bodies",
                          path, full, (unsigned long long)dims[0],
                          (unsigned long long)dims[1], rank > 2 ? ", " : "",
                          rank > 2 ? (dims[2] == 3 ? "3" : dims[2] == 4 ? "4"
                                                                        : "?")
                                   : "",
                          (unsigned long long)tail[0], rank > 2 ? ", " : "",
                          rank > 2 ? (tail[1] == 3 ? "3" : "4") : "", n);
        else
            *len = dims[0];
    }
    h5u_close_id(&sp, H5Sclose);
    h5u_close_id(&t, H5Tclose);
    if (!ok)
        h5u_close_id(&d, H5Dclose);
    return d;
}

static int read_all(hid_t d, int type, void *buf, const char *path,
                    const dspec *s, sh_status *st)
{
    if (H5Dread(d, mem_type(type), H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0) {
        char why[200];
        h5u_reason(why, sizeof why);
        return sh_status_set(st, SH_EFORMAT,
                             "%s: /%s/%s cannot be read (HDF5: %s)", path,
                             s->group, s->name, why);
    }
    return SH_OK;
}

int sh_traj_read(const char *path, sh_traj_data **out, sh_status *st)
{
    sh_init();
    if (out)
        *out = NULL;
    if (!path || !out)
        return sh_status_set(st, SH_EUSAGE, "sh_traj_read: NULL argument");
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
    sh_traj_data *D = calloc(1, sizeof *D);
    hid_t dd[D_COUNT];
    for (int k = 0; k < D_COUNT; k++)
        dd[k] = -1;
    hid_t ds = -1, sp = -1, ty = -1;
    char *str = NULL;
    int rc = SH_OK;
    if (!D) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    int r = h5u_read_str_attr(fid, "format", &str, NULL);
    if (r <= 0) {
        rc = sh_status_set(st, SH_EFORMAT,
                           r < 0 ? "%s: unreadable root 'format' attribute"
                                 : "%s: no root 'format' attribute: not an "
                                   "shdda file",
                           path);
        goto done;
    }
    if (strcmp(str, SH_TRAJ_FORMAT) != 0) {
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: format '%s', expected '" SH_TRAJ_FORMAT "'",
                           path, str);
        goto done;
    }
    free(str);
    str = NULL;
    long long v;
    r = h5u_read_int_attr(fid, "format_version", &v, NULL);
    if (r <= 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: %s 'format_version' attribute",
                           path, r < 0 ? "unreadable" : "no");
        goto done;
    }
    if (v != SH_TRAJ_FORMAT_VERSION) {
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: format_version %lld not supported (this "
                           "version of shdda reads " SH_TRAJ_FORMAT
                           " version %d)",
                           path, v, SH_TRAJ_FORMAT_VERSION);
        goto done;
    }
    r = h5u_read_int_attr(fid, "n_bodies", &v, NULL);
    if (r <= 0 || v < 1 || v > INT32_MAX / 8) {
        rc = sh_status_set(st, SH_EFORMAT,
                           r <= 0 ? "%s: %s 'n_bodies' attribute"
                                  : "%s: n_bodies %s out of range",
                           path, r < 0 ? "unreadable" : r == 0 ? "no" : "is");
        goto done;
    }
    int n = D->n_bodies = (int)v;
    r = h5u_read_str_attr(fid, "status", &str, NULL);
    snprintf(D->status, sizeof D->status, "%s", r > 0 ? str : "unknown");
    free(str);
    str = NULL;
    if (r > 0 && strncmp(D->status, "incomplete", 10) == 0) {
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: the trajectory was never closed (status "
                           "'%s')", path, D->status);
        goto done;
    }
    /* the embedded scene */
    if (H5Lexists(fid, "scene_file", H5P_DEFAULT) <= 0 ||
        (ds = H5Dopen2(fid, "scene_file", H5P_DEFAULT)) < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: no dataset /scene_file", path);
        goto done;
    }
    hsize_t sdim;
    if ((ty = H5Dget_type(ds)) < 0 || H5Tget_class(ty) != H5T_INTEGER ||
        H5Tget_size(ty) != 1 || (sp = H5Dget_space(ds)) < 0 ||
        H5Sget_simple_extent_ndims(sp) != 1 ||
        H5Sget_simple_extent_dims(sp, &sdim, NULL) != 1) {
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: /scene_file is not a 1-D byte array", path);
        goto done;
    }
    D->scene_size = (size_t)sdim;
    if (!(D->scene_bytes = malloc(sdim ? (size_t)sdim : 1))) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    if (sdim && H5Dread(ds, H5T_NATIVE_UCHAR, H5S_ALL, H5S_ALL, H5P_DEFAULT,
                        D->scene_bytes) < 0) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: /scene_file cannot be read",
                           path);
        goto done;
    }
    /* open and check every dataset */
    hsize_t F = 0, C = 0;
    int have_f = 0, have_c = 0;
    for (int k = 0; k < D_COUNT; k++) {
        hsize_t len = 0;
        if ((dd[k] = open_checked(fid, path, &SPEC[k], n, &len, st)) < 0) {
            rc = st ? st->code : SH_EFORMAT;
            goto done;
        }
        hsize_t *ref = SPEC[k].per_contact ? &C : &F;
        int *have = SPEC[k].per_contact ? &have_c : &have_f;
        if (!*have) {
            *ref = len;
            *have = 1;
        } else if (len != *ref) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "%s: /%s/%s has %llu rows, /%s/%s %llu", path,
                               SPEC[k].group, SPEC[k].name,
                               (unsigned long long)len,
                               SPEC[k].per_contact ? "contacts" : "frames",
                               SPEC[k].per_contact ? "body_a" : "step",
                               (unsigned long long)*ref);
            goto done;
        }
    }
    if (F > (hsize_t)(SIZE_MAX / 64 / (size_t)n) || C > (hsize_t)INT32_MAX) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: too many frames/contacts", path);
        goto done;
    }
    size_t f = (size_t)F, c = (size_t)C, nb = (size_t)n;
    D->n_frames = (long)f;
    D->n_contacts = (long)c;
    D->step = malloc((f ? f : 1) * sizeof *D->step);
    D->time = malloc((f ? f : 1) * sizeof *D->time);
    D->pos = malloc((f ? f : 1) * nb * 3 * sizeof(double));
    D->quat = malloc((f ? f : 1) * nb * 4 * sizeof(double));
    D->vel = malloc((f ? f : 1) * nb * 3 * sizeof(double));
    D->omega = malloc((f ? f : 1) * nb * 3 * sizeof(double));
    D->energy = calloc(f ? f : 1, sizeof *D->energy);
    D->stats = calloc(f ? f : 1, sizeof *D->stats);
    D->contact_start = malloc((f ? f : 1) * sizeof *D->contact_start);
    D->contact_count = malloc((f ? f : 1) * sizeof *D->contact_count);
    D->contacts = calloc(c ? c : 1, sizeof *D->contacts);
    size_t tmpn = (f > c ? f : c) * 3 + 1;
    double *tmpd = malloc(tmpn * sizeof(double));
    int32_t *tmpi = malloc(tmpn * sizeof(int32_t));
    int64_t *tmpl = malloc(tmpn * sizeof(int64_t));
    if (!D->step || !D->time || !D->pos || !D->quat || !D->vel || !D->omega ||
        !D->energy || !D->stats || !D->contact_start || !D->contact_count ||
        !D->contacts || !tmpd || !tmpi || !tmpl) {
        free(tmpd), free(tmpi), free(tmpl);
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    if (f) {
        if ((rc = read_all(dd[D_POS], T_F64, D->pos, path, &SPEC[D_POS], st)) ||
            (rc = read_all(dd[D_QUAT], T_F64, D->quat, path, &SPEC[D_QUAT], st)) ||
            (rc = read_all(dd[D_VEL], T_F64, D->vel, path, &SPEC[D_VEL], st)) ||
            (rc = read_all(dd[D_OMEGA], T_F64, D->omega, path, &SPEC[D_OMEGA],
                           st)) ||
            (rc = read_all(dd[D_TIME], T_F64, D->time, path, &SPEC[D_TIME], st)))
            goto done_tmp;
        if ((rc = read_all(dd[D_STEP], T_I64, tmpl, path, &SPEC[D_STEP], st)))
            goto done_tmp;
        for (size_t i = 0; i < f; i++)
            D->step[i] = (long)tmpl[i];
        if ((rc = read_all(dd[D_CSTART], T_I64, tmpl, path, &SPEC[D_CSTART],
                           st)))
            goto done_tmp;
        for (size_t i = 0; i < f; i++)
            D->contact_start[i] = (long)tmpl[i];
        if ((rc = read_all(dd[D_CCOUNT], T_I32, D->contact_count, path,
                           &SPEC[D_CCOUNT], st)))
            goto done_tmp;
        for (int k = D_EKIN; k <= D_SNIT; k++) {
            int isd = SPEC[k].type == T_F64;
            if ((rc = read_all(dd[k], SPEC[k].type, isd ? (void *)tmpd
                                                        : (void *)tmpi,
                               path, &SPEC[k], st)))
                goto done_tmp;
            for (size_t i = 0; i < f; i++) {
                sh_energy *e = &D->energy[i];
                sh_step_stats *s = &D->stats[i];
                switch (k) {
                case D_EKIN: e->kinetic = tmpd[i]; break;
                case D_EPOT: e->potential = tmpd[i]; break;
                case D_EFRIC: e->friction_work = tmpd[i]; break;
                case D_EWALL: e->wall_work = tmpd[i]; break;
                case D_ECONT: e->contact_work = tmpd[i]; break;
                case D_SNC: s->n_contacts = tmpi[i]; break;
                case D_SNA: s->n_active = tmpi[i]; break;
                case D_SIT: s->iterations = tmpi[i]; break;
                case D_SRES: s->residual = tmpd[i]; break;
                case D_SOVL: s->max_overlap = tmpd[i]; break;
                case D_SNIT: s->narrow_iter_max = tmpi[i]; break;
                }
            }
        }
    }
    if (c) {
        if ((rc = read_all(dd[D_CA], T_I32, tmpi, path, &SPEC[D_CA], st)))
            goto done_tmp;
        for (size_t i = 0; i < c; i++)
            D->contacts[i].body_a = tmpi[i];
        if ((rc = read_all(dd[D_CB], T_I32, tmpi, path, &SPEC[D_CB], st)))
            goto done_tmp;
        for (size_t i = 0; i < c; i++)
            D->contacts[i].body_b = tmpi[i];
        if ((rc = read_all(dd[D_CGAP], T_F64, tmpd, path, &SPEC[D_CGAP], st)))
            goto done_tmp;
        for (size_t i = 0; i < c; i++)
            D->contacts[i].gap = tmpd[i];
        static const int vk[3] = {D_CPOINT, D_CNORMAL, D_CFORCE};
        for (int j = 0; j < 3; j++) {
            if ((rc = read_all(dd[vk[j]], T_F64, tmpd, path, &SPEC[vk[j]], st)))
                goto done_tmp;
            for (size_t i = 0; i < c; i++) {
                double *dst = j == 0 ? D->contacts[i].point
                            : j == 1 ? D->contacts[i].normal
                                     : D->contacts[i].force;
                memcpy(dst, tmpd + 3 * i, 3 * sizeof(double));
            }
        }
    }
    /* validate the contents */
    for (size_t i = 0; i < f; i++) {
        const char *what = NULL;
        size_t bad = 0;
        if (!isfinite(D->time[i]))
            what = "time";
        else if (!finite_all(D->pos + 3 * nb * i, 3 * nb, &bad))
            what = "frames/pos";
        else if (!finite_all(D->quat + 4 * nb * i, 4 * nb, &bad))
            what = "frames/quat";
        else if (!finite_all(D->vel + 3 * nb * i, 3 * nb, &bad))
            what = "frames/vel";
        else if (!finite_all(D->omega + 3 * nb * i, 3 * nb, &bad))
            what = "frames/omega";
        else if (!isfinite(D->energy[i].kinetic) ||
                 !isfinite(D->energy[i].potential) ||
                 !isfinite(D->energy[i].friction_work) ||
                 !isfinite(D->energy[i].wall_work) ||
                 !isfinite(D->energy[i].contact_work))
            what = "energy";
        if (what) {
            size_t w = strcmp(what, "frames/quat") == 0 ? 4 : 3;
            rc = sh_status_set(st, SH_EINVAL,
                               "%s: frame %zu: non-finite %s%s (body %zu)",
                               path, i, what, "", bad / w);
            goto done_tmp;
        }
        for (size_t b = 0; b < nb; b++) {
            const double *q = D->quat + 4 * (nb * i + b);
            double nq = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] +
                             q[3] * q[3]);
            if (fabs(nq - 1) > QUAT_TOL) {
                rc = sh_status_set(st, SH_EINVAL,
                                   "%s: frame %zu: body %zu: quaternion norm "
                                   "%.9g is not 1",
                                   path, i, b, nq);
                goto done_tmp;
            }
        }
        if (i > 0 && (D->step[i] <= D->step[i - 1] ||
                      D->time[i] < D->time[i - 1])) {
            rc = sh_status_set(st, SH_EINVAL,
                               "%s: frame %zu: step %ld / time %g does not "
                               "follow step %ld / time %g",
                               path, i, D->step[i], D->time[i], D->step[i - 1],
                               D->time[i - 1]);
            goto done_tmp;
        }
        long expect = i ? D->contact_start[i - 1] + D->contact_count[i - 1] : 0;
        if (D->contact_count[i] < 0 || D->contact_start[i] != expect ||
            D->contact_start[i] + D->contact_count[i] > (long)c) {
            rc = sh_status_set(st, SH_EFORMAT,
                               "%s: frame %zu: contact_start %ld / "
                               "contact_count %d inconsistent (expected start "
                               "%ld, %zu contacts in the file)",
                               path, i, D->contact_start[i],
                               D->contact_count[i], expect, c);
            goto done_tmp;
        }
    }
    if (f && D->contact_start[f - 1] + D->contact_count[f - 1] != (long)c) {
        rc = sh_status_set(st, SH_EFORMAT,
                           "%s: the frames account for %ld contacts, the file "
                           "holds %zu",
                           path,
                           D->contact_start[f - 1] + D->contact_count[f - 1],
                           c);
        goto done_tmp;
    }
    if (!f && c) {
        rc = sh_status_set(st, SH_EFORMAT, "%s: %zu contacts but no frames",
                           path, c);
        goto done_tmp;
    }
    for (size_t i = 0; i < c; i++) {
        const sh_traj_contact *k = &D->contacts[i];
        double vv[10];
        memcpy(vv, k->point, 3 * sizeof(double));
        memcpy(vv + 3, k->normal, 3 * sizeof(double));
        vv[6] = k->gap;
        memcpy(vv + 7, k->force, 3 * sizeof(double));
        size_t bad;
        if (k->body_a < 0 || k->body_a >= n || k->body_b >= n ||
            k->body_b == k->body_a || !finite_all(vv, 10, &bad)) {
            rc = sh_status_set(st, SH_EINVAL,
                               "%s: contact %zu: bad bodies (%d, %d) or "
                               "non-finite point/normal/gap/force",
                               path, i, k->body_a, k->body_b);
            goto done_tmp;
        }
    }
    for (size_t i = 0; i < f; i++) {
        const sh_step_stats *s = &D->stats[i];
        if (s->n_contacts < 0 || s->n_active < 0 || s->iterations < 0 ||
            s->narrow_iter_max < 0 || !(s->max_overlap >= 0) ||
            !isfinite(s->max_overlap) || isinf(s->residual)) {
            rc = sh_status_set(st, SH_EINVAL,
                               "%s: frame %zu: bad solver statistics", path, i);
            goto done_tmp;
        }
    }
    rc = SH_OK;
done_tmp:
    free(tmpd);
    free(tmpi);
    free(tmpl);
done:
    free(str);
    for (int k = 0; k < D_COUNT; k++)
        h5u_close_id(&dd[k], H5Dclose);
    h5u_close_id(&sp, H5Sclose);
    h5u_close_id(&ty, H5Tclose);
    h5u_close_id(&ds, H5Dclose);
    H5Fclose(fid);
    if (rc != SH_OK) {
        sh_traj_data_free(D);
        return rc;
    }
    *out = D;
    sh_status_clear(st);
    return SH_OK;
}

int sh_traj_extract_scene(const sh_traj_data *d, const char *path,
                          sh_status *st)
{
    if (!d || !path || !*path)
        return sh_status_set(st, SH_EUSAGE,
                             "sh_traj_extract_scene: NULL argument");
    if (d->scene_size == 0)
        return sh_status_set(st, SH_EFORMAT,
                             "the trajectory holds no embedded scene");
    size_t tl = strlen(path) + 32;
    char *tmp = malloc(tl);
    if (!tmp)
        return sh_status_set(st, SH_ENOMEM, "out of memory");
    snprintf(tmp, tl, "%s.tmp.%ld", path, (long)getpid());
    FILE *f = fopen(tmp, "wb");
    if (!f) {
        int e = errno;
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: cannot create: %s", path,
                             strerror(e));
    }
    int ok = fwrite(d->scene_bytes, 1, d->scene_size, f) == d->scene_size;
    ok = (fclose(f) == 0) && ok;
    if (!ok || rename(tmp, path) != 0) {
        int e = errno;
        unlink(tmp);
        free(tmp);
        return sh_status_set(st, SH_EIO, "%s: cannot write: %s", path,
                             strerror(e));
    }
    free(tmp);
    sh_status_clear(st);
    return SH_OK;
}
