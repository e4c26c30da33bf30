/* sh-export -- shdda shape, scene and trajectory files to ParaView (VTK XML
 * PolyData .vtp, .pvd time series), PNG snapshots and plots.
 *
 * Everything is written into a temporary directory inside OUTDIR and moved
 * into place only when all files have been written; existing files are not
 * overwritten without --force. */
#define _GNU_SOURCE
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>
#include "cli.h"
#include "shdda/scene.h"
#include "shdda/traj.h"
#include "shdda/vtk.h"

enum { COLOR_BODY, COLOR_SPEED, COLOR_SHAPE };

typedef struct export_opts {
    long fa, fb;        /* --frames A:B (inclusive), -1 = open */
    int frames_set;
    long every;         /* --every K */
    int res;            /* --resolution N: nt = N, np = 2N */
    int png;            /* --png */
    int plots;          /* --plots */
    int color;          /* --color */
    int separate;       /* --separate (shape files) */
} export_opts;

enum {
    OPT_FRAMES = CLI_OPT_TOOL, OPT_EVERY, OPT_RES, OPT_PNG, OPT_PLOTS,
    OPT_COLOR, OPT_SEPARATE
};

static const char usage[] =
"Usage: sh-export [OPTIONS] FILE -o OUTDIR\n";

static const char help[] =
"Export an shdda shape, scene or trajectory file for ParaView (VTK XML\n"
"PolyData, ASCII) and, optionally, as PNG pictures and plots.\n"
"\n"
"  shape file       shapes.vtp: all shapes side by side along +x, each\n"
"                   centred on its centroid (--separate: shape_NNNN.vtp,\n"
"                   one per shape, in its own body frame)\n"
"  scene file       grains.vtp (every body posed), walls.vtp (if any) and\n"
"                   scene.pvd\n"
"  trajectory file  per selected frame NNNN: grains_NNNN.vtp and\n"
"                   contacts_NNNN.vtp; walls.vtp (walls_NNNN.vtp when a wall\n"
"                   moves); trajectory.pvd (ParaView's time slider plays the\n"
"                   run); series.tsv (energies and solver statistics of every\n"
"                   frame)\n"
"\n"
"Grain surfaces are triangulated on an N x 2N (theta, phi) grid plus the two\n"
"poles, with point data body_id, shape_id, velocity, speed,\n"
"angular_velocity, quaternion and rotation_angle; walls are polygons (cell\n"
"data wall_id, group_id, normal; planes are drawn as squares around the\n"
"bodies); contacts are points with body_a, body_b, normal, force,\n"
"normal_force, force_magnitude and gap.  Lengths in metres (shape files:\n"
"the shape's length unit).\n"
"\n"
"Options:\n"
"  -o, --output OUTDIR  output directory (created if missing; required)\n"
"      --frames A:B     trajectory frames A to B inclusive (0-based; A:, :B\n"
"                       and A also work; default all)\n"
"      --every K        every K-th of the selected frames (default 1)\n"
"      --resolution N   surface grid N x 2N (4..256, default 32)\n"
"      --separate       shape files: one .vtp per shape\n"
"      --png            also render PNG snapshots (NAME.png beside each\n"
"                       grains/shapes .vtp) with Debian's python3-matplotlib\n"
"      --color MODE     PNG colouring: body (default), speed or shape\n"
"      --plots          trajectories: energy.png (energies against time) and\n"
"                       contacts.png (contact counts against time)\n"
"\n"
"Environment: SH_PYTHON (default /usr/bin/python3), SH_RENDER (path of\n"
"sh_render.py; default BIN/../../python or BIN/../share/shdda/python).";

static const struct option export_long[] = {
    {"frames", required_argument, NULL, OPT_FRAMES},
    {"every", required_argument, NULL, OPT_EVERY},
    {"resolution", required_argument, NULL, OPT_RES},
    {"png", no_argument, NULL, OPT_PNG},
    {"plots", no_argument, NULL, OPT_PLOTS},
    {"color", required_argument, NULL, OPT_COLOR},
    {"separate", no_argument, NULL, OPT_SEPARATE},
    {NULL, 0, NULL, 0},
};

static int parse_frames(cli_common *c, const char *arg, export_opts *o)
{
    const char *colon = strchr(arg, ':');
    char a[64], b[64];
    long v;
    int rc;
    if (strlen(arg) >= sizeof a)
        return cli_usage_error(c, "--frames: bad range (%s)", arg);
    if (!colon) {
        if ((rc = cli_parse_long(c, "--frames", arg, 0, LONG_MAX, &v)))
            return rc;
        o->fa = o->fb = v;
    } else {
        snprintf(a, sizeof a, "%.*s", (int)(colon - arg), arg);
        snprintf(b, sizeof b, "%s", colon + 1);
        o->fa = o->fb = -1;
        if (*a && (rc = cli_parse_long(c, "--frames", a, 0, LONG_MAX, &o->fa)))
            return rc;
        if (*b && (rc = cli_parse_long(c, "--frames", b, 0, LONG_MAX, &o->fb)))
            return rc;
        if (o->fa >= 0 && o->fb >= 0 && o->fa > o->fb)
            return cli_usage_error(c, "--frames: empty range %ld:%ld (%s)",
                                   o->fa, o->fb, arg);
    }
    o->frames_set = 1;
    return 0;
}

static int handle(cli_common *c, int id, const char *arg, void *ctx)
{
    export_opts *o = ctx;
    long v;
    int rc;
    switch (id) {
    case OPT_FRAMES:
        return parse_frames(c, arg, o);
    case OPT_EVERY:
        if ((rc = cli_parse_long(c, "--every", arg, 1, LONG_MAX, &v)))
            return rc;
        o->every = v;
        return 0;
    case OPT_RES:
        if ((rc = cli_parse_long(c, "--resolution", arg, 4, 256, &v)))
            return rc;
        o->res = (int)v;
        return 0;
    case OPT_PNG:
        o->png = 1;
        return 0;
    case OPT_PLOTS:
        o->plots = 1;
        return 0;
    case OPT_SEPARATE:
        o->separate = 1;
        return 0;
    case OPT_COLOR:
        if (!strcmp(arg, "body"))
            o->color = COLOR_BODY;
        else if (!strcmp(arg, "speed"))
            o->color = COLOR_SPEED;
        else if (!strcmp(arg, "shape"))
            o->color = COLOR_SHAPE;
        else
            return cli_usage_error(c, "--color: expected body, speed or "
                                   "shape (%s)", arg);
        return 0;
    }
    return cli_usage_error(c, "unknown option");
}

