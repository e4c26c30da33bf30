#!/bin/sh
# Run the unit tests and the bats tool tests for each build directory given
# (e.g. "build build-san"), then print one line "N passed, M failed".
set -u
# one BLAS thread: OpenBLAS (pulled in by python3-siconos) spins otherwise
export OPENBLAS_NUM_THREADS=1 OMP_WAIT_POLICY=passive
cd "$(dirname "$0")/.."
total_pass=0; total_fail=0
log=$(mktemp); trap 'rm -f "$log"' EXIT
count() { # file -> "pass fail"
    p=$(grep -c '^ok ' "$1"); f=$(grep -c '^not ok ' "$1"); echo "$p $f"; }
for b in "$@"; do
    export SH_BIN="$PWD/$b/bin"
    case "$b" in *san*) export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0"
                        export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1";;
                   *) unset ASAN_OPTIONS UBSAN_OPTIONS 2>/dev/null || true;; esac
    for t in "$b"/tests/test_*; do
        [ -x "$t" ] || continue
        : > "$log"
        "$t" > "$log" 2> "$log.err"; rc=$?
        set -- $(count "$log"); p=$1; f=$2
        if [ $rc -ne 0 ] && [ "$f" -eq 0 ]; then f=1; echo "not ok - $t crashed (exit $rc)" >> "$log"; fi
        total_pass=$((total_pass + p)); total_fail=$((total_fail + f))
        printf '%-40s %4d passed, %d failed\n' "$t" "$p" "$f"
        if [ "$f" -ne 0 ]; then grep '^not ok' "$log"; tail -n 40 "$log.err"; fi
        rm -f "$log.err"
    done
    if ls tests/bats/*.bats >/dev/null 2>&1; then
        : > "$log"
        bats --tap tests/bats > "$log" 2>&1
        set -- $(count "$log"); p=$1; f=$2
        total_pass=$((total_pass + p)); total_fail=$((total_fail + f))
        printf '%-40s %4d passed, %d failed\n' "$b/bats" "$p" "$f"
        [ "$f" -ne 0 ] && grep -A15 '^not ok' "$log" | head -n 200
    fi
done
echo "$total_pass passed, $total_fail failed"
[ "$total_fail" -eq 0 ] && [ "$total_pass" -gt 0 ]
