/* sh-contact -- closest points on SH-body surfaces and contacts between
 * SH-bodies (issue 4).
 *
 *   sh-contact [options] SHAPE.h5 [POINTS]    point -> surface queries
 *   sh-contact [options] A.h5 B.h5 --pose-b P  contacts of two posed grains
 *   sh-contact [options] SCENE.h5             contacts of a scene
 *   sh-contact --bench-5.1 [options] SHAPE.h5 the paper's Sec. 5.1 experiment
 *
 * main() dispatches on the number and the kind of the operands (an HDF5
 * second operand: pair mode; a scene file: scene mode). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cli.h"
#include "shdda/contact.h"
#include "shdda/scene.h"
#include "shdda/traj.h"

typedef struct contact_opts {
    int method;
    double tol;
    int tol_set;
    int max_iter;
    int global;
    int no_basin;       /* --no-basin-check */
    int no_patch;       /* --no-start-patch */
    int shape;          /* --shape I */
    int bench51;        /* --bench-5.1 */
    long npoints;       /* --points N (bench) */
    const char *hist;   /* --hist FILE (bench) */
    /* pair and scene modes */
    int shape_b;        /* --shape-b J (-1: as --shape) */
    sh_pose pose[2];    /* --pose-a, --pose-b */
    int pose_set[2];
    double d_contact;   /* --d-contact (NAN: default) */
    double max_pen;     /* --max-pen (NAN: default) */
    int one_sided;      /* --one-sided */
    int no_walls;       /* --no-walls */
    long frame;         /* --frame K (trajectory; -1: the last) */
} contact_opts;

enum { OPT_METHOD = CLI_OPT_TOOL, OPT_TOL, OPT_MAXIT, OPT_GLOBAL, OPT_NOBASIN, OPT_NOPATCH, OPT_SHAPE,
       OPT_BENCH51, OPT_POINTS, OPT_HIST, OPT_SHAPEB, OPT_POSEA, OPT_POSEB, OPT_DCONTACT,
       OPT_MAXPEN, OPT_ONESIDED, OPT_NOWALLS, OPT_FRAME };

static const char usage[] =
"Usage: sh-contact [OPTIONS] SHAPE.h5 [POINTS|-]\n"
"       sh-contact [OPTIONS] A.h5 B.h5 [--pose-a P] --pose-b P\n"
"       sh-contact [OPTIONS] SCENE.h5\n"
"       sh-contact [OPTIONS] [--frame K] TRAJ.h5\n"
"       sh-contact --bench-5.1 [--points N] [--hist FILE] [-o REPORT] SHAPE.h5\n";