/* ---- the output set: planned names, a temporary directory, commit --------*/

typedef struct outset {
    char *dir;          /* OUTDIR */
    char *tmpdir;       /* OUTDIR/.sh-export.XXXXXX */
    int n, cap;
    char **names;       /* final base names */
    char **tmp;         /* tmpdir/name (signal handler unlinks these) */
    int n_scratch;
    char *scratch[4];   /* files in tmpdir that are not outputs */
    int created;        /* OUTDIR did not exist (removed again on failure) */
} outset;

static outset *volatile g_out; /* for the signal handler */
static volatile pid_t g_child;  /* the renderer, while it runs */

static void on_signal(int sig)
{
    outset *o = g_out;
    if (g_child > 0)
        kill(g_child, SIGTERM);
    if (o && o->tmpdir) {
        for (int i = 0; i < o->n; i++)
            if (o->tmp[i])
                unlink(o->tmp[i]);
        for (int i = 0; i < o->n_scratch; i++)
            unlink(o->scratch[i]);
        rmdir(o->tmpdir);
        if (o->created)
            rmdir(o->dir);
    }
    signal(sig, SIG_DFL);
    raise(sig);
}

static char *dup_printf(const char *fmt, ...)
    __attribute__((format(printf, 1, 2)));
static char *dup_printf(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    char *s = NULL;
    if (vasprintf(&s, fmt, ap) < 0)
        s = NULL;
    va_end(ap);
    if (!s) {
        fputs("sh-export: out of memory\n", stderr);
        exit(CLI_EXIT_DATA);
    }
    return s;
}

/* Plan an output file; returns its index. */
static int out_plan(outset *o, const char *name)
{
    if (o->n == o->cap) {
        int cap = o->cap ? 2 * o->cap : 64;
        char **a = realloc(o->names, (size_t)cap * sizeof *a);
        if (a)
            o->names = a;
        char **b = a ? realloc(o->tmp, (size_t)cap * sizeof *b) : NULL;
        if (!a || !b) {
            fputs("sh-export: out of memory\n", stderr);
            exit(CLI_EXIT_DATA);
        }
        o->tmp = b;
        o->cap = cap;
    }
    o->names[o->n] = dup_printf("%s", name);
    o->tmp[o->n] = NULL;
    return o->n++;
}

/* Path in the temporary directory for planned output i. */
static const char *out_tmp(outset *o, int i)
{
    if (!o->tmp[i])
        o->tmp[i] = dup_printf("%s/%s", o->tmpdir, o->names[i]);
    return o->tmp[i];
}

static const char *out_scratch(outset *o, const char *name)
{
    char *p = dup_printf("%s/%s", o->tmpdir, name);
    o->scratch[o->n_scratch++] = p;
    return p;
}

static int mkdir_p(const char *path)
{
    char *p = dup_printf("%s", path);
    int rc = 0;
    for (char *s = p + 1; ; s++) {
        if (*s == '/' || *s == '\0') {
            char ch = *s;
            *s = '\0';
            if (mkdir(p, 0777) != 0 && errno != EEXIST)
                rc = -1;
            *s = ch;
            if (!ch || rc)
                break;
        }
    }
    free(p);
    return rc;
}

/* Create OUTDIR, check that no planned file exists (unless --force) and make
 * the temporary directory. */
static int out_begin(const cli_common *c, outset *o)
{
    struct stat sb;
    if (stat(o->dir, &sb) == 0) {
        if (!S_ISDIR(sb.st_mode))
            return cli_error(c, o->dir, "not a directory");
    } else if (mkdir_p(o->dir) != 0) {
        return cli_error(c, o->dir, "cannot create directory (%s)",
                         strerror(errno));
    } else {
        o->created = 1;
    }
    for (int i = 0; i < o->n; i++) {
        char *p = dup_printf("%s/%s", o->dir, o->names[i]);
        int rc = cli_check_output(c, p);
        free(p);
        if (rc) {
            int more = 0;
            for (int j = i + 1; j < o->n; j++) {
                p = dup_printf("%s/%s", o->dir, o->names[j]);
                more += access(p, F_OK) == 0;
                free(p);
            }
            if (more)
                fprintf(stderr, "%s: (and %d more existing file%s in %s)\n",
                        c->prog, more, more == 1 ? "" : "s", o->dir);
            return rc;
        }
    }
    o->tmpdir = dup_printf("%s/.sh-export.XXXXXX", o->dir);
    if (!mkdtemp(o->tmpdir)) {
        int e = errno;
        free(o->tmpdir);
        o->tmpdir = NULL;
        return cli_error(c, o->dir, "cannot create a temporary directory (%s)",
                         strerror(e));
    }
    g_out = o;
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGHUP, on_signal);
    return 0;
}

/* ok: move every file into place; else discard.  Always removes tmpdir. */
static int out_end(const cli_common *c, outset *o, int ok)
{
    int rc = 0;
    if (!o->tmpdir)
        return 0;
    for (int i = 0; i < o->n_scratch; i++)
        unlink(o->scratch[i]);
    for (int i = 0; i < o->n; i++) {
        if (!o->tmp[i])
            continue;
        if (ok && !rc) {
            char *p = dup_printf("%s/%s", o->dir, o->names[i]);
            if (rename(o->tmp[i], p) != 0)
                rc = cli_error(c, p, "cannot move into place (%s)",
                               strerror(errno));
            free(p);
        }
        unlink(o->tmp[i]); /* no-op after a successful rename */
    }
    g_out = NULL;
    rmdir(o->tmpdir);
    if ((!ok || rc) && o->created)
        rmdir(o->dir); /* only if empty; parents made by mkdir_p stay */
    return rc;
}

