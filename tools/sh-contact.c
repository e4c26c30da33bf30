/* sh-contact -- closest points on SH-body surfaces (issue 4, part A).
 *
 *   sh-contact [options] SHAPE.h5 [POINTS]    point -> surface queries
 *   sh-contact --bench-5.1 [options] SHAPE.h5 the paper's Sec. 5.1 experiment
 *
 * main() dispatches on the mode and on the number/kind of the operands, so
 * that pair and scene modes (part B) can be added as further branches. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cli.h"
#include "shdda/contact.h"

typedef struct contact_opts {
    int method;
    double tol;
    int tol_set;
    int max_iter;
    int global;
    int no_basin;       /* --no-basin-check */
    int shape;          /* --shape I */
    int bench51;        /* --bench-5.1 */
    long npoints;       /* --points N (bench) */
    const char *hist;   /* --hist FILE (bench) */
} contact_opts;

enum { OPT_METHOD = CLI_OPT_TOOL, OPT_TOL, OPT_MAXIT, OPT_GLOBAL, OPT_NOBASIN, OPT_SHAPE,
       OPT_BENCH51, OPT_POINTS, OPT_HIST };

static const char usage[] =
"Usage: sh-contact [OPTIONS] SHAPE.h5 [POINTS|-]\n"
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
"                      non-global basin instead of 0.05 %)\n"
"      --shape I       which shape of the file (default 0)\n"
"      --bench-5.1     run the paper's Sec. 5.1 experiment\n"
"      --points N      bench: points per sphere (default 1000)\n"
"      --hist FILE     bench: write the iteration histograms (TSV)\n";

static const struct option contact_long[] = {
    {"method", required_argument, NULL, OPT_METHOD},
    {"tol", required_argument, NULL, OPT_TOL},
    {"max-iter", required_argument, NULL, OPT_MAXIT},
    {"global", no_argument, NULL, OPT_GLOBAL},
    {"no-basin-check", no_argument, NULL, OPT_NOBASIN},
    {"shape", required_argument, NULL, OPT_SHAPE},
    {"bench-5.1", no_argument, NULL, OPT_BENCH51},
    {"points", required_argument, NULL, OPT_POINTS},
    {"hist", required_argument, NULL, OPT_HIST},
    {NULL, 0, NULL, 0},
};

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

int main(int argc, char **argv)
{
    contact_opts o = {.method = SH_PROJ_NEWTON};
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
    else if (nops <= 2)  /* one shape file (+ points): point mode */
        rc = point_mode(&c, &o, argv[first], nops == 2 ? argv[first + 1] : NULL);
    else   /* pair and scene modes: issue 4 part B */
        rc = cli_usage_error(&c, "too many operands");
    cli_free(&c);
    return rc;
}
