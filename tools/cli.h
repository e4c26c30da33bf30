/* tools/cli.h -- option parsing and output helpers shared by every sh-* tool.
 *
 * Every tool accepts the common options, parsed here and only here:
 *   -o FILE, --output FILE   output file ('-' = stdout for text outputs)
 *   --force                  overwrite an existing output file
 *   -q, --quiet              no warnings or summaries on stderr/stdout
 *   -v, --verbose            more detail on stderr (repeatable)
 *   --seed N                 random seed (tools that draw random numbers)
 *   --threads N              OpenMP threads (0 = OpenMP's default)
 *   -h, --help               help on stdout, exit 0
 *   --version                "sh-x (shdda) VERSION", exit 0
 *
 * Exit status: 0 success, 1 bad data (CLI_EXIT_DATA), 2 bad usage
 * (CLI_EXIT_USAGE).  Error lines are "sh-x: FILE: what is wrong (value)".
 */
#ifndef SHDDA_TOOLS_CLI_H
#define SHDDA_TOOLS_CLI_H
#include <getopt.h>
#include <stdio.h>
#include "shdda.h"

#define CLI_EXIT_OK 0
#define CLI_EXIT_DATA 1
#define CLI_EXIT_USAGE 2

/* Option ids of the common long-only options (tool options must use
 * printable characters or ids >= CLI_OPT_TOOL). */
enum {
    CLI_OPT_FORCE = 0x100,
    CLI_OPT_SEED,
    CLI_OPT_THREADS,
    CLI_OPT_VERSION,
    CLI_OPT_TOOL = 0x200
};

typedef struct cli_common {
    const char *prog;       /* tool name, e.g. "sh-fit" */
    const char *output;     /* -o FILE, NULL if not given */
    int force;              /* --force */
    int quiet;              /* -q */
    int verbose;            /* -v count */
    unsigned long seed;     /* --seed */
    int seed_set;
    int threads;            /* --threads, 0 = default */
    char *command_line;     /* the full command line, shell-quoted (malloc) */
} cli_common;

/* A tool's description for cli_parse. */
typedef struct cli_tool {
    const char *prog;           /* "sh-fit" */
    const char *usage;          /* "Usage: ..." lines, printed first by --help */
    const char *help;           /* description and tool options, then the
                                   common options are appended */
    const char *shortopts;      /* tool short options, getopt syntax ("N:") */
    const struct option *longopts; /* tool long options, {0} terminated; may be NULL */
    /* Called for every tool option: id (the getopt value), its argument
     * (or NULL).  Return 0, or CLI_EXIT_USAGE after printing a message
     * (use cli_usage_error). */
    int (*handle)(cli_common *c, int id, const char *arg, void *ctx);
    void *ctx;
} cli_tool;

/* Parse argv.  Calls sh_init().  On success returns 0 and sets *first_arg to
 * the index of the first operand.  --help / --version print and exit(0);
 * usage errors print a message and exit(2).  Applies --threads. */
int cli_parse(int argc, char **argv, const cli_tool *tool, cli_common *c,
              int *first_arg);
/* Release what cli_parse allocated. */
void cli_free(cli_common *c);

/* "sh-x: msg\nTry 'sh-x --help' for more information." on stderr, returns
 * CLI_EXIT_USAGE (so: return cli_usage_error(...)). */
int cli_usage_error(const cli_common *c, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));
/* "sh-x: WHAT: msg" on stderr (WHAT may be NULL: "sh-x: msg"); returns
 * CLI_EXIT_DATA. */
int cli_error(const cli_common *c, const char *what, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* "sh-x: WHAT: warning: msg" on stderr unless -q. */
void cli_warn(const cli_common *c, const char *what, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* "sh-x: msg" on stderr if -v given at least `level` times. */
void cli_verbose(const cli_common *c, int level, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* Print a library status as "sh-x: WHAT: message" and return the exit code
 * for it (SH_EUSAGE -> 2, anything else -> 1, SH_OK -> 0). */
int cli_status(const cli_common *c, const char *what, const sh_status *st);
int cli_exit_code(int sh_code);

/* Strict number parsing of an option argument (whole string, no
 * trailing junk, finite, within [min, max]).  On failure prints
 * "sh-x: OPT: not an integer (ARG)" / "... out of range ..." and returns
 * CLI_EXIT_USAGE; 0 on success. */
int cli_parse_long(const cli_common *c, const char *opt, const char *arg,
                   long min, long max, long *out);
int cli_parse_double(const cli_common *c, const char *opt, const char *arg,
                     double min, double max, double *out);

/* Output-file policy.  Returns 0 if `path` may be written (does not exist,
 * or --force, or "-"), else prints "sh-x: PATH: exists (use --force)" and
 * returns CLI_EXIT_DATA.  Also fails (1) if path is a directory. */
int cli_check_output(const cli_common *c, const char *path);

/* Input-file check before handing a path to the library: 0 if it exists
 * and is not a directory, else prints "sh-x: PATH: cannot open (reason)" or
 * "sh-x: PATH: is a directory" and returns CLI_EXIT_DATA. */
int cli_check_input(const cli_common *c, const char *path);

/* Text output written to a temporary file next to the target and renamed
 * into place by cli_out_commit; "-" or NULL means stdout. */
typedef struct cli_out {
    FILE *fp;
    char *path;     /* target (NULL for stdout) */
    char *tmp;      /* temporary file (NULL for stdout) */
} cli_out;
/* Checks cli_check_output, then opens.  Returns 0 or CLI_EXIT_DATA. */
int cli_out_open(const cli_common *c, const char *path, cli_out *o);
/* ok != 0: flush, close, rename into place (0, or 1 on a write error, after
 * removing the temporary).  ok == 0: discard the temporary; returns 0. */
int cli_out_close(const cli_common *c, cli_out *o, int ok);

/* Basename without directory and without the last extension, into buf. */
void cli_stem(const char *path, char *buf, size_t len);
/* 1 if path ends with suffix (case-insensitive). */
int cli_has_suffix(const char *path, const char *suffix);

/* JSON string literal (with quotes) of s on fp. */
void cli_json_string(FILE *fp, const char *s);
/* JSON number (%.17g) or null if not finite. */
void cli_json_number(FILE *fp, double v);

/* python/sh_mesh_helper.py: $SH_MESH_HELPER, else next to the binary in
 * the build tree (BIN/../../python) or installed (BIN/../share/shdda/python);
 * malloc'ed, or NULL (the library then uses $SH_MESH_HELPER). */
char *cli_find_mesh_helper(void);

/* The scene embedded in trajectory d (read from `file`), through a private
 * temporary file; checks that it has the frames' body count.  Returns 0 and
 * *sc, or the tool's exit code after printing the error. */
struct sh_traj_data;
struct sh_scene;
int cli_traj_scene(const cli_common *c, const char *file, const struct sh_traj_data *d,
                   struct sh_scene **sc);

#endif