static void out_free(outset *o)
{
    for (int i = 0; i < o->n; i++) {
        free(o->names[i]);
        free(o->tmp[i]);
    }
    for (int i = 0; i < o->n_scratch; i++)
        free(o->scratch[i]);
    free(o->names);
    free(o->tmp);
    free(o->tmpdir);
}

/* ---- geometry --------------------------------------------------------------*/

/* Body-frame meshes of every shape at the export resolution. */
typedef struct meshes {
    int nt, np, nv, ntri;
    double **xyz;   /* per shape: 3 * nv */
    int *tri;       /* 3 * ntri (the same for every shape) */
} meshes;

static int meshes_build(const cli_common *c, sh_shape *const *s, int n,
                        int res, meshes *m)
{
    memset(m, 0, sizeof *m);
    m->nt = res;
    m->np = 2 * res;
    m->nv = SH_MESH_NVERT(m->nt, m->np);
    m->ntri = SH_MESH_NTRI(m->nt, m->np);
    m->xyz = calloc((size_t)(n ? n : 1), sizeof *m->xyz);
    m->tri = malloc(3 * (size_t)m->ntri * sizeof *m->tri);
    if (!m->xyz || !m->tri)
        return cli_error(c, NULL, "out of memory");
    int Nmax = 0;
    for (int i = 0; i < n; i++)
        if (s[i]->N > Nmax)
            Nmax = s[i]->N;
    sh_eval_ws *ws = sh_eval_ws_alloc(Nmax);
    if (!ws)
        return cli_error(c, NULL, "out of memory");
    for (int i = 0; i < n; i++) {
        m->xyz[i] = malloc(3 * (size_t)m->nv * sizeof(double));
        if (!m->xyz[i] ||
            sh_shape_mesh(s[i], m->nt, m->np, m->xyz[i], m->tri, ws) != SH_OK) {
            sh_eval_ws_free(ws);
            return cli_error(c, NULL, "cannot triangulate shape %d", i);
        }
    }
    sh_eval_ws_free(ws);
    return 0;
}

static void meshes_free(meshes *m, int n)
{
    if (m->xyz)
        for (int i = 0; i < n; i++)
            free(m->xyz[i]);
    free(m->xyz);
    free(m->tri);
}

/* Posed grains of one frame as polydata arrays. */
typedef struct grains {
    size_t nv, ntri;
    double *pts;
    int64_t *off, *conn;
    int32_t *body, *shape;
    double *vel, *speed, *omega, *quat, *angle;
} grains;

static int grains_alloc(grains *g, size_t nv, size_t ntri)
{
    memset(g, 0, sizeof *g);
    g->nv = nv;
    g->ntri = ntri;
    size_t a = nv ? nv : 1, t = ntri ? ntri : 1;
    g->pts = malloc(3 * a * sizeof(double));
    g->off = malloc(t * sizeof(int64_t));
    g->conn = malloc(3 * t * sizeof(int64_t));
    g->body = malloc(a * sizeof(int32_t));
    g->shape = malloc(a * sizeof(int32_t));
    g->vel = malloc(3 * a * sizeof(double));
    g->speed = malloc(a * sizeof(double));
    g->omega = malloc(3 * a * sizeof(double));
    g->quat = malloc(4 * a * sizeof(double));
    g->angle = malloc(a * sizeof(double));
    return g->pts && g->off && g->conn && g->body && g->shape && g->vel &&
           g->speed && g->omega && g->quat && g->angle ? 0 : -1;
}

static void grains_free(grains *g)
{
    free(g->pts);
    free(g->off);
    free(g->conn);
    free(g->body);
    free(g->shape);
    free(g->vel);
    free(g->speed);
    free(g->omega);
    free(g->quat);
    free(g->angle);
}

/* Place copy k (vertices k*nv..) of mesh `shape`: x = pos + scale R (x_b -
 * centroid) (sh_pose, R from q), with the per-body data. */
static void grains_put(grains *g, const meshes *m, int k, int body, int shape,
                       const sh_shape *s, const double pos[3],
                       const double q_in[4], double scale, const double v[3],
                       const double w[3])
{
    double q[4], R[9], nq = 0;
    for (int j = 0; j < 4; j++)
        nq += q_in[j] * q_in[j];
    nq = sqrt(nq);
    for (int j = 0; j < 4; j++)
        q[j] = q_in[j] / nq;
    sh_quat_to_mat(q, R);
    const double *cen = s->mass.centroid, *xb = m->xyz[shape];
    size_t v0 = (size_t)k * (size_t)m->nv, t0 = (size_t)k * (size_t)m->ntri;
    double sp = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    double aw = fabs(q[0]) > 1 ? 1 : fabs(q[0]);
    double ang = 2 * acos(aw);
    for (int i = 0; i < m->nv; i++) {
        double d[3] = {xb[3 * i] - cen[0], xb[3 * i + 1] - cen[1],
                       xb[3 * i + 2] - cen[2]};
        double *x = g->pts + 3 * (v0 + (size_t)i);
        for (int r = 0; r < 3; r++)
            x[r] = pos[r] + scale * (R[3 * r] * d[0] + R[3 * r + 1] * d[1] +
                                     R[3 * r + 2] * d[2]);
        size_t p = v0 + (size_t)i;
        g->body[p] = body;
        g->shape[p] = shape;
        memcpy(g->vel + 3 * p, v, 3 * sizeof(double));
        g->speed[p] = sp;
        memcpy(g->omega + 3 * p, w, 3 * sizeof(double));
        memcpy(g->quat + 4 * p, q, 4 * sizeof(double));
        g->angle[p] = ang;
    }
    for (int t = 0; t < m->ntri; t++) {
        for (int j = 0; j < 3; j++)
            g->conn[3 * (t0 + (size_t)t) + (size_t)j] =
                (int64_t)v0 + m->tri[3 * t + j];
        g->off[t0 + (size_t)t] = 3 * (int64_t)(t0 + (size_t)t + 1);
    }
}

