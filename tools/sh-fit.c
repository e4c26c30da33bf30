/* sh-fit -- fit SH-body shapes (paper Eq. 1, 6) to VCCTL anm files, surface
 * meshes, voxel images and point clouds, and write an shdda HDF5 shape file
 * with a "fit" diagnostics group per fitted shape (docs/FORMATS.md, FIT.md). */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "cli.h"
#include "shdda/fit.h"

enum {
    OPT_FROM = CLI_OPT_TOOL, OPT_UNIT, OPT_TARGET, OPT_METHOD, OPT_TIKH,
    OPT_SAMPLES, OPT_MAXNS, OPT_REPORT, OPT_REPFMT, OPT_DIMS, OPT_TYPE,
    OPT_BYTEORDER, OPT_HEADER, OPT_SPACING, OPT_ORIGIN, OPT_DATASET,
    OPT_THRESH, OPT_ALL, OPT_CONN, OPT_NOVOIDS, OPT_NOSPLIT, OPT_SIGMA, OPT_GREYLEVEL,
    OPT_MINFRAC, OPT_MESHIO, OPT_MESHOUT
};

enum { K_AUTO, K_ANM, K_MESH, K_VOX, K_POINTS };

typedef struct fit_opts {
    int kind;               /* K_* */
    int N;                  /* -N, -1 = default */
    const char *unit;
    sh_fit_opts fo;
    sh_voxel_opts vo;
    const char *report, *report_fmt;
    int dims[3], dims_set, type, big_endian;
    long header;
    double spacing[3], origin[3];
    const char *dataset;
    int meshio;             /* force the meshio helper */
    const char *mesh_out;
} fit_opts;

static const char usage[] =
"Usage: sh-fit FILE... -o OUT.h5 [--from anm|mesh|voxels|points] [-N DEGREE]\n"
"              [--target-error E] [--report FILE] [options]\n";

static const char help[] =
"Fit SH-body surfaces x(theta,phi) = C Y(theta,phi) (Fan et al. 2019, Eq. 1, 6)\n"
"and write them, with their exact volume, centroid and inertia, to one shdda\n"
"HDF5 shape file (docs/FORMATS.md), with fit diagnostics per shape.\n"
"\n"
"Input kinds (--from, else from the file name):\n"
"  anm     VCCTL *-anm-*.dat / *.anm: exact conversion (degree N -> N+1)\n"
"  mesh    surface meshes: STL, PLY, OBJ, OFF natively; any other format\n"
"          meshio reads (VTK, VTU, Gmsh, ...) through python/sh_mesh_helper.py\n"
"  voxels  *.tif/*.tiff (multi-page; strips or tiles; none, LZW, Deflate\n"
"          or PackBits), *.h5/*.hdf5 (rank-3 dataset), *.raw (with --dims,\n"
"          --type); binary or grey images\n"
"  points  *.xyz/*.pts/*.txt: 'x y z [nx ny nz]' lines\n"
"\n"
"Fit options (mesh, voxels, points):\n"
"  -N, --degree N          degree of x, y, z (1..100, default 15).  For anm:\n"
"                          truncate the radial file to N (shape degree N+1)\n"
"      --target-error E    smallest degree 2..30 whose RMS radial residual\n"
"                          is <= E r_eq (e.g. 0.005)\n"
"      --method M          normal (default), qr, svd, quadrature\n"
"      --tikhonov L        Tikhonov weight (squared surface Laplacian), 0\n"
"      --samples N         rays for normal/qr/svd (default 4225)\n"
"      --max-nonstar F     refuse when more than this fraction of rays from\n"
"                          the centroid cross the surface other than once\n"
"                          (default 0.01)\n"
"      --report FILE       diagnostics per shape, TSV ('-' = stdout) or\n"
"                          JSON (FILE ending in .json, or --report-format)\n"
"      --report-format F   tsv or json\n"
"      --mesh-out FILE     also write the fitted surfaces as a mesh (.stl,\n"
"                          .ply or .obj)\n"
"      --meshio            read meshes through the meshio helper even for\n"
"                          STL/PLY/OBJ/OFF\n"
"      --length-unit UNIT  length unit recorded (default \"file units\" for\n"
"                          anm, else \"unknown\")\n"
"\n"
"Voxel options:\n"
"      --dims NX,NY,NZ     raw image size (x fastest)\n"
"      --type T            raw voxel type: uint8 (default), uint16, int16,\n"
"                          uint32, int32, float32, float64\n"
"      --byte-order O      little (default) or big\n"
"      --header BYTES      raw header bytes to skip (0)\n"
"      --spacing S[,SY,SZ] voxel size (1)\n"
"      --origin X,Y,Z      position of voxel (0,0,0) (0,0,0)\n"
"      --dataset NAME      HDF5 dataset (default: the only rank-3 one)\n"
"      --threshold T       inside: value >= T (default: binary midpoint,\n"
"                          grey: Otsu)\n"
"      --all               fit every grain (connected component), one shape\n"
"                          each; default: the largest only\n"
"      --connectivity C    6 (default), 18 or 26\n"
"      --min-fraction F    components below F x the largest are specks\n"
"                          (dropped, reported; default 0.01)\n"
"      --no-fill-voids     keep internal voids\n"
"      --no-split          do not split touching grains\n"
"      --sigma S           Gaussian smoothing before the surface, voxels\n"
"                          (default 1 for binary images, 0 for grey)\n"
"      --grey-level L      grey images: volume (default: the level that\n"
"                          encloses the image's partial-volume sum, which\n"
"                          the scanner's blur preserves) or threshold (the\n"
"                          threshold itself; shrunk at convex parts)\n"
"\n"
"Unless -q, prints one summary line per shape and warnings (non-star rays,\n"
"specks, voids, holes, grains cut by the image border, splits).\n";

