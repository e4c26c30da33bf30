/* Tests of the trajectory file (lib/traj.c) and the VTK XML writers
 * (lib/vtk.c).
 *
 * Fixture mode (for tests/bats/sh-export.bats): with SH_TRAJ_FIXTURE_DIR
 * set, writes DIR/scene.h5 (two ellipsoids in a closed box and a plane,
 * built with the scene API) and DIR/traj.h5 (4 frames of a made-up motion with contacts,
 * written with sh_traj_*), prints their paths and exits without testing. */
#include <dirent.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <hdf5.h>
#include "check.h"
#include "shdda.h"
#include "shdda/scene.h"
#include "shdda/traj.h"
#include "shdda/vtk.h"

static char tmpdir[256];

static void make_tmpdir(void)
{
    snprintf(tmpdir, sizeof tmpdir, "/tmp/shdda-test-traj-XXXXXX");
    if (!mkdtemp(tmpdir)) {
        perror("mkdtemp");
        exit(1);
    }
}

static void remove_tmpdir(void)
{
    DIR *d = opendir(tmpdir);
    if (d) {
        struct dirent *e;
        char p[600];
        while ((e = readdir(d)))
            if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) {
                snprintf(p, sizeof p, "%s/%s", tmpdir, e->d_name);
                unlink(p);
            }
        closedir(d);
    }
    rmdir(tmpdir);
}

/* Entries of tmpdir whose names start with prefix. */
static int count_entries(const char *prefix)
{
    DIR *d = opendir(tmpdir);
    int n = 0;
    struct dirent *e;
    while (d && (e = readdir(d)))
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..") &&
            strncmp(e->d_name, prefix, strlen(prefix)) == 0)
            n++;
    if (d)
        closedir(d);
    return n;
}

static void tmp_path(char *buf, size_t len, const char *name)
{
    snprintf(buf, len, "%s/%s", tmpdir, name);
}

/* An ellipsoid with semi-axes a, b, c as a degree-1 SH shape:
 * x = a sin t cos p = -a/K11 Y_1^1, y = -b/K11 Y_1^-1, z = c/K10 Y_1^0
 * (K11 = sqrt(3/(8 pi)), K10 = sqrt(3/(4 pi)); Condon-Shortley phase). */
static sh_shape *ellipsoid(double a, double b, double c, const char *name)
{
    sh_shape *s = sh_shape_alloc(1);
    if (!s)
        return NULL;
    double K11 = sqrt(3 / (8 * M_PI)), K10 = sqrt(3 / (4 * M_PI));
    s->coef[0 * s->nc + 3] = -a / K11;
    s->coef[1 * s->nc + 1] = -b / K11;
    s->coef[2 * s->nc + 2] = c / K10;
    snprintf(s->name, sizeof s->name, "%s", name);
    snprintf(s->length_unit, sizeof s->length_unit, "m");
    if (sh_shape_prepare(s, NULL) != SH_OK) {
        sh_shape_free(s);
        return NULL;
    }
    return s;
}

/* Two ellipsoids (0.3 x 0.2 x 0.15 m and a sphere of radius 0.2 m) in a
 * closed 2 x 1 x 1 m box centred at the origin, plus a plane z = -0.5. */