static const char help[] =
"Closest points on an SH-body surface (Fan et al. 2019, Sec. 4.1).\n"
"\n"
"Point mode reads points 'x y z' (one per line, '#' comments and blank lines\n"
"skipped; POINTS '-' or absent = stdin) in the BODY FRAME of the shape (the\n"
"frame of its coefficients, before any pose) and writes a TSV line per point:\n"
"  foot_x foot_y foot_z  dist  theta phi chart  iter converged\n"
"after a header line starting with '#'.  dist is signed (< 0 inside);\n"
"(theta, phi) are the foot's parameters in chart 0 or 1 (shdda/shape.h).\n"
"\n"
"Pair mode (the second operand is a shape file: A.h5 B.h5) places shape\n"
"--shape of A.h5 at --pose-a (default: origin, identity, scale 1) and shape\n"
"--shape-b of B.h5 at --pose-b, and lists every contact of the two: each\n"
"local minimum of their distance with gap < --d-contact, and each\n"
"penetration down to --max-pen (Sec. 4.2; docs/CONTACT-PAIRS.md).  Scene\n"
"mode (one operand, a scene file) lists every body-body and body-wall\n"
"contact of the scene at its poses; a trajectory file (sh-dda's output)\n"
"gives its embedded scene at the poses of frame --frame (default: the last;\n"
"prescribed walls moved to the frame's time).  All write a TSV line per\n"
"contact:\n"
"  body_a body_b  a_x a_y a_z  b_x b_y b_z  n_x n_y n_z  gap\n"
"  theta_a phi_a chart_a  theta_b phi_b chart_b  feature iter converged grad\n"
"world frame (pair mode: the shapes' length unit x scale; scene: m); a on\n"
"body_a, b on body_b or the wall (body_b < 0: wall -1 - body_b), n the unit\n"
"normal from B into A, gap < 0 an overlap; grad the certificate (0 at an\n"
"exact contact); feature: walls 0 face, 1+k edge, -1-k vertex; two bodies\n"
"1 for a deep overlap's point on B's medial axis (one line per foot on B).\n"
"Ordered by body_a, body_b (walls last), gap.\n"
"A pose P is 'x,y,z[,qw,qx,qy,qz[,scale]]' (commas or spaces; the\n"
"quaternion body -> world, normalised if within 1e-6 of unit length); the\n"
"body's centroid goes to (x, y, z).\n"
"\n"
"--bench-5.1 reproduces the paper's Sec. 5.1 test on the first shape (or\n"
"--shape I): the grain scaled to the unit sphere about its centroid, N random\n"
"points on its internal sphere and N on its external sphere, the first- and\n"
"second-order geometric iterations (50 iterations, dtheta, dphi <= 1e-5 rad)\n"
"and the default Newton method; writes a text report (-o, default stdout) and\n"
"with --hist FILE the iteration histograms as TSV.\n"
"\n"
"Options:\n"
"      --method M      newton (default), first (paper Eq. 43-45),\n"
"                      huwallner (paper Eq. 46-50)\n"
"      --tol T         newton: tangential residual / size (default 1e-12);\n"
"                      paper methods: increment in rad (default 1e-5)\n"
"      --max-iter K    iteration cap (default 30 newton, 50 paper methods)\n"
"      --global        certified global closest point (branch and bound,\n"
"                      docs/CONTACT.md; slow: milliseconds per point)\n"
"      --no-basin-check  newton: skip the basin check after the local run\n"
"                      (2x faster; 0.5-1.5 % of queries then end in a\n"
"                      non-global basin, none of 900,000 with the check)\n"
"      --no-start-patch  newton: every step on the exact surface (default:\n"
"                      the first steps on a vertex's Taylor patch; the same\n"
"                      answers, ~25 % fewer surface evaluations)\n"
"      --shape I       which shape of the file (default 0)\n"
"      --bench-5.1     run the paper's Sec. 5.1 experiment\n"
"      --points N      bench: points per sphere (default 1000)\n"
"      --hist FILE     bench: write the iteration histograms (TSV)\n"
"Pair and scene modes:\n"
"      --pose-a P, --pose-b P  poses of A and B (pair mode)\n"
"      --shape-b J     which shape of B.h5 (default: --shape)\n"
"      --d-contact D   report gaps below D (world length; default: the\n"
"                      scene's run d_contact, else 1 % of the smaller\n"
"                      body size scale x r_max)\n"
"      --max-pen P     deepest penetration searched (default 5 % of the\n"
"                      pair's size)\n"
"      --one-sided     seed from A's vertices only (about 2x faster; misses\n"
"                      minima that share one point of A: 0.7 % against\n"
"                      0.1-0.2 % in the brute-force check, docs/BENCHMARKS.md)\n"
"      --no-walls      scene mode: body-body contacts only\n"
"      --frame K       trajectory: frame K (0-based; default the last)\n";

static const struct option contact_long[] = {
    {"method", required_argument, NULL, OPT_METHOD},
    {"tol", required_argument, NULL, OPT_TOL},
    {"max-iter", required_argument, NULL, OPT_MAXIT},
    {"global", no_argument, NULL, OPT_GLOBAL},
    {"no-basin-check", no_argument, NULL, OPT_NOBASIN},
    {"no-start-patch", no_argument, NULL, OPT_NOPATCH},
    {"shape", required_argument, NULL, OPT_SHAPE},
    {"bench-5.1", no_argument, NULL, OPT_BENCH51},
    {"points", required_argument, NULL, OPT_POINTS},
    {"hist", required_argument, NULL, OPT_HIST},
    {"shape-b", required_argument, NULL, OPT_SHAPEB},
    {"pose-a", required_argument, NULL, OPT_POSEA},
    {"pose-b", required_argument, NULL, OPT_POSEB},
    {"d-contact", required_argument, NULL, OPT_DCONTACT},
    {"max-pen", required_argument, NULL, OPT_MAXPEN},
    {"one-sided", no_argument, NULL, OPT_ONESIDED},
    {"no-walls", no_argument, NULL, OPT_NOWALLS},
    {"frame", required_argument, NULL, OPT_FRAME},
    {NULL, 0, NULL, 0},
};

/* 'x,y,z[,qw,qx,qy,qz[,scale]]' (commas and/or blanks) */
static int parse_pose(cli_common *c, const char *opt, const char *arg, sh_pose *p)
{
    double v[8];
    int n = 0;
    const char *q = arg;
    while (*q) {
        while (*q == ' ' || *q == ',' || *q == '\t')
            q++;
        if (!*q)
            break;
        char *e;
        double x = strtod(q, &e);
        if (e == q || n == 8 || !isfinite(x))
            return cli_usage_error(c, "%s: expected x,y,z[,qw,qx,qy,qz[,scale]] (%s)", opt, arg);
        v[n++] = x;
        q = e;
    }
    if (n != 3 && n != 7 && n != 8)
        return cli_usage_error(c, "%s: expected 3, 7 or 8 numbers, got %d (%s)", opt, n, arg);
    sh_pose_identity(p);
    memcpy(p->pos, v, 3 * sizeof(double));
    if (n >= 7) {
        double qn = sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]);
        if (!(fabs(qn - 1) <= 1e-6))
            return cli_usage_error(c, "%s: quaternion is not of unit length (|q| = %.9g)", opt, qn);
        for (int k = 0; k < 4; k++)
            p->q[k] = v[3 + k] / qn;
    }
    if (n == 8) {
        if (!(v[7] > 0))
            return cli_usage_error(c, "%s: scale must be > 0 (%g)", opt, v[7]);
        p->scale = v[7];
    }
    return 0;
}