static const struct option fit_long[] = {
    {"from", required_argument, NULL, OPT_FROM},
    {"degree", required_argument, NULL, 'N'},
    {"length-unit", required_argument, NULL, OPT_UNIT},
    {"target-error", required_argument, NULL, OPT_TARGET},
    {"method", required_argument, NULL, OPT_METHOD},
    {"tikhonov", required_argument, NULL, OPT_TIKH},
    {"samples", required_argument, NULL, OPT_SAMPLES},
    {"max-nonstar", required_argument, NULL, OPT_MAXNS},
    {"report", required_argument, NULL, OPT_REPORT},
    {"report-format", required_argument, NULL, OPT_REPFMT},
    {"dims", required_argument, NULL, OPT_DIMS},
    {"type", required_argument, NULL, OPT_TYPE},
    {"byte-order", required_argument, NULL, OPT_BYTEORDER},
    {"header", required_argument, NULL, OPT_HEADER},
    {"spacing", required_argument, NULL, OPT_SPACING},
    {"origin", required_argument, NULL, OPT_ORIGIN},
    {"dataset", required_argument, NULL, OPT_DATASET},
    {"threshold", required_argument, NULL, OPT_THRESH},
    {"all", no_argument, NULL, OPT_ALL},
    {"connectivity", required_argument, NULL, OPT_CONN},
    {"no-fill-voids", no_argument, NULL, OPT_NOVOIDS},
    {"no-split", no_argument, NULL, OPT_NOSPLIT},
    {"sigma", required_argument, NULL, OPT_SIGMA},
    {"grey-level", required_argument, NULL, OPT_GREYLEVEL},
    {"min-fraction", required_argument, NULL, OPT_MINFRAC},
    {"meshio", no_argument, NULL, OPT_MESHIO},
    {"mesh-out", required_argument, NULL, OPT_MESHOUT},
    {NULL, 0, NULL, 0},
};

/* "a,b,c" (or one value for all three when allow1) */
static int parse3(const cli_common *c, const char *opt, const char *arg,
                  int allow1, double min, double out[3])
{
    char buf[256];
    snprintf(buf, sizeof buf, "%s", arg);
    char *parts[3];
    int n = 0;
    for (char *tok = strtok(buf, ","); tok && n < 4; tok = strtok(NULL, ","))
        if (n < 3)
            parts[n++] = tok;
        else
            n++;
    if (!(n == 3 || (allow1 && n == 1)))
        return cli_usage_error(c, "%s: expected %s (%s)", opt,
                               allow1 ? "one or three comma-separated numbers"
                                      : "three comma-separated numbers", arg);
    for (int i = 0; i < n; i++) {
        int rc = cli_parse_double(c, opt, parts[i], min, 1e300, &out[i]);
        if (rc)
            return rc;
    }
    if (n == 1)
        out[1] = out[2] = out[0];
    return 0;
}