static int write_scene(const char *path, sh_status *st)
{
    sh_scene *sc = sh_scene_alloc();
    sh_shape *e1 = ellipsoid(0.3, 0.2, 0.15, "ellipsoid");
    sh_shape *e2 = ellipsoid(0.2, 0.2, 0.2, "sphere");
    int rc = SH_ENOMEM;
    if (!sc || !e1 || !e2)
        goto done;
    int i1, i2, m;
    sh_material mat = {"sand", 2650, 0.5, 0};
    if ((rc = sh_scene_add_shape(sc, e1, &i1, st)) ||
        (rc = sh_scene_add_shape(sc, e2, &i2, st)) ||
        (rc = sh_scene_add_material(sc, &mat, &m, st)))
        goto done;
    sh_body b;
    memset(&b, 0, sizeof b);
    b.shape = i1;
    b.material = m;
    b.motion = SH_MOTION_FREE;
    sh_pose_identity(&b.pose);
    b.pose.pos[0] = -0.5;
    b.vel[0] = 1;
    if ((rc = sh_scene_add_body(sc, &b, NULL, st)))
        goto done;
    b.shape = i2;
    b.pose.pos[0] = 0.5;
    b.vel[0] = -1;
    if ((rc = sh_scene_add_body(sc, &b, NULL, st)))
        goto done;
    double c[3] = {0, 0, 0}, L[3] = {2, 1, 1};
    double gp[3] = {0, 0, -0.5}, gn[3] = {0, 0, 1}; /* the box's floor, again,
                                                       as an infinite plane */
    if ((rc = sh_scene_add_box(sc, c, L, 0, m, st)) ||
        (rc = sh_scene_add_plane(sc, gp, gn, m, st)))
        goto done;
    sh_provenance prov = {"test_traj (scene fixture)", NULL, NULL};
    rc = sh_scene_write(path, sc, &prov, st);
done:
    sh_shape_free(e1);
    sh_shape_free(e2);
    sh_scene_free(sc);
    return rc;
}

/* Frame f of a made-up motion: body 0 moves +x and spins about z, body 1
 * moves -x and spins about y; f contacts (body-body, then wall). */
typedef struct frame {
    long step;
    double time;
    double pos[6], quat[8], vel[6], omega[6];
    sh_energy e;
    sh_step_stats s;
    int nc;
    sh_traj_contact c[3];
} frame;

static void make_frame(int f, frame *F)
{
    memset(F, 0, sizeof *F);
    F->step = 100L * f;
    F->time = 0.1 * f;
    double t = F->time, a0 = 2.0 * t, a1 = -3.0 * t;
    F->pos[0] = -0.5 + t;
    F->pos[3] = 0.5 - t;
    F->pos[4] = 1e-3 * f;
    F->quat[0] = cos(a0 / 2);
    F->quat[3] = sin(a0 / 2);
    F->quat[4] = cos(a1 / 2);
    F->quat[6] = sin(a1 / 2);
    F->vel[0] = 1;
    F->vel[3] = -1;
    F->omega[2] = 2;
    F->omega[4] = -3;
    F->e.kinetic = 10.0 - f;
    F->e.potential = -0.5 * f;
    F->e.friction_work = 0.25 * f;
    F->e.wall_work = 0;
    F->e.contact_work = -0.125 * f;
    F->s.n_contacts = f;
    F->s.n_active = f > 0 ? f - 1 : 0;
    F->s.iterations = 7 * f;
    F->s.residual = f ? 1e-9 * f : NAN; /* NaN: no solve (allowed) */
    F->s.max_overlap = 1e-6 * f;
    F->s.narrow_iter_max = 3 + f;
    F->nc = f < 3 ? f : 3;
    for (int k = 0; k < F->nc; k++) {
        sh_traj_contact *c = &F->c[k];
        c->body_a = k == 2 ? 1 : 0;
        c->body_b = k == 0 ? 1 : -1 - k; /* k = 1, 2: walls 1 and 2 */
        c->point[0] = 0.01 * k + t;
        c->point[1] = -0.02 * k;
        c->point[2] = 0.03;
        c->normal[0] = k == 0 ? -1 : 0;
        c->normal[2] = k == 0 ? 0 : 1;
        c->gap = -1e-4 * (k + 1);
        c->force[0] = 5.0 * (k + 1) * c->normal[0];
        c->force[1] = 0.5 * k;
        c->force[2] = 5.0 * (k + 1) * c->normal[2];
    }
}

static int append_frame(sh_traj *t, const frame *F, sh_status *st)
{
    return sh_traj_append(t, F->step, F->time, F->pos, F->quat, F->vel,
                          F->omega, &F->e, &F->s, F->nc,
                          F->nc ? F->c : NULL, st);
}

