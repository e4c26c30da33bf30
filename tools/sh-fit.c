/* sh-fit -- fit SH-body shapes (paper Eq. 1, 6) and write an shdda HDF5
 * shape file.  This version converts VCCTL anm coefficient files exactly
 * (--from anm); mesh, voxel and point-cloud fitting come later. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cli.h"

enum { OPT_FROM = CLI_OPT_TOOL, OPT_UNIT };

typedef struct fit_opts {
    const char *from;   /* --from KIND, NULL = from the file names */
    int N;              /* -N, -1 = the file's degree */
    const char *unit;   /* --length-unit */
} fit_opts;

static const char usage[] =
"Usage: sh-fit [--from anm] FILE.dat... [-N DEGREE] -o OUT.h5 [options]\n";

static const char help[] =
"Fit SH-body surfaces x(theta,phi) = C Y(theta,phi) (Fan et al. 2019, Eq. 1, 6)\n"
"and write them, with their exact volume, centroid and inertia, to one shdda\n"
"HDF5 shape file (docs/FORMATS.md).  Each input file gives one shape, named\n"
"after the file.  From VCCTL anm files (complex SH coefficients of the radius\n"
"r(theta,phi)) the conversion is exact: a radial expansion of degree N gives\n"
"an x, y, z expansion of degree N+1.\n"
"\n"
"Options:\n"
"  -f, --from KIND         input kind: anm (VCCTL *-anm-*.dat).  Default: anm\n"
"                          for files ending in .dat or .anm.  (mesh, voxels\n"
"                          and points are not supported yet.)\n"
"  -N, --degree DEGREE     truncate the radial expansion to DEGREE (0..99;\n"
"                          the shape then has degree DEGREE+1).  Default: the\n"
"                          file's degree.  A DEGREE above the file's is an\n"
"                          error (exit 1).\n"
"      --length-unit UNIT  length unit recorded in the file (default\n"
"                          \"file units\")\n"
"\n"
"Unless -q, prints one summary line per shape on standard output (name,\n"
"degree, volume, equivalent-sphere diameter) and warns on standard error\n"
"about coefficients violating a_{n,-m} = (-1)^m conj(a_nm).\n";

static const struct option fit_long[] = {
    {"from", required_argument, NULL, OPT_FROM},
    {"degree", required_argument, NULL, 'N'},
    {"length-unit", required_argument, NULL, OPT_UNIT},
    {NULL, 0, NULL, 0},
};

static int handle(cli_common *c, int id, const char *arg, void *ctx)
{
    fit_opts *o = ctx;
    long v;
    int rc;
    switch (id) {
    case 'f':
    case OPT_FROM:
        if (strcmp(arg, "anm") == 0) {
            o->from = arg;
            return 0;
        }
        if (strcmp(arg, "mesh") == 0 || strcmp(arg, "voxels") == 0 ||
            strcmp(arg, "points") == 0)
            return cli_usage_error(c, "--from %s: not supported yet (anm)",
                                   arg);
        return cli_usage_error(c, "--from %s: unknown input kind (anm)", arg);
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
    }
    return cli_usage_error(c, "unknown option");
}

/* Input file names, one per line (the file's "inputs" provenance). */
static char *join_inputs(int n, char **files)
{
    size_t len = 1;
    char *buf, *p;
    for (int i = 0; i < n; i++)
        len += strlen(files[i]) + 1;
    if (!(buf = malloc(len)))
        return NULL;
    p = buf;
    *p = '\0';
    for (int i = 0; i < n; i++) {
        if (i)
            *p++ = '\n';
        p = stpcpy(p, files[i]);
    }
    return buf;
}

/* Give shape i a name not used by shapes 0..i-1 (stem, stem-2, ...). */
static void unique_name(const cli_common *c, sh_shape **shapes, int i,
                        const char *stem, const char *file)
{
    char name[sizeof shapes[0]->name];
    int k = 1, clash;
    snprintf(name, sizeof name, "%s", stem);
    do {
        clash = 0;
        for (int j = 0; j < i; j++)
            if (strcmp(shapes[j]->name, name) == 0)
                clash = 1;
        if (clash) {
            char suffix[16];
            size_t ls, room;
            snprintf(suffix, sizeof suffix, "-%d", ++k);
            ls = strlen(suffix);
            room = sizeof name - 1 - ls;
            snprintf(name, sizeof name, "%.*s%s", (int)room, stem, suffix);
        }
    } while (clash);
    if (k > 1)
        cli_warn(c, file, "shape name %s already used; naming it %s", stem,
                 name);
    snprintf(shapes[i]->name, sizeof shapes[i]->name, "%s", name);
}

