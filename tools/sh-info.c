/* sh-info -- describe shdda files: per shape the degree, unit, volume,
 * area, centroid, principal inertia, bounding box, ESD, sphericity and the
 * radius range, as "key: value" lines or JSON.  Reads shdda HDF5 shape files
 * and VCCTL anm files (converted exactly, as sh-fit does). */
#include <hdf5.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cli.h"
#include "shdda/scene.h"

typedef struct info_opts {
    int json;   /* --json */
    int N;      /* -N for anm inputs, -1 = file's degree */
} info_opts;

enum { OPT_JSON = CLI_OPT_TOOL };

static const char usage[] =
"Usage: sh-info [--json] [-N DEGREE] [-o OUT] FILE...\n";

static const char help[] =
"Describe shdda shape files (HDF5, docs/FORMATS.md) and VCCTL anm files\n"
"(*-anm-*.dat, converted exactly as sh-fit does).  For every shape prints\n"
"\"key: value\" lines: file, kind, format_version (HDF5) or anm_degree and\n"
"file_degree (anm), index, name, degree, length_unit, volume, area,\n"
"centroid, inertia (principal moments of inertia about the centroid, unit\n"
"density, ascending), principal_axes (three unit vectors, one per moment),\n"
"bbox (xmin xmax ymin ymax zmin zmax), esd, sphericity, r_min, r_max.\n"
"Shapes are separated by a blank line.\n"
"Scene files (shdda-scene) get one block: file, kind, format_version,\n"
"shapes, bodies (free, fixed, prescribed), materials (name density mu\n"
"cohesion, one key per material), walls and wall_groups (one key per group),\n"
"region, solids_volume, region_volume, solid_fraction (when a region is\n"
"recorded), bbox (of the bodies, conservative), run settings (dt, n_steps,\n"
"gravity, solver, ...; 'run: none' without them).  Trajectory files are not\n"
"supported yet (exit 1).\n"
"\n"
"Options:\n"
"      --json          print a JSON array with one object per shape (same\n"
"                      keys; vectors as arrays, principal_axes as 3 arrays)\n"
"  -N, --degree DEGREE truncate anm inputs to radial degree DEGREE (0..99)\n";

static const struct option info_long[] = {
    {"json", no_argument, NULL, OPT_JSON},
    {"degree", required_argument, NULL, 'N'},
    {NULL, 0, NULL, 0},
};

static int handle(cli_common *c, int id, const char *arg, void *ctx)
{
    info_opts *o = ctx;
    long v;
    int rc;
    switch (id) {
    case OPT_JSON:
        o->json = 1;
        return 0;
    case 'N':
        if ((rc = cli_parse_long(c, "-N", arg, 0, SH_NMAX - 1, &v)))
            return rc;
        o->N = (int)v;
        return 0;
    }
    return cli_usage_error(c, "unknown option");
}

/* ---- output --------------------------------------------------------------*/

typedef struct printer {
    FILE *fp;
    int json;
    int nobj;   /* objects (text: blocks) printed so far */
    int nkey;   /* keys in the current object */
} printer;

static void p_begin(printer *p)
{
    if (p->json)
        fputs(p->nobj ? ",\n  {" : "\n  {", p->fp);
    else if (p->nobj)
        fputc('\n', p->fp);
    p->nobj++;
    p->nkey = 0;
}

static void p_end(printer *p)
{
    if (p->json)
        fputs("\n  }", p->fp);
}

static void p_key(printer *p, const char *k)
{
    if (p->json) {
        fputs(p->nkey ? ",\n    " : "\n    ", p->fp);
        cli_json_string(p->fp, k);
        fputs(": ", p->fp);
    } else {
        fprintf(p->fp, "%s: ", k);
    }
    p->nkey++;
}

static void p_str(printer *p, const char *k, const char *v)
{
    p_key(p, k);
    if (p->json)
        cli_json_string(p->fp, v);
    else
        fprintf(p->fp, "%s\n", v);
}

static void p_int(printer *p, const char *k, long v)
{
    p_key(p, k);
    fprintf(p->fp, p->json ? "%ld" : "%ld\n", v);
}