static int grains_write(const char *path, const grains *g, int with_motion,
                        sh_status *st)
{
    sh_vtk_array pd[7] = {
        {"body_id", SH_VTK_INT32, 1, g->body},
        {"shape_id", SH_VTK_INT32, 1, g->shape},
        {"velocity", SH_VTK_FLOAT64, 3, g->vel},
        {"speed", SH_VTK_FLOAT64, 1, g->speed},
        {"angular_velocity", SH_VTK_FLOAT64, 3, g->omega},
        {"quaternion", SH_VTK_FLOAT64, 4, g->quat},
        {"rotation_angle", SH_VTK_FLOAT64, 1, g->angle},
    };
    sh_vtk_polydata p = {g->nv, g->pts, 0, g->ntri, g->off, g->conn,
                         with_motion ? 7 : 2, pd, 0, NULL};
    return sh_vtk_write_polydata(path, &p, st);
}

/* Walls at time t (prescribed walls moved by vel * t); planes drawn as
 * squares of half-size h centred on the projection of `centre`. */
static int walls_write(const char *path, const sh_scene *sc, double t,
                       const double centre[3], double h, sh_status *st)
{
    int nw = sc->n_walls;
    size_t nv = 0;
    for (int i = 0; i < nw; i++)
        nv += sc->walls[i].kind == SH_SCENE_WALL_POLYGON ? (size_t)sc->walls[i].nvert
                                                   : 4;
    double *pts = malloc(3 * (nv ? nv : 1) * sizeof(double));
    int64_t *conn = malloc((nv ? nv : 1) * sizeof(int64_t));
    int64_t *off = malloc((size_t)(nw ? nw : 1) * sizeof(int64_t));
    int32_t *wid = malloc((size_t)(nw ? nw : 1) * sizeof(int32_t));
    int32_t *gid = malloc((size_t)(nw ? nw : 1) * sizeof(int32_t));
    int32_t *mot = malloc((size_t)(nw ? nw : 1) * sizeof(int32_t));
    double *nrm = malloc(3 * (size_t)(nw ? nw : 1) * sizeof(double));
    double *vel = malloc(3 * (size_t)(nw ? nw : 1) * sizeof(double));
    int rc;
    if (!pts || !conn || !off || !wid || !gid || !mot || !nrm || !vel) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    size_t k = 0;
    for (int i = 0; i < nw; i++) {
        const sh_scene_wall *w = &sc->walls[i];
        double sh[3];
        for (int r = 0; r < 3; r++)
            sh[r] = w->motion == SH_MOTION_PRESCRIBED ? w->vel[r] * t : 0;
        if (w->kind == SH_SCENE_WALL_POLYGON) {
            for (int j = 0; j < w->nvert; j++, k++) {
                for (int r = 0; r < 3; r++)
                    pts[3 * k + r] = w->vert[3 * j + r] + sh[r];
                conn[k] = (int64_t)k;
            }
        } else {
            /* square in the plane: basis u, v orthogonal to the normal,
             * counter-clockwise seen from the normal's side */
            const double *n = w->normal;
            double a[3] = {0, 0, 0}, u[3], v[3], c[3];
            a[fabs(n[0]) < 0.6 ? 0 : fabs(n[1]) < 0.6 ? 1 : 2] = 1;
            u[0] = a[1] * n[2] - a[2] * n[1];
            u[1] = a[2] * n[0] - a[0] * n[2];
            u[2] = a[0] * n[1] - a[1] * n[0];
            double lu = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
            for (int r = 0; r < 3; r++)
                u[r] /= lu;
            v[0] = n[1] * u[2] - n[2] * u[1];
            v[1] = n[2] * u[0] - n[0] * u[2];
            v[2] = n[0] * u[1] - n[1] * u[0];
            double dn = 0;
            for (int r = 0; r < 3; r++)
                dn += (centre[r] - w->point[r]) * n[r];
            for (int r = 0; r < 3; r++)
                c[r] = centre[r] - dn * n[r] + sh[r];
            static const double su[4] = {-1, 1, 1, -1}, sv[4] = {-1, -1, 1, 1};
            for (int j = 0; j < 4; j++, k++) {
                for (int r = 0; r < 3; r++)
                    pts[3 * k + r] = c[r] + h * (su[j] * u[r] + sv[j] * v[r]);
                conn[k] = (int64_t)k;
            }
        }
        off[i] = (int64_t)k;
        wid[i] = i;
        gid[i] = w->group;
        mot[i] = w->motion;
        memcpy(nrm + 3 * i, w->normal, 3 * sizeof(double));
        memcpy(vel + 3 * i, w->vel, 3 * sizeof(double));
    }
    sh_vtk_array cd[5] = {{"wall_id", SH_VTK_INT32, 1, wid},
                          {"group_id", SH_VTK_INT32, 1, gid},
                          {"motion", SH_VTK_INT32, 1, mot},
                          {"normal", SH_VTK_FLOAT64, 3, nrm},
                          {"velocity", SH_VTK_FLOAT64, 3, vel}};
    sh_vtk_polydata p = {nv, pts, 0, (size_t)nw, off, conn, 0, NULL, 5, cd};
    rc = sh_vtk_write_polydata(path, &p, st);
done:
    free(pts);
    free(conn);
    free(off);
    free(wid);
    free(gid);
    free(mot);
    free(nrm);
    free(vel);
    return rc;
}

