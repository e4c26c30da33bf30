# tests/bats/helpers.bash -- shared set-up for the tool tests.
# SH_BIN: directory of the tools under test (tests/run.sh sets it).
bats_require_minimum_version 1.5.0
REPO_ROOT=$(cd "$BATS_TEST_DIRNAME/../.." && pwd)
SAMPLES=$REPO_ROOT/samples/vcctl-ottawa-sand
: "${SH_BIN:=$REPO_ROOT/build/bin}"
G20001=$SAMPLES/Ottawa-sand-anm-20001.dat
G20002=$SAMPLES/Ottawa-sand-anm-20002.dat

load '/usr/lib/bats/bats-support/load'
load '/usr/lib/bats/bats-assert/load'

# Debian's python3 (with python3-h5py), not whatever is first on the PATH.
PYTHON=/usr/bin/python3

# Work in a fresh, empty directory per test (bats keeps its own files in
# BATS_TEST_TMPDIR itself).
setup() {
    mkdir -p "$BATS_TEST_TMPDIR/work" && cd "$BATS_TEST_TMPDIR/work" || return 1
}

# value KEY FILE-or-stdin: the value of the first "KEY: value" line
value() {
    awk -F': ' -v k="$1" '$1 == k { print $2; exit }' "${2:--}"
}

# close A B RELTOL: exit 0 if |A - B| <= RELTOL * |B|
close() {
    awk -v a="$1" -v b="$2" -v t="$3" 'BEGIN {
        if (a == "" || b == "") exit 1
        d = a - b; if (d < 0) d = -d
        r = b < 0 ? -b : b
        exit !(d <= t * r) }'
}

# No file or temporary left in the current directory besides the arguments.
assert_only_files() {
    local left
    left=$(ls -A | sort | tr '\n' ' ')
    local want
    want=$(printf '%s\n' "$@" | sed '/^$/d' | sort | tr '\n' ' ')
    [ "$left" = "$want" ] || { echo "files left: '$left', expected '$want'"; return 1; }
}