/* Write nf frames (make_frame 0..nf-1) with the given closing status. */
static int write_traj(const char *path, const char *scene, int nf,
                      const char *status, sh_status *st)
{
    sh_traj *t = NULL;
    int rc = sh_traj_create(&t, path, scene, 2, "test_traj --fixture", st);
    if (rc)
        return rc;
    for (int f = 0; f < nf; f++) {
        frame F;
        make_frame(f, &F);
        if ((rc = append_frame(t, &F, st))) {
            sh_traj_abort(t);
            return rc;
        }
    }
    return sh_traj_close(t, status, st);
}

/* ---- trajectory tests -----------------------------------------------------*/

static char scene_path[600];

static void test_roundtrip(void)
{
    char p[600];
    tmp_path(p, sizeof p, "rt.h5");
    sh_status st;
    setenv("SOURCE_DATE_EPOCH", "86400", 1);
    int rc = write_traj(p, scene_path, 3, NULL, &st);
    CHECK(rc == SH_OK, "write: %s", st.msg);
    CHECK(count_entries("rt.h5") == 1, "temporary files left");
    sh_traj_data *d = NULL;
    rc = sh_traj_read(p, &d, &st);
    CHECK(rc == SH_OK && d, "read: %s", st.msg);
    if (!d)
        return;
    CHECK(d->n_bodies == 2 && d->n_frames == 3, "%d bodies, %ld frames",
          d->n_bodies, d->n_frames);
    CHECK(strcmp(d->status, "complete") == 0, "status '%s'", d->status);
    CHECK(d->n_contacts == 0 + 1 + 2, "%ld contacts", d->n_contacts);
    for (int f = 0; f < 3 && f < d->n_frames; f++) {
        frame F;
        make_frame(f, &F);
        /* exact: doubles are stored as IEEE float64 and read back */
        CHECK(d->step[f] == F.step && d->time[f] == F.time, "frame %d step",
              f);
        CHECK(memcmp(d->pos + 6 * f, F.pos, sizeof F.pos) == 0 &&
              memcmp(d->quat + 8 * f, F.quat, sizeof F.quat) == 0 &&
              memcmp(d->vel + 6 * f, F.vel, sizeof F.vel) == 0 &&
              memcmp(d->omega + 6 * f, F.omega, sizeof F.omega) == 0,
              "frame %d: pose/velocity differ", f);
        const sh_energy *e = &d->energy[f];
        CHECK(e->kinetic == F.e.kinetic && e->potential == F.e.potential &&
              e->friction_work == F.e.friction_work &&
              e->wall_work == F.e.wall_work &&
              e->contact_work == F.e.contact_work, "frame %d energy", f);
        const sh_step_stats *s = &d->stats[f];
        CHECK(s->n_contacts == F.s.n_contacts && s->n_active == F.s.n_active &&
              s->iterations == F.s.iterations &&
              s->narrow_iter_max == F.s.narrow_iter_max &&
              s->max_overlap == F.s.max_overlap &&
              (s->residual == F.s.residual ||
               (isnan(s->residual) && isnan(F.s.residual))),
              "frame %d stats", f);
        CHECK(d->contact_count[f] == F.nc, "frame %d: %d contacts", f,
              d->contact_count[f]);
        for (int k = 0; k < F.nc && k < d->contact_count[f]; k++) {
            const sh_traj_contact *a = &d->contacts[d->contact_start[f] + k],
                                  *b = &F.c[k];
            CHECK(a->body_a == b->body_a && a->body_b == b->body_b &&
                  memcmp(a->point, b->point, sizeof a->point) == 0 &&
                  memcmp(a->normal, b->normal, sizeof a->normal) == 0 &&
                  a->gap == b->gap &&
                  memcmp(a->force, b->force, sizeof a->force) == 0,
                  "frame %d contact %d differs", f, k);
        }
    }
    /* the embedded scene is the scene file byte for byte */
    FILE *fp = fopen(scene_path, "rb");
    struct stat sb;
    CHECK(fp && stat(scene_path, &sb) == 0, "scene file");
    if (fp) {
        unsigned char *buf = malloc((size_t)sb.st_size);
        size_t n = fread(buf, 1, (size_t)sb.st_size, fp);
        fclose(fp);
        CHECK(n == d->scene_size && memcmp(buf, d->scene_bytes, n) == 0,
              "embedded scene: %zu vs %zu bytes", d->scene_size, n);
        free(buf);
    }
    char sp2[600];
    tmp_path(sp2, sizeof sp2, "extracted.h5");
    rc = sh_traj_extract_scene(d, sp2, &st);
    CHECK(rc == SH_OK, "extract: %s", st.msg);
    sh_scene *sc = NULL;
    rc = sh_scene_read(sp2, &sc, &st);
    CHECK(rc == SH_OK && sc && sc->n_bodies == 2 && sc->n_walls == 7,
          "extracted scene: %s", st.msg);
    sh_scene_free(sc);
    unlink(sp2);
    sh_traj_data_free(d);

    /* root attributes: format, version, units, history with the date from
     * SOURCE_DATE_EPOCH after the scene's own history line */
    hid_t fid = H5Fopen(p, H5F_ACC_RDONLY, H5P_DEFAULT);
    CHECK(fid >= 0, "H5Fopen");
    if (fid >= 0) {
        const char *names[] = {"format", "history", "length_unit", "units",
                               "creator", "status"};
        char *vals[6] = {0};
        for (int i = 0; i < 6; i++) {
            hid_t a = H5Aopen(fid, names[i], H5P_DEFAULT);
            hid_t t = H5Tcopy(H5T_C_S1);
            H5Tset_size(t, H5T_VARIABLE);
            H5Tset_cset(t, H5T_CSET_UTF8);
            CHECK(a >= 0 && H5Aread(a, t, &vals[i]) >= 0, "attr %s",
                  names[i]);
            H5Tclose(t);
            if (a >= 0)
                H5Aclose(a);
        }
        CHECK(vals[0] && strcmp(vals[0], SH_TRAJ_FORMAT) == 0, "format");
        CHECK(vals[1] && strstr(vals[1], "test_traj (scene fixture)") &&
              strstr(vals[1], "\n1970-01-02T00:00:00Z: test_traj --fixture"),
              "history '%s'", vals[1] ? vals[1] : "");
        CHECK(vals[2] && strcmp(vals[2], "m") == 0, "length_unit");
        CHECK(vals[3] && strstr(vals[3], "SI"), "units");
        CHECK(vals[4] && strncmp(vals[4], "shdda ", 6) == 0, "creator");
        for (int i = 0; i < 6; i++)
            H5free_memory(vals[i]);
        hid_t a = H5Aopen(fid, "format_version", H5P_DEFAULT);
        int v = 0;
        CHECK(a >= 0 && H5Aread(a, H5T_NATIVE_INT, &v) >= 0 && v == 1,
              "format_version %d", v);
        if (a >= 0)
            H5Aclose(a);
        H5Fclose(fid);
    }
    unsetenv("SOURCE_DATE_EPOCH");
    unlink(p);
}