static int contacts_write(const char *path, const sh_traj_contact *c, int n,
                          sh_status *st)
{
    size_t m = (size_t)(n > 0 ? n : 1);
    double *pts = malloc(3 * m * sizeof(double));
    double *nrm = malloc(3 * m * sizeof(double));
    double *f = malloc(3 * m * sizeof(double));
    double *fn = malloc(m * sizeof(double));
    double *fm = malloc(m * sizeof(double));
    double *gap = malloc(m * sizeof(double));
    int32_t *a = malloc(m * sizeof(int32_t)), *b = malloc(m * sizeof(int32_t));
    int rc;
    if (!pts || !nrm || !f || !fn || !fm || !gap || !a || !b) {
        rc = sh_status_set(st, SH_ENOMEM, "out of memory");
        goto done;
    }
    for (int i = 0; i < n; i++) {
        memcpy(pts + 3 * i, c[i].point, 3 * sizeof(double));
        memcpy(nrm + 3 * i, c[i].normal, 3 * sizeof(double));
        memcpy(f + 3 * i, c[i].force, 3 * sizeof(double));
        fn[i] = c[i].force[0] * c[i].normal[0] + c[i].force[1] * c[i].normal[1] +
                c[i].force[2] * c[i].normal[2];
        fm[i] = sqrt(c[i].force[0] * c[i].force[0] +
                     c[i].force[1] * c[i].force[1] +
                     c[i].force[2] * c[i].force[2]);
        gap[i] = c[i].gap;
        a[i] = c[i].body_a;
        b[i] = c[i].body_b;
    }
    sh_vtk_array pd[7] = {{"body_a", SH_VTK_INT32, 1, a},
                          {"body_b", SH_VTK_INT32, 1, b},
                          {"normal", SH_VTK_FLOAT64, 3, nrm},
                          {"force", SH_VTK_FLOAT64, 3, f},
                          {"normal_force", SH_VTK_FLOAT64, 1, fn},
                          {"force_magnitude", SH_VTK_FLOAT64, 1, fm},
                          {"gap", SH_VTK_FLOAT64, 1, gap}};
    sh_vtk_polydata p = {(size_t)n, pts, 1, 0, NULL, NULL, 7, pd, 0, NULL};
    rc = sh_vtk_write_polydata(path, &p, st);
done:
    free(pts);
    free(nrm);
    free(f);
    free(fn);
    free(fm);
    free(gap);
    free(a);
    free(b);
    return rc;
}

/* ---- rendering through python/sh_render.py ---------------------------------*/

static char *find_render_script(void)
{
    const char *env = getenv("SH_RENDER");
    if (env && *env)
        return dup_printf("%s", env);
    char exe[PATH_MAX];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    if (n <= 0)
        return NULL;
    exe[n] = '\0';
    char *slash = strrchr(exe, '/');
    if (!slash)
        return NULL;
    *slash = '\0';
    static const char *const rel[] = {"../../python", "../share/shdda/python",
                                      "../python"};
    for (size_t i = 0; i < sizeof rel / sizeof rel[0]; i++) {
        char *p = dup_printf("%s/%s/sh_render.py", exe, rel[i]);
        if (access(p, R_OK) == 0)
            return p;
        free(p);
    }
    return NULL;
}

/* Run "python sh_render.py batch JOBFILE". */
static int run_render(const cli_common *c, const char *jobfile)
{
    char *script = find_render_script();
    if (!script)
        return cli_error(c, NULL, "cannot find sh_render.py (set SH_RENDER)");
    const char *py = getenv("SH_PYTHON");
    if (!py || !*py)
        py = "/usr/bin/python3";
    fflush(NULL);
    pid_t pid = fork();
    if (pid < 0) {
        free(script);
        return cli_error(c, NULL, "cannot start %s (%s)", py, strerror(errno));
    }
    if (pid == 0) {
        char *argv[] = {(char *)py, script, "batch", (char *)jobfile,
                        c->quiet ? "-q" : NULL, NULL};
        execv(py, argv);
        fprintf(stderr, "%s: cannot run %s (%s)\n", c->prog, py,
                strerror(errno));
        _exit(127);
    }
    g_child = pid;
    int status;
    while (waitpid(pid, &status, 0) < 0)
        if (errno != EINTR) {
            free(script);
            return cli_error(c, NULL, "waitpid: %s", strerror(errno));
        }
    g_child = 0;
    int rc = 0;
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
        rc = cli_error(c, script, "rendering failed (%s %d)",
                       WIFEXITED(status) ? "exit status" : "signal",
                       WIFEXITED(status) ? WEXITSTATUS(status)
                                         : WTERMSIG(status));
    free(script);
    return rc;
}

/* One job line: fields separated by tabs. */
static void job(FILE *jf, const char *kind, const char *out,
                const char *color, const double *box, const char *title,
                const char *in1, const char *in2)
{
    fprintf(jf, "%s\t%s", kind, out);
    if (color)
        fprintf(jf, "\t--color\t%s", color);
    if (box)
        fprintf(jf, "\t--box\t%.9g,%.9g,%.9g,%.9g,%.9g,%.9g", box[0], box[1],
                box[2], box[3], box[4], box[5]);
    if (title)
        fprintf(jf, "\t--title\t%s", title);
    if (in1)
        fprintf(jf, "\t%s", in1);
    if (in2)
        fprintf(jf, "\t%s", in2);
    fputc('\n', jf);
}

static const char *color_name(int c)
{
    return c == COLOR_SPEED ? "speed" : c == COLOR_SHAPE ? "shape" : "body";
}

/* ---- the three kinds of input ----------------------------------------------*/

