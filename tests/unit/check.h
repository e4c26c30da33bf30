/* Minimal unit-test harness for shdda's C tests.
 * Each test is a function; RUN(fn) prints "ok - fn" or "not ok - fn" (TAP
 * style) and tests/run.sh counts those lines.  CHECK* macros record
 * failures with file:line and a message on stderr, and never abort, so one
 * failing check does not hide the others. */
#ifndef SHDDA_CHECK_H
#define SHDDA_CHECK_H
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

static int check_case_fail_ = 0, check_total_pass_ = 0, check_total_fail_ = 0;

#define CHECK(cond, ...)                                                  \
    do {                                                                  \
        if (!(cond)) {                                                    \
            check_case_fail_++;                                           \
            fprintf(stderr, "  FAIL %s:%d: ", __FILE__, __LINE__);        \
            fprintf(stderr, __VA_ARGS__);                                 \
            fputc('\n', stderr);                                          \
        }                                                                 \
    } while (0)

/* |a - b| <= tol, and both finite */
#define CHECK_CLOSE(a, b, tol, what)                                      \
    do {                                                                  \
        double ca_ = (a), cb_ = (b), ct_ = (tol);                         \
        CHECK(isfinite(ca_) && isfinite(cb_) && fabs(ca_ - cb_) <= ct_,   \
              "%s: %.17g vs %.17g (diff %.3g > tol %.3g)", what, ca_, cb_, \
              fabs(ca_ - cb_), ct_);                                      \
    } while (0)

#define RUN(fn)                                                           \
    do {                                                                  \
        check_case_fail_ = 0;                                             \
        fn();                                                             \
        if (check_case_fail_) {                                           \
            check_total_fail_++;                                          \
            printf("not ok - %s\n", #fn);                                 \
        } else {                                                          \
            check_total_pass_++;                                          \
            printf("ok - %s\n", #fn);                                     \
        }                                                                 \
        fflush(stdout);                                                   \
    } while (0)

#define CHECK_EXIT() return check_total_fail_ ? 1 : 0

/* Path of a shipped sample, relative to the repository root (tests run from
 * there). */
#define SAMPLE_OTTAWA(id) "samples/vcctl-ottawa-sand/Ottawa-sand-anm-" id ".dat"
#define SAMPLE_AZ "samples/vcctl-az-coarse-aggregate/AZ0.5-anm-00002.dat"

#endif