static void expect_reject(const char *p, int code, const char *needle);

static void test_abort(void)
{
    char p[600];
    tmp_path(p, sizeof p, "ab.h5");
    sh_traj *t = NULL;
    sh_status st;
    CHECK(sh_traj_create(&t, p, scene_path, 2, NULL, &st) == SH_OK, "%s",
          st.msg);
    frame F;
    make_frame(0, &F);
    CHECK(append_frame(t, &F, &st) == SH_OK, "%s", st.msg);
    CHECK(access(p, F_OK) != 0, "final name exists before close");
    /* the temporary file is recognisably unfinished */
    DIR *dir = opendir(tmpdir);
    struct dirent *de;
    char tp[900] = "";
    while (dir && (de = readdir(dir)))
        if (strncmp(de->d_name, "ab.h5.tmp.", 10) == 0)
            snprintf(tp, sizeof tp, "%s/%s", tmpdir, de->d_name);
    if (dir)
        closedir(dir);
    CHECK(tp[0], "no temporary file while writing");
    if (tp[0])
        expect_reject(tp, SH_EFORMAT, "never closed");
    sh_traj_abort(t);
    CHECK(count_entries("ab.h5") == 0, "files left after abort");
    sh_traj_abort(NULL); /* NULL safe */
}

static void test_failure_close(void)
{
    char p[600];
    tmp_path(p, sizeof p, "fail.h5");
    sh_traj *t = NULL;
    sh_status st;
    CHECK(sh_traj_create(&t, p, scene_path, 2, NULL, &st) == SH_OK, "%s",
          st.msg);
    frame F;
    for (int f = 0; f < 2; f++) {
        make_frame(f, &F);
        CHECK(append_frame(t, &F, &st) == SH_OK, "%s", st.msg);
    }
    /* a bad frame is refused and changes nothing */
    make_frame(2, &F);
    F.pos[4] = NAN;
    CHECK(append_frame(t, &F, &st) == SH_EINVAL &&
          strstr(st.msg, "body 1") && strstr(st.msg, "position"),
          "NaN position: %s", st.msg);
    make_frame(2, &F);
    F.quat[0] = 2;
    CHECK(append_frame(t, &F, &st) == SH_EINVAL, "bad quaternion accepted");
    make_frame(1, &F); /* same step again */
    CHECK(append_frame(t, &F, &st) == SH_EINVAL, "repeated step accepted");
    make_frame(2, &F);
    F.c[1].body_a = 5;
    CHECK(append_frame(t, &F, &st) == SH_EINVAL, "bad contact accepted");
    const char *why = "step 200: contact solver did not converge (residual "
                      "0.3 after 5000 iterations)";
    CHECK(sh_traj_close(t, why, &st) == SH_OK, "close: %s", st.msg);
    sh_traj_data *d = NULL;
    CHECK(sh_traj_read(p, &d, &st) == SH_OK && d, "read: %s", st.msg);
    if (d) {
        CHECK(d->n_frames == 2 && d->n_contacts == 1, "%ld frames %ld contacts",
              d->n_frames, d->n_contacts);
        CHECK(strcmp(d->status, why) == 0, "status '%s'", d->status);
    }
    sh_traj_data_free(d);
    CHECK(count_entries("fail.h5") == 1, "temporary files left");
    unlink(p);
}