static int export_shapes(const cli_common *c, const export_opts *o,
                         const char *in, outset *os)
{
    sh_shape **s = NULL;
    int n = 0, rc;
    sh_status st;
    if (sh_h5_read_shapes(in, &s, &n, &st) != SH_OK)
        return cli_status(c, in, &st);
    int *idx = malloc((size_t)n * sizeof *idx), *png = NULL;
    if (!idx)
        return cli_error(c, NULL, "out of memory");
    png = calloc((size_t)n, sizeof *png);
    if (o->separate) {
        for (int i = 0; i < n; i++) {
            char nm[64];
            snprintf(nm, sizeof nm, "shape_%04d.vtp", i);
            idx[i] = out_plan(os, nm);
            if (o->png) {
                snprintf(nm, sizeof nm, "shape_%04d.png", i);
                png[i] = out_plan(os, nm);
            }
        }
    } else {
        idx[0] = out_plan(os, "shapes.vtp");
        if (o->png)
            png[0] = out_plan(os, "shapes.png");
    }
    meshes m;
    grains g;
    memset(&g, 0, sizeof g);
    if ((rc = out_begin(c, os)))
        goto done;
    if ((rc = meshes_build(c, s, n, o->res, &m)))
        goto done_m;
    int per = o->separate ? 1 : n;
    if (grains_alloc(&g, (size_t)per * (size_t)m.nv,
                     (size_t)per * (size_t)m.ntri) < 0) {
        rc = cli_error(c, NULL, "out of memory");
        goto done_m;
    }
    const double zero[3] = {0, 0, 0}, q1[4] = {1, 0, 0, 0};
    double xoff = 0, gapw = 0;
    for (int i = 0; i < n; i++) {
        double w = s[i]->mass.bbox[1] - s[i]->mass.bbox[0];
        if (0.1 * w > gapw)
            gapw = 0.1 * w;
    }
    FILE *jf = NULL;
    if (o->png && !(jf = fopen(out_scratch(os, "render.jobs"), "w"))) {
        rc = cli_error(c, NULL, "cannot create the render job file");
        goto done_m;
    }
    for (int i = 0; i < n; i++) {
        const sh_shape *si = s[i];
        if (o->separate) {
            /* own body frame: pos = centroid, identity rotation */
            grains_put(&g, &m, 0, i, i, si, si->mass.centroid, q1, 1, zero,
                       zero);
            if (grains_write(out_tmp(os, idx[i]), &g, 0, &st) != SH_OK) {
                rc = cli_status(c, os->names[idx[i]], &st);
                break;
            }
            if (jf)
                job(jf, "render", out_tmp(os, png[i]), color_name(o->color),
                    NULL, si->name, out_tmp(os, idx[i]), NULL);
        } else {
            double pos[3] = {xoff + si->mass.centroid[0] - si->mass.bbox[0],
                             0, 0};
            xoff += si->mass.bbox[1] - si->mass.bbox[0] + gapw;
            grains_put(&g, &m, i, i, i, si, pos, q1, 1, zero, zero);
        }
    }
    if (!rc && !o->separate) {
        if (grains_write(out_tmp(os, idx[0]), &g, 0, &st) != SH_OK)
            rc = cli_status(c, os->names[idx[0]], &st);
        else if (jf)
            job(jf, "render", out_tmp(os, png[0]), color_name(o->color), NULL,
                n == 1 ? s[0]->name : NULL, out_tmp(os, idx[0]), NULL);
    }
    if (jf && fclose(jf) != 0 && !rc)
        rc = cli_error(c, NULL, "cannot write the render job file");
    if (!rc && o->png)
        rc = run_render(c, os->scratch[0]);
done_m:
    meshes_free(&m, n);
done:
    grains_free(&g);
    free(idx);
    free(png);
    sh_h5_free_shapes(s, n);
    return rc;
}

/* Centre and half-size for drawing planes, and the view box for PNGs:
 * from the bodies' conservative boxes (given frames) and the polygons. */
static void scene_extent(const sh_scene *sc, const sh_traj_data *d,
                         const long *fr, long nfr, double box[6],
                         double centre[3], double *h)
{
    for (int r = 0; r < 3; r++) {
        box[2 * r] = INFINITY;
        box[2 * r + 1] = -INFINITY;
    }
    for (int i = 0; i < sc->n_walls; i++) {
        const sh_scene_wall *w = &sc->walls[i];
        for (int j = 0; w->kind == SH_SCENE_WALL_POLYGON && j < w->nvert; j++)
            for (int r = 0; r < 3; r++) {
                double x = w->vert[3 * j + r];
                box[2 * r] = fmin(box[2 * r], x);
                box[2 * r + 1] = fmax(box[2 * r + 1], x);
            }
    }
    long nf = d ? nfr : 1;
    for (long k = 0; k < nf; k++)
        for (int i = 0; i < sc->n_bodies; i++) {
            const sh_body *b = &sc->bodies[i];
            const double *p = d ? d->pos + 3 * ((size_t)fr[k] * (size_t)sc->n_bodies + (size_t)i)
                                : b->pose.pos;
            double rad = b->pose.scale * sc->r_bound[b->shape];
            for (int r = 0; r < 3; r++) {
                box[2 * r] = fmin(box[2 * r], p[r] - rad);
                box[2 * r + 1] = fmax(box[2 * r + 1], p[r] + rad);
            }
        }
    double diag = 0;
    for (int r = 0; r < 3; r++) {
        if (!(box[2 * r] <= box[2 * r + 1])) {
            box[2 * r] = -1;
            box[2 * r + 1] = 1;
        }
        centre[r] = 0.5 * (box[2 * r] + box[2 * r + 1]);
        diag += (box[2 * r + 1] - box[2 * r]) * (box[2 * r + 1] - box[2 * r]);
    }
    *h = diag > 0 ? 0.6 * sqrt(diag) : 1;
}

/* Grains of frame f (d NULL: the scene's own poses and velocities). */
static void pose_frame(const sh_scene *sc, const meshes *m,
                       const sh_traj_data *d, long f, grains *g)
{
    for (int i = 0; i < sc->n_bodies; i++) {
        const sh_body *b = &sc->bodies[i];
        size_t k = (size_t)f * (size_t)sc->n_bodies + (size_t)i;
        const double *pos = d ? d->pos + 3 * k : b->pose.pos;
        const double *q = d ? d->quat + 4 * k : b->pose.q;
        const double *v = d ? d->vel + 3 * k : b->vel;
        const double *w = d ? d->omega + 3 * k : b->omega;
        grains_put(g, m, i, i, b->shape, sc->shapes[b->shape], pos, q,
                   b->pose.scale, v, w);
    }
}