static int handle(cli_common *c, int id, const char *arg, void *ctx)
{
    fit_opts *o = ctx;
    long v;
    double d, t3[3];
    int rc;
    switch (id) {
    case 'f':
    case OPT_FROM:
        if (!strcmp(arg, "anm")) o->kind = K_ANM;
        else if (!strcmp(arg, "mesh")) o->kind = K_MESH;
        else if (!strcmp(arg, "voxels")) o->kind = K_VOX;
        else if (!strcmp(arg, "points")) o->kind = K_POINTS;
        else
            return cli_usage_error(c, "--from %s: unknown input kind (anm, "
                                   "mesh, voxels, points)", arg);
        return 0;
    case 'N':
        if ((rc = cli_parse_long(c, "-N", arg, 0, SH_NMAX - 1, &v)))
            return rc;
        o->N = (int)v;
        return 0;
    case OPT_UNIT:
        if (!*arg || strlen(arg) >= sizeof ((sh_shape *)0)->length_unit)
            return cli_usage_error(c, "--length-unit: empty or longer than "
                                   "%zu characters (%s)",
                                   sizeof ((sh_shape *)0)->length_unit - 1, arg);
        o->unit = arg;
        return 0;
    case OPT_TARGET:
        if ((rc = cli_parse_double(c, "--target-error", arg, 1e-12, 1, &d)))
            return rc;
        o->fo.target_error = d;
        return 0;
    case OPT_METHOD:
        if ((o->fo.method = sh_fit_method_id(arg)) < 0)
            return cli_usage_error(c, "--method %s: unknown (normal, qr, svd, "
                                   "quadrature)", arg);
        return 0;
    case OPT_TIKH:
        return cli_parse_double(c, "--tikhonov", arg, 0, 1e12, &o->fo.lambda);
    case OPT_SAMPLES:
        if ((rc = cli_parse_long(c, "--samples", arg, 16, 10000000, &v)))
            return rc;
        o->fo.nsamples = (int)v;
        return 0;
    case OPT_MAXNS:
        return cli_parse_double(c, "--max-nonstar", arg, 0, 1, &o->fo.max_nonstar);
    case OPT_REPORT:
        o->report = arg;
        return 0;
    case OPT_REPFMT:
        if (strcmp(arg, "tsv") && strcmp(arg, "json"))
            return cli_usage_error(c, "--report-format %s: tsv or json", arg);
        o->report_fmt = arg;
        return 0;
    case OPT_DIMS:
        if ((rc = parse3(c, "--dims", arg, 0, 1, t3)))
            return rc;
        for (int i = 0; i < 3; i++) {
            if (t3[i] != floor(t3[i]) || t3[i] > INT_MAX)
                return cli_usage_error(c, "--dims: not integers (%s)", arg);
            o->dims[i] = (int)t3[i];
        }
        o->dims_set = 1;
        return 0;
    case OPT_TYPE:
        if ((o->type = sh_vox_type_id(arg)) < 0)
            return cli_usage_error(c, "--type %s: unknown (uint8, uint16, "
                                   "int16, uint32, int32, float32, float64)", arg);
        return 0;
    case OPT_BYTEORDER:
        if (!strcmp(arg, "little")) o->big_endian = 0;
        else if (!strcmp(arg, "big")) o->big_endian = 1;
        else return cli_usage_error(c, "--byte-order %s: little or big", arg);
        return 0;
    case OPT_HEADER:
        if ((rc = cli_parse_long(c, "--header", arg, 0, LONG_MAX, &v)))
            return rc;
        o->header = v;
        return 0;
    case OPT_SPACING:
        return parse3(c, "--spacing", arg, 1, 1e-300, o->spacing);
    case OPT_ORIGIN:
        return parse3(c, "--origin", arg, 0, -1e300, o->origin);
    case OPT_DATASET:
        o->dataset = arg;
        return 0;
    case OPT_THRESH:
        return cli_parse_double(c, "--threshold", arg, -1e300, 1e300, &o->vo.threshold);
    case OPT_ALL:
        o->vo.all = 1;
        return 0;
    case OPT_CONN:
        if ((rc = cli_parse_long(c, "--connectivity", arg, 6, 26, &v)))
            return rc;
        if (v != 6 && v != 18 && v != 26)
            return cli_usage_error(c, "--connectivity: 6, 18 or 26 (%s)", arg);
        o->vo.connectivity = (int)v;
        return 0;
    case OPT_NOVOIDS:
        o->vo.fill_voids = 0;
        return 0;
    case OPT_NOSPLIT:
        o->vo.split = 0;
        return 0;
    case OPT_SIGMA:
        return cli_parse_double(c, "--sigma", arg, 0, 20, &o->vo.sigma);
    case OPT_GREYLEVEL:
        if (!strcmp(arg, "volume"))
            o->vo.grey_volume = 1;
        else if (!strcmp(arg, "threshold"))
            o->vo.grey_volume = 0;
        else
            return cli_usage_error(c, "--grey-level: volume or threshold (%s)", arg);
        return 0;
    case OPT_MINFRAC:
        return cli_parse_double(c, "--min-fraction", arg, 0, 1, &o->vo.min_fraction);
    case OPT_MESHIO:
        o->meshio = 1;
        return 0;
    case OPT_MESHOUT:
        o->mesh_out = arg;
        return 0;
    }
    return cli_usage_error(c, "unknown option");
}