static void num(printer *p, double v)
{
    if (p->json)
        cli_json_number(p->fp, v);
    else
        fprintf(p->fp, "%.10g", v);
}

static void p_num(printer *p, const char *k, double v)
{
    p_key(p, k);
    num(p, v);
    if (!p->json)
        fputc('\n', p->fp);
}

/* n numbers; in JSON grouped into arrays of `group` (0: one flat array). */
static void p_vec(printer *p, const char *k, const double *v, int n,
                  int group)
{
    p_key(p, k);
    if (p->json && group)
        fputc('[', p->fp);
    for (int i = 0; i < n; i++) {
        if (p->json) {
            if (group && i % group == 0)
                fputs(i ? ", [" : "[", p->fp);
            else if (!group && i == 0)
                fputc('[', p->fp);
            else
                fputs(", ", p->fp);
        } else if (i) {
            fputc(' ', p->fp);
        }
        num(p, v[i]);
        if (p->json && group && i % group == group - 1)
            fputc(']', p->fp);
    }
    if (p->json)
        fputc(']', p->fp);
    else
        fputc('\n', p->fp);
}

static void print_shape(printer *p, const sh_shape *s)
{
    const sh_mass *m = &s->mass;
    double axes[9];
    /* axes as three vectors (column j of m->axes = axis j) */
    for (int j = 0; j < 3; j++)
        for (int i = 0; i < 3; i++)
            axes[3 * j + i] = m->axes[3 * i + j];
    p_str(p, "name", s->name);
    p_int(p, "degree", s->N);
    p_str(p, "length_unit", s->length_unit);
    p_num(p, "volume", m->volume);
    p_num(p, "area", m->area);
    p_vec(p, "centroid", m->centroid, 3, 0);
    p_vec(p, "inertia", m->principal, 3, 0);
    p_vec(p, "principal_axes", axes, 9, 3);
    p_vec(p, "bbox", m->bbox, 6, 0);
    p_num(p, "esd", m->esd);
    p_num(p, "sphericity", m->sphericity);
    p_num(p, "r_min", m->r_min);
    p_num(p, "r_max", m->r_max);
}

/* ---- inputs --------------------------------------------------------------*/

/* 1 if the file carries the HDF5 signature (at 0, 512, 1024, ... as HDF5
 * allows for a user block), 0 if not, -1 (errno set) if it cannot be read. */
static int is_hdf5(const char *path)
{
    static const unsigned char sig[8] = {0x89, 'H', 'D', 'F', '\r', '\n',
                                         0x1a, '\n'};
    unsigned char buf[8];
    FILE *f = fopen(path, "rb");
    int found = 0;
    if (!f)
        return -1;
    for (long off = 0; off <= 8192 && !found; off = off ? 2 * off : 512) {
        if (fseek(f, off, SEEK_SET) != 0 || fread(buf, 1, 8, f) != 8)
            break;
        found = memcmp(buf, sig, 8) == 0;
    }
    fclose(f);
    return found;
}

/* The integer root attribute "format_version" of an HDF5 file, -1 if
 * absent or unreadable.  (Not in the library API yet.) */
static long format_version(const char *path)
{
    long v = -1;
    hid_t f, a;
    int iv;
    f = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
    if (f < 0)
        return -1;
    if (H5Aexists(f, "format_version") > 0 &&
        (a = H5Aopen(f, "format_version", H5P_DEFAULT)) >= 0) {
        if (H5Aread(a, H5T_NATIVE_INT, &iv) >= 0)
            v = iv;
        H5Aclose(a);
    }
    H5Fclose(f);
    return v;
}