static int export_scene(const cli_common *c, const export_opts *o,
                        const char *in, outset *os, const sh_scene *sc,
                        const sh_traj_data *d)
{
    int rc = 0;
    sh_status st;
    int nb = sc->n_bodies;
    /* frames */
    long nfr = 0, *fr = NULL;
    if (d) {
        if (d->n_frames == 0)
            return cli_error(c, in, "the trajectory holds no frames (status: "
                             "%s)", d->status);
        long a = o->fa >= 0 ? o->fa : 0;
        long b = o->fb >= 0 && o->fb < d->n_frames ? o->fb : d->n_frames - 1;
        if (a >= d->n_frames) {
            cli_usage_error(c, "--frames: first frame %ld, but %s holds %ld "
                            "frames (0..%ld)", a, in, d->n_frames,
                            d->n_frames - 1);
            return CLI_EXIT_USAGE;
        }
        fr = malloc((size_t)((b - a) / o->every + 1) * sizeof *fr);
        if (!fr)
            return cli_error(c, NULL, "out of memory");
        for (long f = a; f <= b; f += o->every)
            fr[nfr++] = f;
    } else {
        if (o->frames_set || o->every != 1)
            cli_warn(c, in, "--frames and --every apply to trajectories only");
        nfr = 1;
    }
    if (o->plots && !d)
        cli_warn(c, in, "--plots needs a trajectory file; ignored");
    if (o->separate)
        cli_warn(c, in, "--separate applies to shape files only; ignored");
    int moving = 0;
    for (int i = 0; i < sc->n_walls; i++)
        moving |= sc->walls[i].motion == SH_MOTION_PRESCRIBED;
    int has_walls = sc->n_walls > 0;
    /* plan */
    int *ig = malloc((size_t)nfr * sizeof *ig), *ic = malloc((size_t)nfr * sizeof *ic);
    int *iw = malloc((size_t)nfr * sizeof *iw), *ip = malloc((size_t)nfr * sizeof *ip);
    int ipvd = -1, iser = -1, ien = -1, ico = -1;
    if (!ig || !ic || !iw || !ip) {
        rc = cli_error(c, NULL, "out of memory");
        goto done0;
    }
    for (long k = 0; k < nfr; k++) {
        char nm[64];
        if (d) {
            snprintf(nm, sizeof nm, "grains_%04ld.vtp", fr[k]);
            ig[k] = out_plan(os, nm);
            snprintf(nm, sizeof nm, "contacts_%04ld.vtp", fr[k]);
            ic[k] = out_plan(os, nm);
            if (has_walls && (moving || k == 0)) {
                if (moving)
                    snprintf(nm, sizeof nm, "walls_%04ld.vtp", fr[k]);
                else
                    snprintf(nm, sizeof nm, "walls.vtp");
                iw[k] = out_plan(os, nm);
            } else {
                iw[k] = has_walls ? iw[0] : -1;
            }
            if (o->png) {
                snprintf(nm, sizeof nm, "grains_%04ld.png", fr[k]);
                ip[k] = out_plan(os, nm);
            }
        } else {
            ig[k] = out_plan(os, "grains.vtp");
            iw[k] = has_walls ? out_plan(os, "walls.vtp") : -1;
            ic[k] = -1;
            if (o->png)
                ip[k] = out_plan(os, "scene.png");
        }
    }
    ipvd = out_plan(os, d ? "trajectory.pvd" : "scene.pvd");
    if (d) {
        iser = out_plan(os, "series.tsv");
        if (o->plots) {
            ien = out_plan(os, "energy.png");
            ico = out_plan(os, "contacts.png");
        }
    }
    if ((rc = out_begin(c, os)))
        goto done0;
    meshes m;
    grains g;
    memset(&g, 0, sizeof g);
    if ((rc = meshes_build(c, sc->shapes, sc->n_shapes, o->res, &m)))
        goto done1;
    if (grains_alloc(&g, (size_t)nb * (size_t)m.nv,
                     (size_t)nb * (size_t)m.ntri) < 0) {
        rc = cli_error(c, NULL, "out of memory");
        goto done1;
    }
    double box[6], centre[3], h;
    scene_extent(sc, d, fr, nfr, box, centre, &h);
    FILE *jf = NULL;
    if ((o->png || (o->plots && d)) &&
        !(jf = fopen(out_scratch(os, "render.jobs"), "w"))) {
        rc = cli_error(c, NULL, "cannot create the render job file");
        goto done1;
    }
    size_t npvd = 0;
    sh_vtk_pvd_entry *pe = calloc((size_t)nfr * 3, sizeof *pe);
    if (!pe) {
        rc = cli_error(c, NULL, "out of memory");
        goto done2;
    }
    for (long k = 0; k < nfr && !rc; k++) {
        long f = d ? fr[k] : 0;
        double t = d ? d->time[f] : 0;
        cli_verbose(c, 1, "frame %ld (step %ld, time %g s)", f,
                    d ? d->step[f] : 0L, t);
        pose_frame(sc, &m, d, f, &g);
        if (grains_write(out_tmp(os, ig[k]), &g, 1, &st) != SH_OK) {
            rc = cli_status(c, os->names[ig[k]], &st);
            break;
        }
        pe[npvd++] = (sh_vtk_pvd_entry){t, 0, "grains", os->names[ig[k]]};
        if (iw[k] >= 0) {
            if ((k == 0 || moving) &&
                walls_write(out_tmp(os, iw[k]), sc, t, centre, h, &st) != SH_OK) {
                rc = cli_status(c, os->names[iw[k]], &st);
                break;
            }
            pe[npvd++] = (sh_vtk_pvd_entry){t, 1, "walls", os->names[iw[k]]};
        }
        if (ic[k] >= 0) {
            if (contacts_write(out_tmp(os, ic[k]),
                               d->contacts + d->contact_start[f],
                               d->contact_count[f], &st) != SH_OK) {
                rc = cli_status(c, os->names[ic[k]], &st);
                break;
            }
            pe[npvd++] = (sh_vtk_pvd_entry){t, 2, "contacts",
                                            os->names[ic[k]]};
        }
        if (o->png) {
            char title[160];
            if (d)
                snprintf(title, sizeof title, "frame %ld, step %ld, t = %.6g s",
                         f, d->step[f], t);
            else
                snprintf(title, sizeof title, "%s", in);
            job(jf, "render", out_tmp(os, ip[k]), color_name(o->color), box,
                title, out_tmp(os, ig[k]),
                iw[k] >= 0 ? out_tmp(os, iw[k]) : NULL);
        }
    }
    if (!rc && sh_vtk_write_pvd(out_tmp(os, ipvd), npvd, pe, &st) != SH_OK)
        rc = cli_status(c, os->names[ipvd], &st);
    if (!rc && d) {
        FILE *sf = fopen(out_tmp(os, iser), "w");
        if (!sf) {
            rc = cli_error(c, os->names[iser], "cannot create (%s)",
                           strerror(errno));
        } else {
            fputs("frame\tstep\ttime\tkinetic\tpotential\ttotal\t"
                  "friction_work\twall_work\tcontact_work\tn_contacts\t"
                  "n_active\titerations\tresidual\tmax_overlap\t"
                  "narrow_iter_max\tstored_contacts\n", sf);
            for (long f = 0; f < d->n_frames; f++) {
                const sh_energy *e = &d->energy[f];
                const sh_step_stats *s = &d->stats[f];
                fprintf(sf, "%ld\t%ld\t%.12g\t%.12g\t%.12g\t%.12g\t%.12g\t"
                        "%.12g\t%.12g\t%d\t%d\t%d\t%.6g\t%.6g\t%d\t%d\n",
                        f, d->step[f], d->time[f], e->kinetic, e->potential,
                        e->kinetic + e->potential, e->friction_work,
                        e->wall_work, e->contact_work, s->n_contacts,
                        s->n_active, s->iterations, s->residual,
                        s->max_overlap, s->narrow_iter_max,
                        d->contact_count[f]);
            }
            if (ferror(sf) | (fclose(sf) != 0))
                rc = cli_error(c, os->names[iser], "write error");
        }
        if (!rc && o->plots) {
            fprintf(jf, "lines\t%s\t--x\ttime\t--y\tkinetic,potential,total,"
                    "friction_work,wall_work,contact_work\t--ylabel\t"
                    "energy (J)\t--title\tenergy\t%s\n",
                    out_tmp(os, ien), out_tmp(os, iser));
            fprintf(jf, "lines\t%s\t--x\ttime\t--y\tn_contacts,n_active\t"
                    "--ylabel\tcontacts\t--title\tcontacts\t%s\n",
                    out_tmp(os, ico), out_tmp(os, iser));
        }
    }
    if (jf && fclose(jf) != 0 && !rc)
        rc = cli_error(c, NULL, "cannot write the render job file");
    jf = NULL;
    if (!rc && (o->png || (o->plots && d)))
        rc = run_render(c, os->scratch[os->n_scratch - 1]);
    free(pe);
done2:
    if (jf)
        fclose(jf);
done1:
    meshes_free(&m, sc->n_shapes);
    grains_free(&g);
done0:
    free(fr);
    free(ig);
    free(ic);
    free(iw);
    free(ip);
    return rc;
}