static int kind_of(const char *f)
{
    static const char *anm[] = {".dat", ".anm"};
    static const char *mesh[] = {".stl", ".ply", ".obj", ".off", ".vtk", ".vtu",
                                 ".msh", ".mesh", ".xdmf", ".med", ".inp",
                                 ".wrl", ".ugrid", ".bdf", ".nas"};
    static const char *vox[] = {".tif", ".tiff", ".h5", ".hdf5", ".raw"};
    static const char *pts[] = {".xyz", ".pts", ".txt", ".asc"};
    for (size_t i = 0; i < sizeof anm / sizeof *anm; i++)
        if (cli_has_suffix(f, anm[i])) return K_ANM;
    for (size_t i = 0; i < sizeof mesh / sizeof *mesh; i++)
        if (cli_has_suffix(f, mesh[i])) return K_MESH;
    for (size_t i = 0; i < sizeof vox / sizeof *vox; i++)
        if (cli_has_suffix(f, vox[i])) return K_VOX;
    for (size_t i = 0; i < sizeof pts / sizeof *pts; i++)
        if (cli_has_suffix(f, pts[i])) return K_POINTS;
    return K_AUTO;
}


typedef struct outs {
    sh_shape **s;
    sh_fit_diag *d;
    char **input;
    int n, cap;
} outs;

static int push(outs *o, sh_shape *s, const sh_fit_diag *d, const char *in)
{
    if (o->n == o->cap) {
        int nc = o->cap ? 2 * o->cap : 8;
        sh_shape **ns = realloc(o->s, nc * sizeof *ns);
        if (!ns) return -1;
        o->s = ns;
        sh_fit_diag *nd = realloc(o->d, nc * sizeof *nd);
        if (!nd) return -1;
        o->d = nd;
        char **ni = realloc(o->input, nc * sizeof *ni);
        if (!ni) return -1;
        o->input = ni;
        o->cap = nc;
    }
    o->s[o->n] = s;
    o->d[o->n] = *d;
    o->input[o->n] = (char *)in;
    o->n++;
    return 0;
}

static void name_shape(const cli_common *c, outs *o, int i, const char *stem,
                       int idx, int total)
{
    char base[128];
    if (total > 1)
        snprintf(base, sizeof base, "%.100s-%d", stem, idx);
    else
        snprintf(base, sizeof base, "%s", stem);
    char name[128];
    snprintf(name, sizeof name, "%s", base);
    for (int k = 2;; k++) {
        int clash = 0;
        for (int j = 0; j < i; j++)
            if (!strcmp(o->s[j]->name, name))
                clash = 1;
        if (!clash)
            break;
        snprintf(name, sizeof name, "%.110s-%d", base, k);
    }
    if (strcmp(name, base))
        cli_warn(c, o->input[i], "shape name %s already used; naming it %s",
                 base, name);
    snprintf(o->s[i]->name, sizeof o->s[i]->name, "%s", name);
}

static void warn_diag(const cli_common *c, const char *what, const sh_fit_diag *d,
                      const sh_fit_opts *fo)
{
    const sh_mesh_report *r = &d->mesh;
    if (d->nonstar > 0)
        cli_warn(c, what, "%.2f%% of the rays from the centroid cross the "
                 "surface more than once or not at all (outermost crossing "
                 "used; limit %.2f%%)", 100 * d->nonstar, 100 * fo->max_nonstar);
    if (r->removed_components)
        cli_warn(c, what, "dropped %d disconnected mesh piece%s (area %.4g, "
                 "volume %.4g)", r->removed_components,
                 r->removed_components == 1 ? "" : "s", r->removed_area,
                 r->removed_volume);
    if (r->holes_filled)
        cli_warn(c, what, "open mesh: closed %d hole%s (%d boundary edges)",
                 r->holes_filled, r->holes_filled == 1 ? "" : "s", r->hole_edges);
    if (r->nonmanifold_edges)
        cli_warn(c, what, "%d non-manifold edges", r->nonmanifold_edges);
    if (r->inverted)
        cli_warn(c, what, "mesh was inside out (flipped)");
    if (r->duplicates || r->degenerate)
        cli_verbose(c, 1, "%s: dropped %d duplicate and %d degenerate "
                    "triangles", what, r->duplicates, r->degenerate);
    if (d->specks)
        cli_warn(c, what, "dropped %d speck%s / other component%s (%lld voxels)",
                 d->specks, d->specks == 1 ? "" : "s", d->specks == 1 ? "" : "s",
                 d->speck_voxels);
    if (d->voids)
        cli_warn(c, what, "filled %d internal void%s (%lld voxels)", d->voids,
                 d->voids == 1 ? "" : "s", d->void_voxels);
    if (d->touches_border)
        cli_warn(c, what, "grain reaches the image border: cut off by the "
                 "image, closed along it");
    if (d->split_from)
        cli_warn(c, what, "split from a component of %d touching grains",
                 d->split_from);
    if (fo->target_error > 0 && d->residual_rel > fo->target_error)
        cli_warn(c, what, "target error %g not reached (%.3g at degree %d)",
                 fo->target_error, d->residual_rel, d->degree);
}