static void test_create_errors(void)
{
    sh_traj *t = (sh_traj *)1;
    sh_status st;
    char p[600];
    tmp_path(p, sizeof p, "x.h5");
    CHECK(sh_traj_create(&t, p, scene_path, 0, NULL, &st) == SH_EUSAGE &&
          t == NULL, "0 bodies accepted");
    CHECK(sh_traj_create(&t, p, "/nonexistent/scene.h5", 2, NULL, &st) ==
          SH_EIO && strstr(st.msg, "/nonexistent/scene.h5"),
          "missing scene: %s", st.msg);
    CHECK(sh_traj_create(&t, "/nonexistent/dir/t.h5", scene_path, 2, NULL,
                         &st) == SH_EIO && strstr(st.msg, "/nonexistent/dir"),
          "unwritable dir: %s", st.msg);
    CHECK(count_entries("x.h5") == 0, "files left");
}

/* Open p read-write and run fn on it (to damage a valid file). */
static void h5_edit(const char *p, const char *dset, const double *val,
                    int version)
{
    hid_t fid = H5Fopen(p, H5F_ACC_RDWR, H5P_DEFAULT);
    if (fid < 0)
        return;
    if (dset) {
        hid_t d = H5Dopen2(fid, dset, H5P_DEFAULT);
        hid_t fs = H5Dget_space(d);
        hsize_t start[3] = {1, 0, 0}, cnt[3] = {1, 1, 1};
        int rank = H5Sget_simple_extent_ndims(fs);
        H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, NULL, cnt, NULL);
        hid_t ms = H5Screate_simple(rank, cnt, NULL);
        H5Dwrite(d, H5T_NATIVE_DOUBLE, ms, fs, H5P_DEFAULT, val);
        H5Sclose(ms);
        H5Sclose(fs);
        H5Dclose(d);
    }
    if (version) {
        hid_t a = H5Aopen(fid, "format_version", H5P_DEFAULT);
        H5Awrite(a, H5T_NATIVE_INT, &version);
        H5Aclose(a);
    }
    H5Fclose(fid);
}