int main(int argc, char **argv)
{
    export_opts o = {-1, -1, 0, 1, 32, 0, 0, COLOR_BODY, 0};
    cli_tool tool = {"sh-export", usage, help, "", export_long, handle, &o};
    cli_common c;
    int first;
    cli_parse(argc, argv, &tool, &c, &first);
    int rc = 0;
    if (first >= argc) {
        rc = cli_usage_error(&c, "no input file");
        goto out;
    }
    if (argc - first > 1) {
        rc = cli_usage_error(&c, "one input file only (got %d)", argc - first);
        goto out;
    }
    if (!c.output || !*c.output) {
        rc = cli_usage_error(&c, "no output directory (-o OUTDIR)");
        goto out;
    }
    if (!strcmp(c.output, "-")) {
        rc = cli_usage_error(&c, "-o: an output directory is needed, not "
                             "standard output");
        goto out;
    }
    const char *in = argv[first];
    if ((rc = cli_check_input(&c, in)))
        goto out;
    sh_status st;
    char kind[32];
    if (sh_h5_file_kind(in, kind, sizeof kind, &st) != SH_OK) {
        rc = cli_status(&c, in, &st);
        goto out;
    }
    outset os;
    memset(&os, 0, sizeof os);
    os.dir = dup_printf("%s", c.output);
    for (size_t l = strlen(os.dir); l > 1 && os.dir[l - 1] == '/'; l--)
        os.dir[l - 1] = '\0';
    if (!strcmp(kind, "shape")) {
        if (o.frames_set || o.every != 1)
            cli_warn(&c, in, "--frames and --every apply to trajectories only");
        if (o.plots)
            cli_warn(&c, in, "--plots needs a trajectory file; ignored");
        rc = export_shapes(&c, &o, in, &os);
    } else if (!strcmp(kind, "scene")) {
        sh_scene *sc = NULL;
        if (sh_scene_read(in, &sc, &st) != SH_OK)
            rc = cli_status(&c, in, &st);
        else
            rc = export_scene(&c, &o, in, &os, sc, NULL);
        sh_scene_free(sc);
    } else {
        sh_traj_data *d = NULL;
        sh_scene *sc = NULL;
        if (sh_traj_read(in, &d, &st) != SH_OK) {
            rc = cli_status(&c, in, &st);
        } else {
            rc = cli_traj_scene(&c, in, d, &sc);
            if (!rc)
                rc = export_scene(&c, &o, in, &os, sc, d);
        }
        sh_scene_free(sc);
        sh_traj_data_free(d);
    }
    int n_written = 0;
    for (int i = 0; i < os.n; i++)
        n_written += os.tmp[i] != NULL;
    int rc2 = out_end(&c, &os, rc == 0);
    if (!rc)
        rc = rc2;
    if (!rc && !c.quiet)
        printf("%s: %d file%s written to %s/\n", in, n_written,
               n_written == 1 ? "" : "s", os.dir);
    out_free(&os);
    free(os.dir);
out:
    cli_free(&c);
    return rc;
}