/* Read, convert and prepare one anm file into *out.  Returns exit code. */
static int fit_anm(const cli_common *c, const fit_opts *o, const char *file,
                   sh_shape **out, int *anm_N, int *file_N)
{
    sh_status st;
    sh_anm *a = NULL;
    sh_shape *s = NULL;
    int rc;

    sh_status_clear(&st);
    *out = NULL;
    if ((rc = cli_check_input(c, file)))
        return rc;
    if (sh_anm_read(file, o->N, &a, &st) != SH_OK)
        return cli_status(c, file, &st);
    *anm_N = a->N;
    *file_N = a->file_degree;
    if (a->sym_warnings > 0)
        cli_warn(c, file,
                 "%d coefficient pair%s violate%s a_{n,-m} = (-1)^m "
                 "conj(a_nm) (largest deviation %.3g); the m >= 0 "
                 "coefficients are used",
                 a->sym_warnings, a->sym_warnings == 1 ? "" : "s",
                 a->sym_warnings == 1 ? "s" : "", a->sym_maxdev);
    cli_verbose(c, 1, "%s: anm degree %d (file degree %d) -> shape degree %d",
                file, a->N, a->file_degree, a->N + 1);
    if (sh_anm_to_shape(a, &s, &st) != SH_OK) {
        sh_anm_free(a);
        return cli_status(c, file, &st);
    }
    sh_anm_free(a);
    snprintf(s->length_unit, sizeof s->length_unit, "%s",
             o->unit ? o->unit : "file units");
    if (!s->source && !(s->source = strdup(file))) {
        sh_shape_free(s);
        return cli_error(c, file, "out of memory");
    }
    if (sh_shape_prepare(s, &st) != SH_OK) {
        rc = cli_status(c, file, &st);
        sh_shape_free(s);
        return rc;
    }
    *out = s;
    return CLI_EXIT_OK;
}

int main(int argc, char **argv)
{
    fit_opts o = {NULL, -1, NULL};
    cli_tool tool = {"sh-fit", usage, help, "f:N:", fit_long, handle, &o};
    cli_common c;
    int first, nin, rc = CLI_EXIT_OK;
    sh_shape **shapes = NULL;
    int *anm_N = NULL, *file_N = NULL;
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
    if (!o.from) {
        for (int i = first; i < argc; i++)
            if (!cli_has_suffix(argv[i], ".dat") &&
                !cli_has_suffix(argv[i], ".anm")) {
                rc = cli_usage_error(&c, "%s: cannot tell the input kind "
                                         "from the name; give --from KIND "
                                         "(anm)", argv[i]);
                goto done;
            }
        o.from = "anm";
    }
    if ((rc = cli_check_output(&c, c.output)))
        goto done;

    shapes = calloc((size_t)nin, sizeof *shapes);
    anm_N = calloc((size_t)nin, sizeof *anm_N);
    file_N = calloc((size_t)nin, sizeof *file_N);
    if (!shapes || !anm_N || !file_N) {
        rc = cli_error(&c, NULL, "out of memory");
        goto done;
    }
    for (int i = 0; i < nin; i++) {
        const char *file = argv[first + i];
        char stem[sizeof shapes[0]->name];
        int r = fit_anm(&c, &o, file, &shapes[i], &anm_N[i], &file_N[i]);
        if (r) {
            rc = r;  /* keep going: report every bad input, write nothing */
            continue;
        }
        cli_stem(file, stem, sizeof stem);
        unique_name(&c, shapes, i, stem, file);
    }
    if (rc)
        goto done;

    {
        char *inputs = join_inputs(nin, argv + first);
        sh_provenance prov = {.command_line = c.command_line, .inputs = inputs, .history = NULL};
        if (!inputs) {
            rc = cli_error(&c, NULL, "out of memory");
            goto done;
        }
        sh_status_clear(&st);
        if (sh_h5_write_shapes(c.output, shapes, nin, &prov, &st) != SH_OK)
            rc = cli_status(&c, c.output, &st);
        free(inputs);
        if (rc)
            goto done;
    }
    if (!c.quiet) {
        for (int i = 0; i < nin; i++) {
            const sh_shape *s = shapes[i];
            printf("%s: degree %d (anm degree %d of %d), volume %.7g, "
                   "ESD %.7g (%s)\n",
                   s->name, s->N, anm_N[i], file_N[i], s->mass.volume,
                   s->mass.esd, s->length_unit);
        }
        if (fflush(stdout) != 0 || ferror(stdout))
            rc = cli_error(&c, "-", "write error");
    }
    cli_verbose(&c, 1, "%s: %d shape%s written", c.output, nin,
                nin == 1 ? "" : "s");

done:
    if (shapes)
        for (int i = 0; i < nin; i++)
            sh_shape_free(shapes[i]);
    free(shapes);
    free(anm_N);
    free(file_N);
    cli_free(&c);
    return rc;
}