static void report_tsv(FILE *f, const outs *o)
{
    fprintf(f, "name\tinput\tkind\tmethod\tdegree\tsamples\tr_eq\trms\thausdorff"
            "\trms_rel\tmax_rel\tresidual_rel\tvolume_input\tvolume_fit\tvolume_error"
            "\tarea_input\tarea_fit\tarea_error\tnonstar\tfit_ms\tvoxels\tspecks"
            "\tvoids\tvoid_voxels\tholes_filled\tremoved_pieces\ttouches_border"
            "\tsplit_from\n");
    for (int i = 0; i < o->n; i++) {
        const sh_fit_diag *d = &o->d[i];
        fprintf(f, "%s\t%s\t%s\t%s\t%d\t%d\t%.6g\t%.6g\t%.6g\t%.6g\t%.6g\t%.6g"
                "\t%.8g\t%.8g\t%.6g\t%.8g\t%.8g\t%.6g\t%.6g\t%.4g\t%lld\t%d\t%d"
                "\t%lld\t%d\t%d\t%d\t%d\n",
                o->s[i]->name, o->input[i], d->input_kind, d->method,
                o->s[i]->N, d->nsamples, d->r_eq, d->rms, d->hausdorff,
                d->rms_rel, d->max_rel, d->residual_rel, d->volume_input,
                d->volume_fit, d->volume_error, d->area_input, d->area_fit,
                d->area_error, d->nonstar, 1e3 * d->fit_seconds, d->voxels,
                d->specks, d->voids, d->void_voxels, d->mesh.holes_filled,
                d->mesh.removed_components, d->touches_border, d->split_from);
    }
}

static void report_json(FILE *f, const outs *o)
{
    fputs("[\n", f);
    for (int i = 0; i < o->n; i++) {
        const sh_fit_diag *d = &o->d[i];
        fputs("  {\"name\": ", f);
        cli_json_string(f, o->s[i]->name);
        fputs(", \"input\": ", f);
        cli_json_string(f, o->input[i]);
        fputs(", \"kind\": ", f);
        cli_json_string(f, d->input_kind);
        fputs(", \"method\": ", f);
        cli_json_string(f, d->method);
        fprintf(f, ", \"degree\": %d, \"samples\": %d", o->s[i]->N, d->nsamples);
        const struct { const char *k; double v; } nums[] = {
            {"r_eq", d->r_eq}, {"rms", d->rms}, {"hausdorff", d->hausdorff},
            {"rms_rel", d->rms_rel}, {"max_rel", d->max_rel},
            {"residual_rel", d->residual_rel}, {"volume_input", d->volume_input},
            {"volume_fit", d->volume_fit}, {"volume_error", d->volume_error},
            {"area_input", d->area_input}, {"area_fit", d->area_fit},
            {"area_error", d->area_error}, {"nonstar", d->nonstar},
            {"fit_ms", 1e3 * d->fit_seconds}};
        for (size_t k = 0; k < sizeof nums / sizeof *nums; k++) {
            fprintf(f, ", \"%s\": ", nums[k].k);
            cli_json_number(f, nums[k].v);
        }
        fprintf(f, ", \"voxels\": %lld, \"specks\": %d, \"voids\": %d, "
                "\"void_voxels\": %lld, \"holes_filled\": %d, "
                "\"removed_pieces\": %d, \"touches_border\": %d, "
                "\"split_from\": %d}%s\n", d->voxels, d->specks, d->voids,
                d->void_voxels, d->mesh.holes_filled,
                d->mesh.removed_components, d->touches_border, d->split_from,
                i + 1 < o->n ? "," : "");
    }
    fputs("]\n", f);
}

static int finish(const cli_common *c, const fit_opts *o, sh_shape *s,
                  const char *file, const char *defunit)
{
    snprintf(s->length_unit, sizeof s->length_unit, "%s", o->unit ? o->unit : defunit);
    free(s->source);
    if (!(s->source = strdup(file)))
        return cli_error(c, file, "out of memory");
    return 0;
}

