/* tools/cli.c -- option parsing and output helpers shared by every sh-* tool
 * (see cli.h). */
#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>
#ifdef _OPENMP
#include <omp.h>
#endif
#include "cli.h"
#include "shdda/scene.h"
#include "shdda/traj.h"

static const char common_help[] =
"Common options:\n"
"  -o, --output FILE  output file ('-' = standard output for text output)\n"
"      --force        overwrite an existing output file\n"
"  -q, --quiet        no warnings and no summary lines\n"
"  -v, --verbose      more detail on standard error (repeat for more)\n"
"      --seed N       random seed (only for tools that draw random numbers)\n"
"      --threads N    number of OpenMP threads (0 = OpenMP default)\n"
"  -h, --help         print this help and exit\n"
"      --version      print the version and exit\n"
"\n"
"Exit status: 0 success, 1 bad or unreadable data, 2 bad usage.\n";

static const struct option common_long[] = {
    {"output", required_argument, NULL, 'o'},
    {"force", no_argument, NULL, CLI_OPT_FORCE},
    {"quiet", no_argument, NULL, 'q'},
    {"verbose", no_argument, NULL, 'v'},
    {"seed", required_argument, NULL, CLI_OPT_SEED},
    {"threads", required_argument, NULL, CLI_OPT_THREADS},
    {"help", no_argument, NULL, 'h'},
    {"version", no_argument, NULL, CLI_OPT_VERSION},
};
#define N_COMMON_LONG (sizeof common_long / sizeof common_long[0])

/* ---- messages ------------------------------------------------------------*/

int cli_usage_error(const cli_common *c, const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "%s: ", c->prog);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fprintf(stderr, "\nTry '%s --help' for more information.\n", c->prog);
    return CLI_EXIT_USAGE;
}

int cli_error(const cli_common *c, const char *what, const char *fmt, ...)
{
    va_list ap;
    if (what)
        fprintf(stderr, "%s: %s: ", c->prog, what);
    else
        fprintf(stderr, "%s: ", c->prog);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    return CLI_EXIT_DATA;
}