static void copy_file(const char *from, const char *to, long size)
{
    FILE *a = fopen(from, "rb"), *b = fopen(to, "wb");
    char buf[4096];
    size_t n;
    long left = size < 0 ? -1 : size;
    while (a && b && (n = fread(buf, 1, sizeof buf, a)) > 0) {
        if (left >= 0 && (long)n > left)
            n = (size_t)left;
        fwrite(buf, 1, n, b);
        if (left >= 0 && (left -= (long)n) <= 0)
            break;
    }
    if (a)
        fclose(a);
    if (b)
        fclose(b);
}

static void expect_reject(const char *p, int code, const char *needle)
{
    sh_traj_data *d = (sh_traj_data *)1;
    sh_status st;
    int rc = sh_traj_read(p, &d, &st);
    CHECK(rc == code && d == NULL && strstr(st.msg, p) &&
          strstr(st.msg, needle),
          "%s: code %d (want %d), message '%s' (want '%s')", p, rc, code,
          st.msg, needle);
}

static void test_corrupt(void)
{
    char good[600], p[600];
    tmp_path(good, sizeof good, "good.h5");
    sh_status st;
    CHECK(write_traj(good, scene_path, 3, NULL, &st) == SH_OK, "%s", st.msg);
    struct stat sb;
    stat(good, &sb);

    tmp_path(p, sizeof p, "half.h5");
    copy_file(good, p, sb.st_size / 2);
    expect_reject(p, SH_EFORMAT, "damaged or truncated");

    tmp_path(p, sizeof p, "junk.h5");
    FILE *f = fopen(p, "wb");
    for (int i = 0; i < 4096; i++)
        fputc((i * 7919) & 0xff, f);
    fclose(f);
    expect_reject(p, SH_EFORMAT, "not an HDF5 file");

    tmp_path(p, sizeof p, "nan.h5");
    copy_file(good, p, -1);
    double nan = NAN;
    h5_edit(p, "frames/pos", &nan, 0);
    expect_reject(p, SH_EINVAL, "frame 1: non-finite frames/pos");

    tmp_path(p, sizeof p, "v2.h5");
    copy_file(good, p, -1);
    h5_edit(p, NULL, NULL, 2);
    expect_reject(p, SH_EFORMAT, "format_version 2 not supported");

    tmp_path(p, sizeof p, "count.h5");
    copy_file(good, p, -1);
    double five = 5;   /* contact_count[1] = 5: more than the file holds */
    h5_edit(p, "frames/contact_count", &five, 0);
    expect_reject(p, SH_EFORMAT, "inconsistent");

    tmp_path(p, sizeof p, "scene_as_traj.h5");
    expect_reject(scene_path, SH_EFORMAT, "format 'shdda-scene'");

    tmp_path(p, sizeof p, "missing.h5");
    expect_reject(p, SH_EIO, "cannot open");
    CHECK(sh_traj_read(good, NULL, &st) == SH_EUSAGE, "NULL out");
}

/* ---- VTK writer tests ------------------------------------------------------*/

static char *slurp_text(const char *p)
{
    FILE *f = fopen(p, "rb");
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *b = malloc((size_t)n + 1);
    if (b && fread(b, 1, (size_t)n, f) == (size_t)n)
        b[n] = '\0';
    fclose(f);
    return b;
}

/* Numbers of the first DataArray after `after` in text. */
static int parse_array(const char *text, const char *after, double *out,
                       int max)
{
    const char *s = strstr(text, after);
    if (!s || !(s = strchr(s, '>')))
        return -1;
    const char *end = strstr(s, "</DataArray>");
    int n = 0;
    s++;
    while (s < end && n < max) {
        char *e;
        double v = strtod(s, &e);
        if (e == s)
            break;
        out[n++] = v;
        s = e;
    }
    return n;
}