static int do_anm(const cli_common *c, const fit_opts *o, const char *file,
                  outs *out)
{
    sh_status st;
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    sh_fit_diag d;
    memset(&d, 0, sizeof d);
    d.degree = -1; /* no fit group */
    snprintf(d.input_kind, sizeof d.input_kind, "anm");
    snprintf(d.method, sizeof d.method, "exact");
    if (sh_anm_read(file, o->N, &a, &st) != SH_OK)
        return cli_status(c, file, &st);
    if (a->sym_warnings > 0)
        cli_warn(c, file,
                 "%d coefficient pair%s violate%s a_{n,-m} = (-1)^m "
                 "conj(a_nm) (largest deviation %.3g); the m >= 0 "
                 "coefficients are used",
                 a->sym_warnings, a->sym_warnings == 1 ? "" : "s",
                 a->sym_warnings == 1 ? "s" : "", a->sym_maxdev);
    cli_verbose(c, 1, "%s: anm degree %d (file degree %d) -> shape degree %d",
                file, a->N, a->file_degree, a->N + 1);
    d.nsamples = a->file_degree; /* reused in the summary */
    d.rays = a->N;
    int rc = sh_anm_to_shape(a, &s, &st);
    sh_anm_free(a);
    if (rc)
        return cli_status(c, file, &st);
    if ((rc = finish(c, o, s, file, "file units")))
        return rc;
    if (sh_shape_prepare(s, &st) != SH_OK) {
        sh_shape_free(s);
        return cli_status(c, file, &st);
    }
    d.volume_fit = s->mass.volume;
    d.area_fit = s->mass.area;
    d.r_eq = cbrt(3 * s->mass.volume / (4 * M_PI));
    d.volume_input = d.area_input = d.volume_error = d.area_error = NAN;
    d.rms = d.hausdorff = d.rms_rel = d.max_rel = d.residual_rel = NAN;
    char stem[128];
    cli_stem(file, stem, sizeof stem);
    if (push(out, s, &d, file))
        return cli_error(c, NULL, "out of memory");
    name_shape(c, out, out->n - 1, stem, 1, 1);
    return 0;
}

static int fit_one_mesh(const cli_common *c, const fit_opts *o, sh_mesh *m,
                        sh_fit_diag *d, const char *file, const char *stem,
                        int idx, int total, outs *out)
{
    sh_status st;
    sh_shape *s = NULL;
    char what[600];
    if (total > 1)
        snprintf(what, sizeof what, "%s: grain %d", file, idx);
    else
        snprintf(what, sizeof what, "%s", file);
    if (sh_fit_mesh(m, &o->fo, &s, d, &st) != SH_OK)
        return cli_status(c, what, &st);
    int rc = finish(c, o, s, file, "unknown");
    if (rc) {
        sh_shape_free(s);
        return rc;
    }
    warn_diag(c, what, d, &o->fo);
    if (push(out, s, d, file)) {
        sh_shape_free(s);
        return cli_error(c, NULL, "out of memory");
    }
    name_shape(c, out, out->n - 1, stem, idx, total);
    return 0;
}

static int do_mesh(const cli_common *c, const fit_opts *o, const char *file,
                   const char *helper, outs *out)
{
    sh_status st;
    sh_mesh *m = NULL;
    sh_fit_diag d;
    memset(&d, 0, sizeof d);
    snprintf(d.input_kind, sizeof d.input_kind, "mesh");
    if (sh_mesh_read(file, !o->meshio, NULL, helper, &m, &st) != SH_OK)
        return cli_status(c, file, &st);
    if (sh_mesh_clean(m, &d.mesh, &st) != SH_OK) {
        sh_mesh_free(m);
        return cli_status(c, file, &st);
    }
    cli_verbose(c, 1, "%s: %d vertices, %d triangles after clean-up", file,
                m->nv, m->nt);
    char stem[128];
    cli_stem(file, stem, sizeof stem);
    int rc = fit_one_mesh(c, o, m, &d, file, stem, 1, 1, out);
    sh_mesh_free(m);
    return rc;
}