void cli_warn(const cli_common *c, const char *what, const char *fmt, ...)
{
    va_list ap;
    if (c->quiet)
        return;
    if (what)
        fprintf(stderr, "%s: %s: warning: ", c->prog, what);
    else
        fprintf(stderr, "%s: warning: ", c->prog);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

void cli_verbose(const cli_common *c, int level, const char *fmt, ...)
{
    va_list ap;
    if (c->quiet || c->verbose < level)
        return;
    fprintf(stderr, "%s: ", c->prog);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

int cli_exit_code(int sh_code)
{
    if (sh_code == SH_OK)
        return CLI_EXIT_OK;
    return sh_code == SH_EUSAGE ? CLI_EXIT_USAGE : CLI_EXIT_DATA;
}

int cli_status(const cli_common *c, const char *what, const sh_status *st)
{
    const char *msg = st->msg[0] ? st->msg : sh_code_name(st->code);
    size_t lw = what ? strlen(what) : 0;
    /* some library messages already start with the file name */
    if (what && strncmp(msg, what, lw) == 0 && msg[lw] == ':' &&
        msg[lw + 1] == ' ')
        msg += lw + 2;
    if (what)
        fprintf(stderr, "%s: %s: %s\n", c->prog, what, msg);
    else
        fprintf(stderr, "%s: %s\n", c->prog, msg);
    return cli_exit_code(st->code == SH_OK ? SH_EINVAL : st->code);
}

/* ---- numbers -------------------------------------------------------------*/

int cli_parse_long(const cli_common *c, const char *opt, const char *arg,
                   long min, long max, long *out)
{
    char *end;
    long v;
    if (!arg || !*arg || isspace((unsigned char)*arg))
        return cli_usage_error(c, "%s: not an integer (%s)", opt,
                               arg ? arg : "");
    errno = 0;
    v = strtol(arg, &end, 10);
    if (*end != '\0')
        return cli_usage_error(c, "%s: not an integer (%s)", opt, arg);
    if (errno == ERANGE || v < min || v > max)
        return cli_usage_error(c, "%s: out of range %ld..%ld (%s)", opt, min,
                               max, arg);
    *out = v;
    return 0;
}

int cli_parse_double(const cli_common *c, const char *opt, const char *arg,
                     double min, double max, double *out)
{
    char *end;
    double v;
    if (!arg || !*arg || isspace((unsigned char)*arg))
        return cli_usage_error(c, "%s: not a number (%s)", opt,
                               arg ? arg : "");
    errno = 0;
    v = strtod(arg, &end);
    if (*end != '\0')
        return cli_usage_error(c, "%s: not a number (%s)", opt, arg);
    if (!isfinite(v))
        return cli_usage_error(c, "%s: not a finite number (%s)", opt, arg);
    if (v < min || v > max)
        return cli_usage_error(c, "%s: out of range %g..%g (%s)", opt, min,
                               max, arg);
    *out = v;
    return 0;
}

/* ---- command line --------------------------------------------------------*/

static int needs_quote(const char *s)
{
    if (!*s)
        return 1;
    for (; *s; s++)
        if (!(isalnum((unsigned char)*s) || strchr("-_./=:,+@%", *s)))
            return 1;
    return 0;
}

static char *join_command_line(int argc, char **argv)
{
    size_t len = 1;
    char *buf, *p;
    for (int i = 0; i < argc; i++)
        len += 4 * strlen(argv[i]) + 3;
    buf = malloc(len);
    if (!buf)
        return NULL;
    p = buf;
    for (int i = 0; i < argc; i++) {
        const char *a = argv[i];
        if (i)
            *p++ = ' ';
        if (!needs_quote(a)) {
            p = stpcpy(p, a);
            continue;
        }
        *p++ = '\'';
        for (; *a; a++) {
            if (*a == '\'')
                p = stpcpy(p, "'\\''");
            else
                *p++ = *a;
        }
        *p++ = '\'';
    }
    *p = '\0';
    return buf;
}

/* ---- parsing -------------------------------------------------------------*/

static void print_help(const cli_tool *t)
{
    fputs(t->usage, stdout);
    fputc('\n', stdout);
    if (t->help && *t->help) {
        fputs(t->help, stdout);
        fputc('\n', stdout);
    }
    fputs(common_help, stdout);
}

/* Is cur ("--name" or "--name=value") the long option getopt just
 * rejected?  optopt is 0 for an unknown long option, else the option's
 * value. */
static int rejected_long(const char *cur, const struct option *lo)
{
    size_t len;
    if (!cur || strncmp(cur, "--", 2) != 0 || !cur[2])
        return 0;
    if (optopt == 0)
        return 1;
    len = strcspn(cur + 2, "=");
    for (const struct option *o = lo; o->name; o++)
        if (o->val == optopt && strncmp(o->name, cur + 2, len) == 0)
            return 1;
    return 0;
}

/* Message for getopt's '?' (unknown option, or an argument given to an
 * option without one) and ':' (missing argument).  cur = argv[optind - 1],
 * the element just parsed unless inside a group of short options. */
static int bad_option(const cli_common *c, int ch, const char *cur,
                      const struct option *lo)
{
    if (rejected_long(cur, lo)) {
        int len = (int)strcspn(cur, "=");
        int matches = 0;
        if (ch == ':')
            return cli_usage_error(c, "option %.*s: missing argument", len,
                                   cur);
        if (optopt)
            return cli_usage_error(c, "option %.*s: takes no argument", len,
                                   cur);
        for (const struct option *o = lo; o->name; o++)
            if (strncmp(o->name, cur + 2, (size_t)len - 2) == 0)
                matches++;
        if (matches > 1)
            return cli_usage_error(c, "option %.*s: ambiguous", len, cur);
        return cli_usage_error(c, "unknown option %.*s", len, cur);
    }
    if (ch == ':')
        return cli_usage_error(c, "option -%c: missing argument", optopt);
    if (optopt > 0 && optopt < 0x100 && isprint(optopt))
        return cli_usage_error(c, "unknown option -%c", optopt);
    return cli_usage_error(c, "unknown option %s", cur ? cur : "");
}

int cli_parse(int argc, char **argv, const cli_tool *tool, cli_common *c,
              int *first_arg)
{
    size_t ntool = 0, k = 0;
    struct option *lo;
    char *so;
    int rc = 0;

    sh_init();
    memset(c, 0, sizeof *c);
    c->prog = tool->prog;
    c->command_line = join_command_line(argc, argv);

    if (tool->longopts)
        while (tool->longopts[ntool].name)
            ntool++;
    lo = calloc(N_COMMON_LONG + ntool + 1, sizeof *lo);
    so = malloc(strlen(tool->shortopts ? tool->shortopts : "") + 16);
    if (!lo || !so || !c->command_line) {
        fprintf(stderr, "%s: out of memory\n", c->prog);
        exit(CLI_EXIT_DATA);
    }
    for (size_t i = 0; i < N_COMMON_LONG; i++)
        lo[k++] = common_long[i];
    for (size_t i = 0; i < ntool; i++)
        lo[k++] = tool->longopts[i];
    /* leading ':' : report a missing argument as ':' */
    strcpy(so, ":o:qvh");
    if (tool->shortopts)
        strcat(so, tool->shortopts);

    opterr = 0;
    optind = 1;
    for (;;) {
        int ch = getopt_long(argc, argv, so, lo, NULL);
        long v;
        if (ch == -1)
            break;
        switch (ch) {
        case 'o':
            c->output = optarg;
            break;
        case CLI_OPT_FORCE:
            c->force = 1;
            break;
        case 'q':
            c->quiet = 1;
            break;
        case 'v':
            c->verbose++;
            break;
        case CLI_OPT_SEED:
            rc = cli_parse_long(c, "--seed", optarg, 0, LONG_MAX, &v);
            c->seed = (unsigned long)v;
            c->seed_set = 1;
            break;
        case CLI_OPT_THREADS:
            rc = cli_parse_long(c, "--threads", optarg, 0, 4096, &v);
            c->threads = (int)v;
            break;
        case 'h':
            print_help(tool);
            free(lo);
            free(so);
            cli_free(c);
            exit(fflush(stdout) == 0 && !ferror(stdout) ? 0 : CLI_EXIT_DATA);
        case CLI_OPT_VERSION:
            printf("%s (shdda) %s\n", tool->prog, sh_version());
            free(lo);
            free(so);
            cli_free(c);
            exit(fflush(stdout) == 0 && !ferror(stdout) ? 0 : CLI_EXIT_DATA);
        case ':':
        case '?':
            rc = bad_option(c, ch, optind > 0 ? argv[optind - 1] : NULL, lo);
            break;
        default:
            if (tool->handle)
                rc = tool->handle(c, ch, optarg, tool->ctx);
            else
                rc = cli_usage_error(c, "unknown option");
            break;
        }
        if (rc)
            break;
    }
    free(lo);
    free(so);
    if (rc) {
        cli_free(c);
        exit(rc);
    }
    if (c->quiet)
        c->verbose = 0;
#ifdef _OPENMP
    if (c->threads > 0)
        omp_set_num_threads(c->threads);
#endif
    *first_arg = optind;
    return 0;
}

void cli_free(cli_common *c)
{
    free(c->command_line);
    c->command_line = NULL;
}

/* ---- output files --------------------------------------------------------*/

int cli_check_output(const cli_common *c, const char *path)
{
    struct stat sb;
    if (!path || strcmp(path, "-") == 0)
        return 0;
    if (!*path)
        return cli_error(c, "-o", "empty file name");
    if (stat(path, &sb) == 0) {
        if (S_ISDIR(sb.st_mode))
            return cli_error(c, path, "is a directory");
        if (!c->force)
            return cli_error(c, path, "exists (use --force)");
    } else if (lstat(path, &sb) == 0 && !c->force) {
        return cli_error(c, path, "exists (dangling symbolic link; use --force)");
    }
    return 0;
}

int cli_check_input(const cli_common *c, const char *path)
{
    struct stat sb;
    if (stat(path, &sb) != 0)
        return cli_error(c, path, "cannot open (%s)", strerror(errno));
    if (S_ISDIR(sb.st_mode))
        return cli_error(c, path, "is a directory");
    return 0;
}

/* The temporary file being written, removed on SIGINT/SIGTERM/SIGHUP. */
static char *volatile pending_tmp;

static void on_signal(int sig)
{
    char *t = pending_tmp;
    if (t)
        unlink(t);
    signal(sig, SIG_DFL);
    raise(sig);
}

static void catch_signals(void)
{
    static int done;
    if (done)
        return;
    done = 1;
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGHUP, on_signal);
}

int cli_out_open(const cli_common *c, const char *path, cli_out *o)
{
    int fd, rc;
    memset(o, 0, sizeof *o);
    if (!path || strcmp(path, "-") == 0) {
        o->fp = stdout;
        return 0;
    }
    if ((rc = cli_check_output(c, path)))
        return rc;
    o->path = strdup(path);
    o->tmp = malloc(strlen(path) + 16);
    if (!o->path || !o->tmp) {
        free(o->path);
        free(o->tmp);
        memset(o, 0, sizeof *o);
        return cli_error(c, path, "out of memory");
    }
    sprintf(o->tmp, "%s.tmp.XXXXXX", path);
    catch_signals();
    fd = mkstemp(o->tmp);
    if (fd < 0) {
        int e = errno;
        free(o->path);
        free(o->tmp);
        memset(o, 0, sizeof *o);
        return cli_error(c, path, "cannot create (%s)", strerror(e));
    }
    { /* mkstemp gives 0600; use the permissions open() would */
        mode_t um = umask(0);
        umask(um);
        fchmod(fd, 0666 & ~um);
    }
    pending_tmp = o->tmp;
    o->fp = fdopen(fd, "w");
    if (!o->fp) {
        int e = errno;
        close(fd);
        unlink(o->tmp);
        pending_tmp = NULL;
        free(o->path);
        free(o->tmp);
        memset(o, 0, sizeof *o);
        return cli_error(c, path, "cannot open (%s)", strerror(e));
    }
    return 0;
}

int cli_out_close(const cli_common *c, cli_out *o, int ok)
{
    int rc = 0;
    if (!o->fp)
        return 0;
    if (!o->tmp) { /* stdout */
        if (fflush(stdout) != 0 || ferror(stdout)) {
            rc = cli_error(c, "-", "write error (%s)", strerror(errno));
        }
        o->fp = NULL;
        return ok ? rc : 0;
    }
    if (ok) {
        if (fflush(o->fp) != 0 || ferror(o->fp) || fsync(fileno(o->fp)) != 0)
            rc = cli_error(c, o->path, "write error (%s)", strerror(errno));
        if (fclose(o->fp) != 0 && !rc)
            rc = cli_error(c, o->path, "write error (%s)", strerror(errno));
        if (!rc && rename(o->tmp, o->path) != 0)
            rc = cli_error(c, o->path, "cannot rename %s into place (%s)",
                           o->tmp, strerror(errno));
        if (rc)
            unlink(o->tmp);
    } else {
        fclose(o->fp);
        unlink(o->tmp);
    }
    pending_tmp = NULL;
    free(o->path);
    free(o->tmp);
    memset(o, 0, sizeof *o);
    return rc;
}

/* ---- small helpers -------------------------------------------------------*/

void cli_stem(const char *path, char *buf, size_t len)
{
    const char *b = strrchr(path, '/');
    const char *dot;
    size_t n;
    b = b ? b + 1 : path;
    dot = strrchr(b, '.');
    n = (dot && dot != b) ? (size_t)(dot - b) : strlen(b);
    if (len == 0)
        return;
    if (n >= len)
        n = len - 1;
    memcpy(buf, b, n);
    buf[n] = '\0';
}

int cli_has_suffix(const char *path, const char *suffix)
{
    size_t lp = strlen(path), ls = strlen(suffix);
    return lp >= ls && strcasecmp(path + lp - ls, suffix) == 0;
}

void cli_json_string(FILE *fp, const char *s)
{
    fputc('"', fp);
    for (const unsigned char *p = (const unsigned char *)(s ? s : ""); *p;
         p++) {
        switch (*p) {
        case '"': fputs("\\\"", fp); break;
        case '\\': fputs("\\\\", fp); break;
        case '\n': fputs("\\n", fp); break;
        case '\r': fputs("\\r", fp); break;
        case '\t': fputs("\\t", fp); break;
        case '\b': fputs("\\b", fp); break;
        case '\f': fputs("\\f", fp); break;
        default:
            if (*p < 0x20)
                fprintf(fp, "\\u%04x", *p);
            else
                fputc(*p, fp);
        }
    }
    fputc('"', fp);
}

void cli_json_number(FILE *fp, double v)
{
    if (isfinite(v))
        fprintf(fp, "%.17g", v);
    else
        fputs("null", fp);
}

/* python/sh_mesh_helper.py: $SH_MESH_HELPER, else next to the binary in the
 * build tree (BIN/../../python) or installed (BIN/../share/shdda/python). */
char *cli_find_mesh_helper(void)
{
    const char *e = getenv("SH_MESH_HELPER");
    if (e && *e)
        return strdup(e);
    char exe[PATH_MAX];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 64);
    if (n <= 0)
        return NULL;
    exe[n] = 0;
    char *sl = strrchr(exe, '/');
    if (!sl)
        return NULL;
    *sl = 0;
    static const char *rel[] = {"/../../python/sh_mesh_helper.py",
                                "/../share/shdda/python/sh_mesh_helper.py",
                                "/../python/sh_mesh_helper.py"};
    for (int i = 0; i < 3; i++) {
        char p[PATH_MAX + 64];
        snprintf(p, sizeof p, "%s%s", exe, rel[i]);
        if (access(p, R_OK) == 0)
            return strdup(p);
    }
    return NULL;
}

int cli_traj_scene(const cli_common *c, const char *file, const sh_traj_data *d, sh_scene **sc)
{
    sh_status st;
    sh_status_clear(&st);
    *sc = NULL;
    char tmpl[] = "/tmp/sh-traj-scene.XXXXXX";
    int fd = mkstemp(tmpl);
    if (fd < 0)
        return cli_error(c, NULL, "cannot create a temporary file (%s)", strerror(errno));
    close(fd);
    int bad = sh_traj_extract_scene(d, tmpl, &st) != SH_OK || sh_scene_read(tmpl, sc, &st) != SH_OK;
    unlink(tmpl);
    if (bad) {
        char what[4200];
        snprintf(what, sizeof what, "%s: embedded scene", file);
        return cli_status(c, what, &st);
    }
    if ((*sc)->n_bodies != d->n_bodies)
        return cli_error(c, file, "the embedded scene has %d bodies, the frames %d",
                         (*sc)->n_bodies, d->n_bodies);
    return 0;
}