static int handle(cli_common *c, int id, const char *arg, void *ctx)
{
    contact_opts *o = ctx;
    long v;
    int rc;
    switch (id) {
    case OPT_METHOD:
        if (!strcmp(arg, "newton"))
            o->method = SH_PROJ_NEWTON;
        else if (!strcmp(arg, "first"))
            o->method = SH_PROJ_FIRST;
        else if (!strcmp(arg, "huwallner"))
            o->method = SH_PROJ_HUWALLNER;
        else
            return cli_usage_error(c, "--method: unknown method (%s)", arg);
        return 0;
    case OPT_TOL:
        if ((rc = cli_parse_double(c, "--tol", arg, 1e-16, 1.0, &o->tol)))
            return rc;
        o->tol_set = 1;
        return 0;
    case OPT_MAXIT:
        if ((rc = cli_parse_long(c, "--max-iter", arg, 1, 100000, &v)))
            return rc;
        o->max_iter = (int)v;
        return 0;
    case OPT_GLOBAL:
        o->global = 1;
        return 0;
    case OPT_NOBASIN:
        o->no_basin = 1;
        return 0;
    case OPT_NOPATCH:
        o->no_patch = 1;
        return 0;
    case OPT_SHAPE:
        if ((rc = cli_parse_long(c, "--shape", arg, 0, 1000000, &v)))
            return rc;
        o->shape = (int)v;
        return 0;
    case OPT_BENCH51:
        o->bench51 = 1;
        return 0;
    case OPT_POINTS:
        if ((rc = cli_parse_long(c, "--points", arg, 1, 10000000, &v)))
            return rc;
        o->npoints = v;
        return 0;
    case OPT_HIST:
        o->hist = arg;
        return 0;
    case OPT_SHAPEB:
        if ((rc = cli_parse_long(c, "--shape-b", arg, 0, 1000000, &v)))
            return rc;
        o->shape_b = (int)v;
        return 0;
    case OPT_POSEA:
    case OPT_POSEB: {
        int k = id == OPT_POSEB;
        if ((rc = parse_pose(c, k ? "--pose-b" : "--pose-a", arg, &o->pose[k])))
            return rc;
        o->pose_set[k] = 1;
        return 0;
    }
    case OPT_DCONTACT:
        return cli_parse_double(c, "--d-contact", arg, 1e-300, 1e300, &o->d_contact);
    case OPT_MAXPEN:
        return cli_parse_double(c, "--max-pen", arg, 0, 1e300, &o->max_pen);
    case OPT_ONESIDED:
        o->one_sided = 1;
        return 0;
    case OPT_NOWALLS:
        o->no_walls = 1;
        return 0;
    case OPT_FRAME:
        return cli_parse_long(c, "--frame", arg, 0, 1L << 40, &o->frame);
    }
    return cli_usage_error(c, "unknown option");
}

static void make_opts(const contact_opts *co, sh_proj_opts *o)
{
    if (co->method == SH_PROJ_NEWTON)
        sh_proj_opts_default(o);
    else {
        sh_proj_opts_paper(o, co->method);
        o->start = SH_PROJ_START_INDEX;   /* same vertex, found faster */
    }
    if (co->tol_set)
        o->tol = co->tol;
    if (co->max_iter > 0)
        o->max_iter = co->max_iter;
    o->global = co->global;
    if (co->no_basin)
        o->basin_check = 0;
    if (co->no_patch)
        o->start_patch = 0;
}

/* Load shape `index` of an shdda HDF5 file; caller frees with
 * sh_h5_free_shapes(*all, *n). */
static int load_shape(const cli_common *c, const char *file, int index,
                      sh_shape ***all, int *n, sh_shape **s)
{
    sh_status st;
    char kind[64];
    int rc;
    if ((rc = cli_check_input(c, file)))
        return rc;
    sh_status_clear(&st);
    if (sh_h5_file_kind(file, kind, sizeof kind, &st) != SH_OK)
        return cli_status(c, file, &st);
    if (strcmp(kind, "shape") != 0)
        return cli_error(c, file, "kind %s is not supported yet (need a shape file)", kind);
    if (sh_h5_read_shapes(file, all, n, &st) != SH_OK)
        return cli_status(c, file, &st);
    if (index >= *n) {
        sh_h5_free_shapes(*all, *n);
        *all = NULL;
        return cli_error(c, file, "--shape %d: the file holds %d shape%s", index, *n,
                         *n == 1 ? "" : "s");
    }
    *s = (*all)[index];
    return 0;
}