static int do_vox(const cli_common *c, const fit_opts *o, const char *file,
                  outs *out)
{
    sh_status st;
    sh_volume *v = NULL;
    int rc;
    if (cli_has_suffix(file, ".tif") || cli_has_suffix(file, ".tiff"))
        rc = sh_volume_read_tiff(file, &v, &st);
    else if (cli_has_suffix(file, ".h5") || cli_has_suffix(file, ".hdf5"))
        rc = sh_volume_read_h5(file, o->dataset, &v, &st);
    else {
        if (!o->dims_set)
            return cli_usage_error(c, "%s: a raw image needs --dims NX,NY,NZ "
                                   "(and --type)", file);
        rc = sh_volume_read_raw(file, o->dims, o->type, o->big_endian,
                                o->header, &v, &st);
    }
    if (rc)
        return cli_status(c, file, &st);
    memcpy(v->spacing, o->spacing, sizeof v->spacing);
    memcpy(v->origin, o->origin, sizeof v->origin);
    sh_mesh **meshes = NULL;
    sh_fit_diag *diags = NULL;
    sh_voxel_report rep;
    int n = 0;
    rc = sh_voxel_surfaces(v, &o->vo, &meshes, &diags, &n, &rep, &st);
    sh_volume_free(v);
    if (rc)
        return cli_status(c, file, &st);
    cli_verbose(c, 1, "%s: threshold %g (%s image), %lld foreground voxels, "
                "%d components, %d specks, %d grains", file, rep.threshold,
                rep.binary ? "binary" : "grey", rep.foreground, rep.components,
                rep.specks, rep.grains);
    if (!rep.binary && o->vo.grey_volume)
        cli_verbose(c, 1, "%s: grey levels: background %g, grain %g "
                    "(partial-volume surface level)", file, rep.bg_level,
                    rep.fg_level);
    char stem[128];
    cli_stem(file, stem, sizeof stem);
    int bad = 0;
    for (int i = 0; i < n; i++) {
        int r = fit_one_mesh(c, o, meshes[i], &diags[i], file, stem, i + 1, n, out);
        if (r)
            bad = r;
        sh_mesh_free(meshes[i]);
    }
    free(meshes);
    free(diags);
    return bad;
}

static int do_points(const cli_common *c, const fit_opts *o, const char *file,
                     outs *out)
{
    sh_status st;
    size_t n;
    double *p, *q;
    if (sh_points_read(file, &n, &p, &q, &st) != SH_OK)
        return cli_status(c, file, &st);
    sh_shape *s = NULL;
    sh_fit_diag d;
    int rc = sh_fit_points(n, p, q, &o->fo, &s, &d, &st);
    free(p);
    free(q);
    if (rc)
        return cli_status(c, file, &st);
    if ((rc = finish(c, o, s, file, "unknown"))) {
        sh_shape_free(s);
        return rc;
    }
    warn_diag(c, file, &d, &o->fo);
    char stem[128];
    cli_stem(file, stem, sizeof stem);
    if (push(out, s, &d, file)) {
        sh_shape_free(s);
        return cli_error(c, NULL, "out of memory");
    }
    name_shape(c, out, out->n - 1, stem, 1, 1);
    return 0;
}

static int write_meshes(const cli_common *c, const char *path, const outs *o)
{
    sh_mesh *all = sh_mesh_alloc(1024, 2048);
    sh_status st;
    if (!all)
        return cli_error(c, path, "out of memory");
    for (int i = 0; i < o->n; i++) {
        sh_mesh *m = NULL;
        if (sh_mesh_from_shape(o->s[i], 64, 128, &m, &st)) {
            sh_mesh_free(all);
            return cli_status(c, path, &st);
        }
        int base = all->nv;
        for (int k = 0; k < m->nv; k++)
            sh_mesh_add_vertex(all, m->v[3 * k], m->v[3 * k + 1], m->v[3 * k + 2]);
        for (int t = 0; t < m->nt; t++)
            sh_mesh_add_tri(all, base + m->t[3 * t], base + m->t[3 * t + 1],
                            base + m->t[3 * t + 2]);
        sh_mesh_free(m);
    }
    int rc;
    if (cli_has_suffix(path, ".stl"))
        rc = sh_mesh_write_stl(path, all, &st);
    else if (cli_has_suffix(path, ".ply"))
        rc = sh_mesh_write_ply(path, all, &st);
    else
        rc = sh_mesh_write_obj(path, all, &st);
    sh_mesh_free(all);
    return rc ? cli_status(c, path, &st) : 0;
}

