/* shdda/status.h -- error reporting for the shdda library.
 *
 * The library never prints, exits or aborts.  Every fallible function returns
 * an int status code (SH_OK == 0 on success) and, when the caller passes a
 * non-NULL sh_status*, fills it with the same code and a one-line message
 * that names the offending value, e.g.
 *     "degree 40 larger than the file's degree (30)".
 * Tools prefix the message with "sh-x: FILE: " and map the code to an exit
 * status (SH_EUSAGE -> 2, everything else -> 1).
 */
#ifndef SHDDA_STATUS_H
#define SHDDA_STATUS_H

#ifdef __cplusplus
extern "C" {
#endif

enum sh_code {
    SH_OK = 0,
    SH_EINVAL = 1,   /* bad data: NaN/Inf, negative size, inconsistent arrays */
    SH_EFORMAT = 2,  /* a file is not of the expected format/version/shape */
    SH_EIO = 3,      /* a file cannot be opened, read or written */
    SH_ENOMEM = 4,   /* allocation failed */
    SH_ENOCONV = 5,  /* an iteration did not converge */
    SH_EUSAGE = 6,   /* bad arguments from the caller (tool: exit 2) */
    SH_ERANGE = 7    /* a value outside the supported range (e.g. degree) */
};

#define SH_STATUS_MSG_LEN 512

typedef struct sh_status {
    int code;                       /* one of enum sh_code */
    char msg[SH_STATUS_MSG_LEN];    /* human-readable, no trailing newline */
} sh_status;

/* Set st->code and st->msg (printf-style); returns code.  st may be NULL. */
int sh_status_set(sh_status *st, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Clear to SH_OK with an empty message.  st may be NULL. */
void sh_status_clear(sh_status *st);

/* Name of a code ("ok", "invalid data", ...). */
const char *sh_code_name(int code);

/* One-time library set-up: turns GSL's abort-on-error handler off and
 * HDF5's automatic error printing off, and makes OpenBLAS (when it is the
 * BLAS loaded) single-threaded, so that BLAS/LAPACK results do not depend
 * on the BLAS thread count (shdda's own parallelism is OpenMP over grains,
 * bodies and queries).  Idempotent and cheap; every public entry point that
 * may reach GSL, HDF5, BLAS or LAPACK calls it. */
void sh_init(void);

/* Library version string, e.g. "0.1.0". */
const char *sh_version(void);

#ifdef __cplusplus
}
#endif
#endif