/* ---- point mode ------------------------------------------------------------*/
static int read_points(const cli_common *c, const char *name, FILE *in,
                       double **pts, size_t *n)
{
    char *line = NULL;
    size_t cap = 0, np = 0, pcap = 1024;
    long lineno = 0;
    double *p = malloc(3 * pcap * sizeof(double));
    int rc = 0;
    while (getline(&line, &cap, in) >= 0) {
        lineno++;
        char *q = line;
        while (*q == ' ' || *q == '\t' || *q == '\r' || *q == '\n')
            q++;
        if (!*q || *q == '#')
            continue;
        double v[3];
        for (int k = 0; k < 3; k++) {
            char *e;
            v[k] = strtod(q, &e);
            if (e == q) {
                rc = cli_error(c, name, "line %ld: expected 3 numbers 'x y z' (%.40s)",
                               lineno, line);
                goto done;
            }
            q = e;
        }
        while (*q == ' ' || *q == '\t' || *q == '\r' || *q == '\n')
            q++;
        if (*q && *q != '#') {
            rc = cli_error(c, name, "line %ld: trailing text after 'x y z' (%.40s)", lineno, q);
            goto done;
        }
        if (!isfinite(v[0]) || !isfinite(v[1]) || !isfinite(v[2])) {
            rc = cli_error(c, name, "line %ld: point is not finite (%g %g %g)", lineno,
                           v[0], v[1], v[2]);
            goto done;
        }
        if (np == pcap) {
            pcap *= 2;
            double *t = realloc(p, 3 * pcap * sizeof(double));
            if (!t) {
                rc = cli_error(c, name, "out of memory at line %ld", lineno);
                goto done;
            }
            p = t;
        }
        memcpy(p + 3 * np++, v, sizeof v);
    }
    if (ferror(in))
        rc = cli_error(c, name, "read error at line %ld", lineno);
done:
    free(line);
    if (rc) {
        free(p);
        p = NULL;
        np = 0;
    }
    *pts = p;
    *n = np;
    return rc;
}

static int point_mode(const cli_common *c, const contact_opts *co, const char *file,
                      const char *pfile)
{
    sh_shape **all = NULL, *s = NULL;
    int nsh = 0, rc;
    double *pts = NULL;
    size_t n = 0;
    sh_proj_result *res = NULL;
    sh_proj_index *ix = NULL;
    sh_status st;
    cli_out out = {0};
    if ((rc = load_shape(c, file, co->shape, &all, &nsh, &s)))
        return rc;
    const char *pname = pfile && strcmp(pfile, "-") ? pfile : "stdin";
    FILE *in = stdin;
    if (pfile && strcmp(pfile, "-")) {
        if ((rc = cli_check_input(c, pfile)))
            goto done;
        if (!(in = fopen(pfile, "r"))) {
            rc = cli_error(c, pfile, "cannot open (%m)");
            goto done;
        }
    }
    rc = read_points(c, pname, in, &pts, &n);
    if (in != stdin)
        fclose(in);
    if (rc)
        goto done;
    sh_status_clear(&st);
    if (!(ix = sh_proj_index_alloc(s, &st))) {
        rc = cli_status(c, file, &st);
        goto done;
    }
    sh_proj_opts o;
    make_opts(co, &o);
    res = malloc((n ? n : 1) * sizeof *res);
    if (sh_project_points(s, ix, n, pts, &o, res, c->threads, &st) != SH_OK) {
        rc = cli_status(c, pname, &st);
        goto done;
    }
    if ((rc = cli_out_open(c, c->output, &out)))
        goto done;
    fprintf(out.fp, "# sh-contact %s shape %d (%s), method %s, tol %g%s; body frame, %s\n"
                    "# foot_x\tfoot_y\tfoot_z\tdist\ttheta\tphi\tchart\titer\tconverged\n",
            file, co->shape, s->name,
            o.method == SH_PROJ_NEWTON ? "newton" : o.method == SH_PROJ_FIRST ? "first" : "huwallner",
            o.tol, o.global ? ", global" : "", s->length_unit);
    size_t nconv = 0;
    for (size_t i = 0; i < n; i++) {
        const sh_proj_result *r = res + i;
        fprintf(out.fp, "%.17g\t%.17g\t%.17g\t%.17g\t%.17g\t%.17g\t%d\t%d\t%d\n", r->foot[0],
                r->foot[1], r->foot[2], r->dist, r->theta, r->phi, r->chart, r->iter,
                r->converged);
        nconv += r->converged;
    }
    if (nconv < n)
        cli_warn(c, pname, "%zu of %zu points did not converge", n - nconv, n);
    rc = cli_out_close(c, &out, 1);
done:
    if (rc && out.fp)
        cli_out_close(c, &out, 0);
    free(res);
    free(pts);
    sh_proj_index_free(ix);
    sh_h5_free_shapes(all, nsh);
    return rc;
}