int main(int argc, char **argv)
{
    fit_opts o;
    memset(&o, 0, sizeof o);
    o.N = -1;
    sh_fit_opts_default(&o.fo);
    sh_voxel_opts_default(&o.vo);
    o.type = SH_VOX_U8;
    o.spacing[0] = o.spacing[1] = o.spacing[2] = 1;
    cli_tool tool = {"sh-fit", usage, help, "f:N:", fit_long, handle, &o};
    cli_common c;
    int first, nin, rc = CLI_EXIT_OK;
    outs out = {0};
    char *helper = NULL;
    sh_status st;

    cli_parse(argc, argv, &tool, &c, &first);
    nin = argc - first;
    if (nin < 1) {
        rc = cli_usage_error(&c, "no input file");
        goto done;
    }
    if (!c.output) {
        rc = cli_usage_error(&c, "no output file (-o OUT.h5)");
        goto done;
    }
    if (strcmp(c.output, "-") == 0) {
        rc = cli_usage_error(&c, "-o -: an HDF5 shape file cannot go to "
                                 "standard output");
        goto done;
    }
    if (o.mesh_out && !cli_has_suffix(o.mesh_out, ".stl") &&
        !cli_has_suffix(o.mesh_out, ".ply") && !cli_has_suffix(o.mesh_out, ".obj")) {
        rc = cli_usage_error(&c, "--mesh-out %s: .stl, .ply or .obj", o.mesh_out);
        goto done;
    }
    for (int i = first; i < argc; i++)
        if (o.kind == K_AUTO && kind_of(argv[i]) == K_AUTO) {
            rc = cli_usage_error(&c, "%s: cannot tell the input kind from the "
                                 "name; give --from KIND (anm, mesh, voxels, "
                                 "points)", argv[i]);
            goto done;
        }
    if (o.N >= 0) {
        o.fo.N = o.N < 1 ? 1 : o.N;
        if (o.N == 0) {
            int fits = 0;
            for (int i = first; i < argc; i++)
                fits |= (o.kind ? o.kind : kind_of(argv[i])) != K_ANM;
            if (fits) {
                rc = cli_usage_error(&c, "-N 0: a fitted surface needs degree >= 1");
                goto done;
            }
        }
    }
    if ((rc = cli_check_output(&c, c.output)))
        goto done;
    if (o.report && (rc = cli_check_output(&c, o.report)))
        goto done;
    if (o.mesh_out && (rc = cli_check_output(&c, o.mesh_out)))
        goto done;
    helper = cli_find_mesh_helper();

    for (int i = first; i < argc; i++) {
        const char *file = argv[i];
        int k = o.kind ? o.kind : kind_of(file);
        int r;
        if ((r = cli_check_input(&c, file))) {
            rc = r;
            continue;
        }
        switch (k) {
        case K_ANM: r = do_anm(&c, &o, file, &out); break;
        case K_MESH: r = do_mesh(&c, &o, file, helper, &out); break;
        case K_VOX: r = do_vox(&c, &o, file, &out); break;
        default: r = do_points(&c, &o, file, &out); break;
        }
        if (r)
            rc = r; /* keep going: report every bad input, write nothing */
    }
    if (rc)
        goto done;

    {
        size_t len = 1;
        for (int i = first; i < argc; i++)
            len += strlen(argv[i]) + 1;
        char *inputs = malloc(len), *p;
        if (!inputs) {
            rc = cli_error(&c, NULL, "out of memory");
            goto done;
        }
        p = inputs;
        *p = 0;
        for (int i = first; i < argc; i++) {
            if (i > first)
                *p++ = '\n';
            p = stpcpy(p, argv[i]);
        }
        sh_provenance prov = {.command_line = c.command_line, .inputs = inputs,
                              .history = NULL};
        sh_status_clear(&st);
        if (sh_fit_write_h5(c.output, out.s, out.d, out.n, &prov, &st) != SH_OK)
            rc = cli_status(&c, c.output, &st);
        free(inputs);
        if (rc)
            goto done;
    }
    if (o.mesh_out && (rc = write_meshes(&c, o.mesh_out, &out)))
        goto done;
    if (o.report) {
        cli_out ro;
        int json = o.report_fmt ? !strcmp(o.report_fmt, "json")
                                : cli_has_suffix(o.report, ".json");
        if ((rc = cli_out_open(&c, o.report, &ro)))
            goto done;
        if (json)
            report_json(ro.fp, &out);
        else
            report_tsv(ro.fp, &out);
        if ((rc = cli_out_close(&c, &ro, 1)))
            goto done;
    }
    if (!c.quiet && !(o.report && !strcmp(o.report, "-"))) {
        for (int i = 0; i < out.n; i++) {
            const sh_shape *s = out.s[i];
            const sh_fit_diag *d = &out.d[i];
            if (!strcmp(d->input_kind, "anm"))
                printf("%s: degree %d (anm degree %d of %d), volume %.7g, "
                       "ESD %.7g (%s)\n", s->name, s->N, d->rays, d->nsamples,
                       s->mass.volume, s->mass.esd, s->length_unit);
            else
                printf("%s: degree %d (%s, %s), RMS %.3g%% max %.3g%% of r_eq "
                       "%.5g, volume %.7g (error %+.3g%%), non-star %.2f%%\n",
                       s->name, s->N, d->input_kind, d->method,
                       100 * d->rms_rel, 100 * d->max_rel, d->r_eq,
                       s->mass.volume, 100 * d->volume_error, 100 * d->nonstar);
        }
        if (fflush(stdout) != 0 || ferror(stdout))
            rc = cli_error(&c, "-", "write error");
    }
    cli_verbose(&c, 1, "%s: %d shape%s written", c.output, out.n,
                out.n == 1 ? "" : "s");

done:
    for (int i = 0; i < out.n; i++)
        sh_shape_free(out.s[i]);
    free(out.s);
    free(out.d);
    free(out.input);
    free(helper);
    cli_free(&c);
    return rc;
}