static int info_scene(const cli_common *c, printer *p, const char *file)
{
    sh_status st;
    sh_scene *sc = NULL;
    sh_status_clear(&st);
    if (sh_scene_read(file, &sc, &st) != SH_OK)
        return cli_status(c, file, &st);
    int nfree = 0, nfix = 0, npre = 0;
    for (int i = 0; i < sc->n_bodies; i++)
        if (sc->bodies[i].motion == SH_MOTION_FREE)
            nfree++;
        else if (sc->bodies[i].motion == SH_MOTION_FIXED)
            nfix++;
        else
            npre++;
    char buf[256];
    p_begin(p);
    p_str(p, "file", file);
    p_str(p, "kind", "scene");
    p_int(p, "format_version", format_version(file));
    p_int(p, "shapes", sc->n_shapes);
    p_int(p, "bodies", sc->n_bodies);
    p_int(p, "bodies_free", nfree);
    p_int(p, "bodies_fixed", nfix);
    p_int(p, "bodies_prescribed", npre);
    p_int(p, "materials", sc->n_materials);
    for (int i = 0; i < sc->n_materials; i++) {
        const sh_material *m = &sc->materials[i];
        char key[32];
        snprintf(key, sizeof key, "material_%d", i);
        snprintf(buf, sizeof buf, "%s density %g mu %g cohesion %g", m->name,
                 m->density, m->mu, m->cohesion);
        p_str(p, key, buf);
    }
    p_int(p, "walls", sc->n_walls);
    p_int(p, "wall_groups", sc->n_groups);
    for (int g = 0; g < sc->n_groups; g++) {
        char key[32];
        int moving = 0;
        for (int i = sc->groups[g].first;
             i < sc->groups[g].first + sc->groups[g].count; i++)
            moving |= sc->walls[i].motion == SH_MOTION_PRESCRIBED;
        snprintf(key, sizeof key, "wall_group_%d", g);
        snprintf(buf, sizeof buf, "%s (%d primitives%s)", sc->groups[g].desc,
                 sc->groups[g].count, moving ? ", moving" : ", fixed");
        p_str(p, key, buf);
    }
    double vs = sh_scene_solids_volume(sc), vr = sh_region_volume(&sc->region);
    if (sc->region.kind == SH_REGION_BOX) {
        const sh_region *r = &sc->region;
        snprintf(buf, sizeof buf, "box %g %g %g %g %g %g", r->lo[0], r->hi[0],
                 r->lo[1], r->hi[1], r->lo[2], r->hi[2]);
    } else if (sc->region.kind == SH_REGION_CYLINDER) {
        const sh_region *r = &sc->region;
        snprintf(buf, sizeof buf, "cylinder radius %g height %g base %g %g %g",
                 r->radius, r->height, r->centre[0], r->centre[1],
                 r->centre[2]);
    } else {
        snprintf(buf, sizeof buf, "none");
    }
    p_str(p, "region", buf);
    p_num(p, "solids_volume", vs);
    if (vr > 0) {
        p_num(p, "region_volume", vr);
        p_num(p, "solid_fraction", vs / vr);
    }
    if (sc->n_bodies > 0) {
        double bb[6];
        sh_scene_bbox(sc, 0, bb);
        p_vec(p, "bbox", bb, 6, 0);
    }
    const sh_run *r = &sc->run;
    if (!r->present) {
        p_str(p, "run", "none");
    } else {
        p_str(p, "run", "present");
        p_num(p, "dt", r->dt);
        p_int(p, "n_steps", r->n_steps);
        if (r->has_gravity)
            p_vec(p, "gravity", r->gravity, 3, 0);
        else
            p_str(p, "gravity", "none");
        p_str(p, "solver", r->solver);
        if (r->output_every > 0)
            p_int(p, "output_every", r->output_every);
        if (r->checkpoint_every > 0)
            p_int(p, "checkpoint_every", r->checkpoint_every);
        if (!isnan(r->d_contact))
            p_num(p, "d_contact", r->d_contact);
        if (!isnan(r->d_overlap))
            p_num(p, "d_overlap", r->d_overlap);
        p_num(p, "newmark_gamma", r->newmark_gamma);
        p_num(p, "newmark_beta", r->newmark_beta);
    }
    p_end(p);
    sh_scene_free(sc);
    return CLI_EXIT_OK;
}