/* ---- Sec. 5.1 ----------------------------------------------------------------*/
static unsigned long long rng_state;
static double u01(void)
{
    unsigned long long z = (rng_state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    z ^= z >> 31;
    return (z >> 11) * (1.0 / 9007199254740992.0);
}

typedef struct run51 {
    int *it;
    double *d;
    int nconv;
} run51;

static void summary(FILE *f, const char *name, const int *it, int n, int lo, int hi,
                    int nconv, double paper_frac, int plo, int phi_, const char *paper)
{
    long sum = 0;
    int mn = 1 << 30, mx = 0, in = 0;
    for (int i = 0; i < n; i++) {
        sum += it[i];
        mn = it[i] < mn ? it[i] : mn;
        mx = it[i] > mx ? it[i] : mx;
        in += it[i] >= lo && it[i] <= hi;
    }
    (void)plo;
    (void)phi_;
    fprintf(f, "| %s | %.1f | %d | %d | %.1f %% in %d-%d | %d/%d | ", name, (double)sum / n, mn,
            mx, 100.0 * in / n, lo, hi, nconv, n);
    if (paper_frac > 0)
        fprintf(f, "%s, %.1f %% in %d-%d |\n", paper, paper_frac, lo, hi);
    else
        fprintf(f, "- |\n");
}

static int bench51(const cli_common *c, const contact_opts *co, const char *file)
{
    sh_shape **all = NULL, *s0 = NULL;
    int nsh = 0, rc;
    if ((rc = load_shape(c, file, co->shape, &all, &nsh, &s0)))
        return rc;
    sh_status st;
    sh_status_clear(&st);
    /* scale to the unit sphere about the centroid (paper: farthest of the
     * 65 x 65 vertices at distance 1) */
    sh_shape *s = sh_shape_copy(s0);
    sh_eval_ws *ev = sh_eval_ws_alloc(s0->N);
    double *v = malloc(3 * SH_PROJ_GRID * SH_PROJ_GRID * sizeof(double));
    sh_shape_grid(s0, SH_PROJ_GRID, SH_PROJ_GRID, v, ev);
    const double *cen = s0->mass.centroid;
    double dmax = 0, dmin = INFINITY;
    for (int k = 0; k < SH_PROJ_GRID * SH_PROJ_GRID; k++) {
        double d = hypot(hypot(v[3 * k] - cen[0], v[3 * k + 1] - cen[1]), v[3 * k + 2] - cen[2]);
        dmax = fmax(dmax, d);
        dmin = fmin(dmin, d);
    }
    for (int comp = 0; comp < 3; comp++) {
        for (int k = 0; k < s->nc; k++)
            s->coef[comp * s->nc + k] /= dmax;
        s->coef[comp * s->nc] -= cen[comp] / dmax * sqrt(4 * M_PI);  /* Y_0^0 = 1/sqrt(4 pi) */
    }
    if (sh_shape_prepare(s, &st) != SH_OK) {
        rc = cli_status(c, file, &st);
        goto done0;
    }
    sh_proj_index *ix = sh_proj_index_alloc(s, &st);
    if (!ix) {
        rc = cli_status(c, file, &st);
        goto done0;
    }
    const double rin = dmin / dmax;
    const int n = (int)(co->npoints > 0 ? co->npoints : 1000), n2 = 2 * n;
    rng_state = c->seed_set ? c->seed : 20190501ULL;
    double *p = malloc(3 * (size_t)n2 * sizeof(double));
    for (int i = 0; i < n2; i++) {
        double z = 2 * u01() - 1, a = 2 * M_PI * u01(), r = sqrt(fmax(0, 1 - z * z));
        double rad = i < n ? rin : 1.0;
        p[3 * i] = rad * r * cos(a);
        p[3 * i + 1] = rad * r * sin(a);
        p[3 * i + 2] = rad * z;
    }
    sh_proj_opts o[4];
    sh_proj_opts_paper(&o[0], SH_PROJ_FIRST);
    sh_proj_opts_paper(&o[1], SH_PROJ_HUWALLNER);
    sh_proj_opts_default(&o[2]);
    o[3] = o[2];
    o[3].global = 1;
    const char *names[4] = {"first order (Eq. 43-45)", "second order, Hu-Wallner (Eq. 46-50)",
                            "default Newton (tol 1e-12)", "Newton --global (certified)"};
    run51 R[4];
    sh_proj_result *res = malloc(n2 * sizeof *res);
    for (int m = 0; m < 4; m++) {
        R[m].it = malloc(n2 * sizeof(int));
        R[m].d = malloc(n2 * sizeof(double));
        R[m].nconv = 0;
        if (co->max_iter > 0 && m < 2)
            o[m].max_iter = co->max_iter;
        sh_project_points(s, ix, n2, p, &o[m], res, c->threads, NULL);
        for (int i = 0; i < n2; i++) {
            R[m].it[i] = res[i].iter;
            R[m].d[i] = res[i].dist;
            R[m].nconv += res[i].converged;
        }
    }
    cli_out out;
    if ((rc = cli_out_open(c, c->output, &out)))
        goto done1;
    FILE *f = out.fp;
    fprintf(f, "# Paper Sec. 5.1 reproduction: closest point from a point to an SH-surface\n\n"
               "grain: %s shape %d (%s), degree %d; scaled to the unit sphere about its centroid\n"
               "(farthest 65x65 vertex at 1), internal sphere radius d_min/d_max = %.4f\n"
               "points: %d on the internal and %d on the external sphere (seed %llu)\n"
               "paper settings for the geometric iterations: at most 50 iterations, stop at\n"
               "|dtheta|, |dphi| <= 1e-5 rad, start at the nearest 65x65 vertex, reflection\n"
               "rule Eq. 51-52, analytic derivatives (the paper: finite-difference normal Eq. 54)\n\n",
            file, co->shape, s0->name, s->N, rin, n, n, c->seed_set ? c->seed : 20190501ULL);
    fprintf(f, "| method | mean it | min | max | histogram mass | converged | paper (mean/min/max) |\n"
               "|---|---|---|---|---|---|---|\n");
    summary(f, names[0], R[0].it, n2, 13, 25, R[0].nconv, 87.3, 13, 25, "21/11/45");
    summary(f, names[1], R[1].it, n2, 5, 15, R[1].nconv, 86.5, 5, 15, "10/3/44");
    summary(f, names[2], R[2].it, n2, 1, 5, R[2].nconv, 0, 1, 5, "-");
    summary(f, names[3], R[3].it, n2, 1, 15, R[3].nconv, 0, 1, 15, "-");
    /* differences */
    double d01 = 0, d0g = 0, d1g = 0, d2g = 0;
    int w01 = 0, far1 = 0, far2 = 0;
    for (int i = 0; i < n2; i++) {
        double a = fabs(R[0].d[i] - R[1].d[i]);
        if (a > d01) {
            d01 = a;
            w01 = i;
        }
        d0g = fmax(d0g, fabs(R[0].d[i] - R[3].d[i]));
        d1g = fmax(d1g, fabs(R[1].d[i] - R[3].d[i]));
        d2g = fmax(d2g, fabs(R[2].d[i] - R[3].d[i]));
        far1 += fabs(R[1].d[i] - R[3].d[i]) > 1e-6;
        far2 += fabs(R[2].d[i] - R[3].d[i]) > 1e-6;
    }
    fprintf(f, "\nlargest |d_first - d_second| = %.4g (point %d, %s sphere); paper: about 0.0020\n",
            d01, w01, w01 < n ? "internal" : "external");
    fprintf(f, "largest |d - d_global|: first %.3g, second %.3g, Newton %.3g\n", d0g, d1g, d2g);
    fprintf(f, "points with |d - d_global| > 1e-6: second order %d, Newton %d (of %d)\n", far1,
            far2, n2);
    /* inside/outside split */
    for (int half = 0; half < 2; half++) {
        fprintf(f, "\n%s sphere:", half ? "external" : "internal");
        for (int m = 0; m < 3; m++) {
            long sum = 0;
            for (int i = half * n; i < (half + 1) * n; i++)
                sum += R[m].it[i];
            fprintf(f, " %s mean %.1f;", m == 0 ? "first" : m == 1 ? "second" : "newton",
                    (double)sum / n);
        }
    }
    fprintf(f, "\n");
    rc = cli_out_close(c, &out, 1);
    if (!rc && co->hist) {
        cli_out h;
        if ((rc = cli_out_open(c, co->hist, &h)))
            goto done1;
        fprintf(h.fp, "# iterations\tfirst\tsecond\tnewton\n");
        for (int k = 0; k <= 50; k++) {
            int cnt[3] = {0, 0, 0};
            for (int m = 0; m < 3; m++)
                for (int i = 0; i < n2; i++)
                    cnt[m] += R[m].it[i] == k;
            fprintf(h.fp, "%d\t%d\t%d\t%d\n", k, cnt[0], cnt[1], cnt[2]);
        }
        rc = cli_out_close(c, &h, 1);
    }
done1:
    for (int m = 0; m < 4; m++) {
        free(R[m].it);
        free(R[m].d);
    }
    free(res);
    free(p);
    sh_proj_index_free(ix);
done0:
    free(v);
    sh_eval_ws_free(ev);
    sh_shape_free(s);
    sh_h5_free_shapes(all, nsh);
    return rc;
}

/* ---- pair and scene modes -----------------------------------------------*/
/* List the contacts of sc (one library call) to -o or stdout. */
static int list_contacts(const cli_common *c, const contact_opts *co, const sh_scene *sc,
                         const char *what, const char *unit)
{
    sh_scene_contacts_opts o;
    sh_scene_contacts_opts_default(&o);
    o.d_contact = co->d_contact;
    o.max_pen = co->max_pen;
    o.one_sided = co->one_sided;
    o.walls = !co->no_walls;
    o.nthreads = c->threads;
    sh_scene_contact *res = NULL;
    size_t n = 0;
    double d = NAN;
    sh_status st;
    sh_status_clear(&st);
    if (sh_scene_contacts(sc, &o, &res, &n, &d, &st) != SH_OK)
        return cli_status(c, what, &st);
    cli_out out = {0};
    int rc = cli_out_open(c, c->output, &out);
    if (rc) {
        free(res);
        return rc;
    }
    size_t nconv = 0;
    fprintf(out.fp,
            "# sh-contact %s: %zu contact%s, %d bodies, %d walls, d_contact %.6g %s, %s\n"
            "# world frame (%s); body_b < 0: wall -1 - body_b; n from B into A; gap < 0: overlap\n"
            "# body_a\tbody_b\ta_x\ta_y\ta_z\tb_x\tb_y\tb_z\tn_x\tn_y\tn_z\tgap\t"
            "theta_a\tphi_a\tchart_a\ttheta_b\tphi_b\tchart_b\tfeature\titer\tconverged\tgrad\n",
            what, n, n == 1 ? "" : "s", sc->n_bodies, o.walls ? sc->n_walls : 0, d, unit,
            o.one_sided ? "seeds from A only" : "seeds from both bodies", unit);
    for (size_t i = 0; i < n; i++) {
        const sh_pair_contact *k = &res[i].c;
        fprintf(out.fp,
                "%d\t%d\t%.17g\t%.17g\t%.17g\t%.17g\t%.17g\t%.17g\t%.17g\t%.17g\t%.17g\t%.17g\t"
                "%.17g\t%.17g\t%d\t%.17g\t%.17g\t%d\t%d\t%d\t%d\t%.3g\n",
                res[i].body_a, res[i].body_b, k->a[0], k->a[1], k->a[2], k->b[0], k->b[1], k->b[2],
                k->n[0], k->n[1], k->n[2], k->gap, k->ta, k->pa, k->chart_a, k->tb, k->pb,
                k->chart_b, k->feature, k->iter, k->converged, k->grad);
        nconv += k->converged;
    }
    if (nconv < n)
        cli_warn(c, what, "%zu of %zu contacts are not certified (converged = 0)", n - nconv, n);
    cli_verbose(c, 1, "%zu contacts, d_contact %g %s\n", n, d, unit);
    free(res);
    return cli_out_close(c, &out, 1);
}

static int pair_mode(const cli_common *c, const contact_opts *co, const char *fa,
                     const char *fb)
{
    sh_shape **all[2] = {NULL, NULL}, *s[2] = {NULL, NULL};
    int nsh[2] = {0, 0}, rc;
    const char *file[2] = {fa, fb};
    int idx[2] = {co->shape, co->shape_b >= 0 ? co->shape_b : co->shape};
    sh_scene *sc = NULL;
    if (!co->pose_set[1]) {
        rc = cli_usage_error(c, "pair mode needs --pose-b (B at A's pose would overlap A)");
        goto done;
    }
    for (int k = 0; k < 2; k++)
        if ((rc = load_shape(c, file[k], idx[k], &all[k], &nsh[k], &s[k])))
            goto done;
    if (strcmp(s[0]->length_unit, s[1]->length_unit))
        cli_warn(c, fb, "length unit '%s' differs from A's '%s' (poses and gaps use A's)",
                 s[1]->length_unit, s[0]->length_unit);
    sh_status st;
    sh_status_clear(&st);
    sc = sh_scene_alloc();
    sh_material mat = {.density = 1.0};
    strcpy(mat.name, "default");
    int si[2], mi;
    rc = !sc ? sh_status_set(&st, SH_ENOMEM, "out of memory")
             : sh_scene_add_material(sc, &mat, &mi, &st);
    for (int k = 0; k < 2 && !rc; k++) {
        if ((rc = sh_scene_add_shape(sc, s[k], &si[k], &st)))
            break;
        sh_body b = {.shape = si[k], .material = mi, .motion = SH_MOTION_FREE,
                     .pose = co->pose[k]};
        rc = sh_scene_add_body(sc, &b, NULL, &st);
    }
    if (rc) {
        rc = cli_status(c, rc == SH_ENOMEM ? "sh-contact" : fb, &st);
        goto done;
    }
    char what[1024];
    snprintf(what, sizeof what, "%s[%d] %s[%d]", fa, idx[0], fb, idx[1]);
    rc = list_contacts(c, co, sc, what, s[0]->length_unit);
done:
    sh_scene_free(sc);
    for (int k = 0; k < 2; k++)
        sh_h5_free_shapes(all[k], nsh[k]);
    return rc;
}

static int scene_mode(const cli_common *c, const contact_opts *co, const char *file)
{
    sh_scene *sc = NULL;
    sh_status st;
    sh_status_clear(&st);
    int rc = cli_check_input(c, file);
    if (rc)
        return rc;
    if (sh_scene_read(file, &sc, &st) != SH_OK)
        return cli_status(c, file, &st);
    rc = list_contacts(c, co, sc, file, "m");
    sh_scene_free(sc);
    return rc;
}

/* A trajectory's embedded scene at the poses of one frame. */
static int traj_mode(const cli_common *c, const contact_opts *co, const char *file)
{
    sh_traj_data *d = NULL;
    sh_scene *sc = NULL;
    sh_status st;
    sh_status_clear(&st);
    int rc = cli_check_input(c, file);
    if (rc)
        return rc;
    if (sh_traj_read(file, &d, &st) != SH_OK)
        return cli_status(c, file, &st);
    if (d->n_frames < 1) {
        rc = cli_error(c, file, "the trajectory has no frames");
        goto done;
    }
    long k = co->frame >= 0 ? co->frame : d->n_frames - 1;
    if (k >= d->n_frames) {
        rc = cli_error(c, file, "--frame %ld: the trajectory has %ld frames", k, d->n_frames);
        goto done;
    }
    if ((rc = cli_traj_scene(c, file, d, &sc)))
        goto done;
    const int nb = d->n_bodies;
    for (int i = 0; i < nb; i++) {
        memcpy(sc->bodies[i].pose.pos, d->pos + 3 * ((size_t)k * nb + i), 3 * sizeof(double));
        memcpy(sc->bodies[i].pose.q, d->quat + 4 * ((size_t)k * nb + i), 4 * sizeof(double));
    }
    const double t = d->time[k];
    for (int w = 0; w < sc->n_walls; w++) {
        sh_scene_wall *wl = &sc->walls[w];
        if (wl->motion != SH_MOTION_PRESCRIBED)
            continue;
        for (int j = 0; j < 3; j++) {
            wl->point[j] += wl->vel[j] * t;
            for (int v = 0; v < wl->nvert; v++)
                wl->vert[3 * v + j] += wl->vel[j] * t;
        }
    }
    char what[4200];
    snprintf(what, sizeof what, "%s frame %ld (step %ld, t = %g s)", file, k, d->step[k], t);
    rc = list_contacts(c, co, sc, what, "m");
done:
    sh_scene_free(sc);
    sh_traj_data_free(d);
    return rc;
}

/* The kind ("shape", "scene", ...) of an existing shdda HDF5 file; "" if
 * the file is not HDF5 (a points file) or cannot be read. */
static void file_kind(const char *path, char *kind, size_t len)
{
    static const unsigned char sig[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};
    unsigned char b[8];
    kind[0] = 0;
    FILE *f = strcmp(path, "-") ? fopen(path, "rb") : NULL;
    if (!f)
        return;
    size_t got = fread(b, 1, 8, f);
    fclose(f);
    if (got != 8 || memcmp(b, sig, 8))
        return;
    sh_status st;
    if (sh_h5_file_kind(path, kind, len, &st) != SH_OK)
        snprintf(kind, len, "?");
}

int main(int argc, char **argv)
{
    contact_opts o = {.method = SH_PROJ_NEWTON, .shape_b = -1, .d_contact = NAN, .max_pen = NAN,
                      .frame = -1};
    sh_pose_identity(&o.pose[0]);
    sh_pose_identity(&o.pose[1]);
    cli_tool tool = {"sh-contact", usage, help, "", contact_long, handle, &o};
    cli_common c;
    int first, rc;
    cli_parse(argc, argv, &tool, &c, &first);
    int nops = argc - first;
    if (nops < 1)
        rc = cli_usage_error(&c, "no shape file");
    else if (o.bench51)
        rc = nops == 1 ? bench51(&c, &o, argv[first])
                       : cli_usage_error(&c, "--bench-5.1 takes one shape file");
    else if (nops <= 2) {
        char k1[64], k2[64] = "";
        file_kind(argv[first], k1, sizeof k1);
        if (nops == 2)
            file_kind(argv[first + 1], k2, sizeof k2);
        if (nops == 1 && !strcmp(k1, "scene"))
            rc = scene_mode(&c, &o, argv[first]);
        else if (nops == 1 && !strcmp(k1, "trajectory"))
            rc = traj_mode(&c, &o, argv[first]);
        else if (nops == 2 && k2[0])   /* an HDF5 second operand: pair mode */
            rc = pair_mode(&c, &o, argv[first], argv[first + 1]);
        else if (o.pose_set[0] || o.pose_set[1])
            rc = cli_usage_error(&c, "--pose-a/--pose-b need two shape files (pair mode)");
        else   /* one shape file (+ points): point mode */
            rc = point_mode(&c, &o, argv[first], nops == 2 ? argv[first + 1] : NULL);
    } else
        rc = cli_usage_error(&c, "too many operands");
    cli_free(&c);
    return rc;
}