static void test_vtk_polydata(void)
{
    /* a tetrahedron with awkward coordinates (exact round trip) */
    const double pts[12] = {0, 0, 0, 1.0 / 3, 0, 0, 0, M_PI, 0, 0, 0, -1e-300};
    const int64_t conn[12] = {0, 2, 1, 0, 1, 3, 1, 2, 3, 0, 3, 2};
    const int64_t off[4] = {3, 6, 9, 12};
    const int32_t id[4] = {7, 7, -1, 2147483647};
    const double vec[12] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12};
    const double area[4] = {0.5, 0.25, 0.125, 1e20};
    sh_vtk_array pd[2] = {{"body_id", SH_VTK_INT32, 1, id},
                          {"velocity", SH_VTK_FLOAT64, 3, vec}};
    sh_vtk_array cd[1] = {{"area", SH_VTK_FLOAT64, 1, area}};
    sh_vtk_polydata p = {4, pts, 0, 4, off, conn, 2, pd, 1, cd};
    char path[600];
    tmp_path(path, sizeof path, "tet.vtp");
    sh_status st;
    CHECK(sh_vtk_write_polydata(path, &p, &st) == SH_OK, "%s", st.msg);
    char *t = slurp_text(path);
    CHECK(t != NULL, "read back");
    if (t) {
        CHECK(strstr(t, "<VTKFile type=\"PolyData\"") &&
              strstr(t, "NumberOfPoints=\"4\"") &&
              strstr(t, "NumberOfPolys=\"4\"") &&
              strstr(t, "NumberOfVerts=\"0\""), "header");
        double v[16];
        int n = parse_array(t, "Name=\"Points\"", v, 16);
        /* 10 significant digits: relative rounding error <= 5e-10 */
        int same = n == 12;
        for (int i = 0; i < 12 && same; i++)
            same = fabs(v[i] - pts[i]) <= 5e-10 * fabs(pts[i]);
        CHECK(same, "points: %d values, e.g. %.17g vs %.17g", n, v[4], pts[4]);
        n = parse_array(t, "Name=\"body_id\"", v, 16);
        CHECK(n == 4 && v[0] == 7 && v[2] == -1 && v[3] == 2147483647,
              "body_id");
        n = parse_array(t, "Name=\"velocity\"", v, 16);
        CHECK(n == 12 && v[11] == 12, "velocity");
        n = parse_array(t, "Name=\"area\"", v, 16);
        CHECK(n == 4 && v[3] == 1e20, "area");
        const char *polys = strstr(t, "<Polys>");
        n = polys ? parse_array(polys, "Name=\"connectivity\"", v, 16) : -1;
        CHECK(n == 12 && v[4] == 1 && v[11] == 2, "connectivity");
        n = polys ? parse_array(polys, "Name=\"offsets\"", v, 16) : -1;
        CHECK(n == 4 && v[3] == 12, "offsets");
        free(t);
    }
    /* point cloud with vertex cells */
    sh_vtk_polydata q = {4, pts, 1, 0, NULL, NULL, 0, NULL, 1, cd};
    tmp_path(path, sizeof path, "cloud.vtp");
    CHECK(sh_vtk_write_polydata(path, &q, &st) == SH_OK, "%s", st.msg);
    t = slurp_text(path);
    if (t) {
        const char *verts = strstr(t, "<Verts>");
        double v[8];
        int n = verts ? parse_array(verts, "Name=\"connectivity\"", v, 8) : -1;
        CHECK(n == 4 && v[0] == 0 && v[3] == 3, "vert connectivity %d", n);
        n = verts ? parse_array(verts, "Name=\"offsets\"", v, 8) : -1;
        CHECK(n == 4 && v[0] == 1 && v[3] == 4, "vert offsets %d", n);
        CHECK(strstr(t, "NumberOfVerts=\"4\""), "NumberOfVerts");
        free(t);
    }
    /* bad input is refused and leaves nothing */
    tmp_path(path, sizeof path, "bad.vtp");
    double badpts[12];
    memcpy(badpts, pts, sizeof pts);
    badpts[7] = NAN;
    sh_vtk_polydata b = p;
    b.points = badpts;
    CHECK(sh_vtk_write_polydata(path, &b, &st) == SH_EINVAL &&
          strstr(st.msg, "point 2"), "NaN point: %s", st.msg);
    int64_t badconn[12];
    memcpy(badconn, conn, sizeof conn);
    badconn[5] = 4;
    b = p;
    b.conn = badconn;
    CHECK(sh_vtk_write_polydata(path, &b, &st) == SH_EINVAL &&
          strstr(st.msg, "polygon 1"), "bad index: %s", st.msg);
    double badarea[4] = {1, INFINITY, 0, 0};
    sh_vtk_array bcd[1] = {{"area", SH_VTK_FLOAT64, 1, badarea}};
    b = p;
    b.cell_data = bcd;
    CHECK(sh_vtk_write_polydata(path, &b, &st) == SH_EINVAL, "Inf data");
    sh_vtk_array bname[1] = {{"a<b", SH_VTK_FLOAT64, 1, area}};
    b = p;
    b.cell_data = bname;
    CHECK(sh_vtk_write_polydata(path, &b, &st) == SH_EUSAGE, "bad name");
    CHECK(count_entries("bad.vtp") == 0, "files left");
    CHECK(sh_vtk_write_polydata("/nonexistent/x.vtp", &p, &st) == SH_EIO,
          "unwritable");
}