static int info_h5(const cli_common *c, printer *p, const char *file)
{
    char kind[64];
    sh_status st;
    sh_shape **shapes = NULL;
    int n = 0;
    long fv;

    sh_status_clear(&st);
    if (sh_h5_file_kind(file, kind, sizeof kind, &st) != SH_OK)
        return cli_status(c, file, &st);
    if (strcmp(kind, "scene") == 0)
        return info_scene(c, p, file);
    if (strcmp(kind, "shape") != 0) {
        char what[96];
        snprintf(what, sizeof what, "%s (not supported yet)", kind);
        p_begin(p);
        p_str(p, "file", file);
        if (p->json) {
            p_str(p, "kind", kind);
            p_str(p, "error", "not supported yet");
        } else {
            p_str(p, "kind", what);
        }
        p_end(p);
        return cli_error(c, file, "kind: %s", what);
    }
    if (sh_h5_read_shapes(file, &shapes, &n, &st) != SH_OK)
        return cli_status(c, file, &st);
    fv = format_version(file);
    for (int i = 0; i < n; i++) {
        p_begin(p);
        p_str(p, "file", file);
        p_str(p, "kind", kind);
        p_int(p, "format_version", fv);
        p_int(p, "index", i);
        print_shape(p, shapes[i]);
        p_end(p);
    }
    if (n == 0)
        cli_warn(c, file, "no shapes in the file");
    sh_h5_free_shapes(shapes, n);
    return CLI_EXIT_OK;
}

static int info_anm(const cli_common *c, const info_opts *o, printer *p,
                    const char *file)
{
    sh_status st;
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    int anm_N, file_N, rc = CLI_EXIT_OK;

    sh_status_clear(&st);
    if (sh_anm_read(file, o->N, &a, &st) != SH_OK)
        return cli_status(c, file, &st);
    anm_N = a->N;
    file_N = a->file_degree;
    if (a->sym_warnings > 0)
        cli_warn(c, file,
                 "%d coefficient pair%s violate%s a_{n,-m} = (-1)^m "
                 "conj(a_nm) (largest deviation %.3g)",
                 a->sym_warnings, a->sym_warnings == 1 ? "" : "s",
                 a->sym_warnings == 1 ? "s" : "", a->sym_maxdev);
    if (sh_anm_to_shape(a, &s, &st) != SH_OK ||
        sh_shape_prepare(s, &st) != SH_OK) {
        rc = cli_status(c, file, &st);
        goto done;
    }
    if (!s->name[0])
        cli_stem(file, s->name, sizeof s->name);
    p_begin(p);
    p_str(p, "file", file);
    p_str(p, "kind", "anm");
    p_int(p, "anm_degree", anm_N);
    p_int(p, "file_degree", file_N);
    p_int(p, "index", 0);
    print_shape(p, s);
    p_end(p);
done:
    sh_shape_free(s);
    sh_anm_free(a);
    return rc;
}

static int info_file(const cli_common *c, const info_opts *o, printer *p,
                     const char *file)
{
    int h5, rc;
    if ((rc = cli_check_input(c, file)))
        return rc;
    h5 = is_hdf5(file);
    if (h5 < 0)
        return cli_error(c, file, "cannot open (%m)");
    if (h5)
        return info_h5(c, p, file);
    if (cli_has_suffix(file, ".h5") || cli_has_suffix(file, ".hdf5") ||
        cli_has_suffix(file, ".hdf"))
        return cli_error(c, file, "not an HDF5 file (no HDF5 signature)");
    return info_anm(c, o, p, file);
}

int main(int argc, char **argv)
{
    info_opts o = {0, -1};
    cli_tool tool = {"sh-info", usage, help, "N:", info_long, handle, &o};
    cli_common c;
    cli_out out;
    printer p = {0};
    int first, rc = CLI_EXIT_OK;

    cli_parse(argc, argv, &tool, &c, &first);
    if (first >= argc) {
        rc = cli_usage_error(&c, "no input file");
        goto done;
    }
    if ((rc = cli_out_open(&c, c.output, &out)))
        goto done;
    p.fp = out.fp;
    p.json = o.json;
    if (p.json)
        fputc('[', p.fp);
    for (int i = first; i < argc; i++) {
        int r = info_file(&c, &o, &p, argv[i]);
        if (r > rc)
            rc = r;
    }
    if (p.json)
        fputs(p.nobj ? "\n]\n" : "]\n", p.fp);
    /* a named output file is only kept when every input was described */
    {
        int r = cli_out_close(&c, &out, rc == CLI_EXIT_OK || !out.tmp);
        if (r > rc)
            rc = r;
    }
done:
    cli_free(&c);
    return rc;
}