static void test_vtk_pvd(void)
{
    char path[600];
    tmp_path(path, sizeof path, "run.pvd");
    sh_vtk_pvd_entry e[3] = {{0, 0, "grains", "grains_0000.vtp"},
                             {0, 1, "walls", "walls.vtp"},
                             {0.5, 0, "grains", "a&b_0001.vtp"}};
    sh_status st;
    CHECK(sh_vtk_write_pvd(path, 3, e, &st) == SH_OK, "%s", st.msg);
    char *t = slurp_text(path);
    CHECK(t && strstr(t, "type=\"Collection\"") &&
          strstr(t, "timestep=\"0.5\" group=\"\" part=\"0\" name=\"grains\" "
                    "file=\"a&amp;b_0001.vtp\"") &&
          strstr(t, "part=\"1\" name=\"walls\" file=\"walls.vtp\""),
          "pvd content:\n%s", t ? t : "");
    free(t);
    e[1].time = NAN;
    tmp_path(path, sizeof path, "bad.pvd");
    CHECK(sh_vtk_write_pvd(path, 3, e, &st) == SH_EINVAL, "NaN time");
    CHECK(count_entries("bad.pvd") == 0, "files left");
}

int main(void)
{
    sh_init();
    const char *fix = getenv("SH_TRAJ_FIXTURE_DIR");
    if (fix) {
        char sp[4096], tp[4096];
        sh_status st;
        snprintf(sp, sizeof sp, "%s/scene.h5", fix);
        snprintf(tp, sizeof tp, "%s/traj.h5", fix);
        if (write_scene(sp, &st) != SH_OK ||
            write_traj(tp, sp, 4, NULL, &st) != SH_OK) {
            fprintf(stderr, "test_traj: fixture: %s\n", st.msg);
            return 1;
        }
        printf("%s\n%s\n", sp, tp);
        return 0;
    }
    make_tmpdir();
    tmp_path(scene_path, sizeof scene_path, "scene.h5");
    sh_status st;
    if (write_scene(scene_path, &st) != SH_OK) {
        fprintf(stderr, "scene fixture: %s\n", st.msg);
        printf("not ok - scene fixture\n");
        remove_tmpdir();
        return 1;
    }
    RUN(test_roundtrip);
    RUN(test_abort);
    RUN(test_failure_close);
    RUN(test_create_errors);
    RUN(test_corrupt);
    RUN(test_vtk_polydata);
    RUN(test_vtk_pvd);
    remove_tmpdir();
    CHECK_EXIT();
}
