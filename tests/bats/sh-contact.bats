#!/usr/bin/env bats
# sh-contact: point -> SH-surface closest points, the Sec. 5.1 pipeline, bad input.

load helpers

grain() { "$SH_BIN/sh-fit" -q --from anm -N 9 "$G20001" -o g.h5 --force; }

@test "sh-contact --help prints usage and exits 0" {
    run "$SH_BIN/sh-contact" --help
    assert_success
    assert_output --partial "Usage: sh-contact"
    assert_output --partial "--bench-5.1"
}

@test "sh-contact: bad option exits 2" {
    run "$SH_BIN/sh-contact" --frobnicate x.h5
    assert_failure 2
    run "$SH_BIN/sh-contact" --method bogus x.h5
    assert_failure 2
    assert_output --partial "unknown method"
    run "$SH_BIN/sh-contact"
    assert_failure 2
}

@test "sh-contact: missing and corrupt files exit 1 naming the file" {
    run "$SH_BIN/sh-contact" nope.h5 < /dev/null
    assert_failure 1
    assert_output --partial "nope.h5"
    printf 'not hdf5 at all\n' > bad.h5
    run "$SH_BIN/sh-contact" bad.h5 < /dev/null
    assert_failure 1
    assert_output --partial "bad.h5"
}

@test "sh-contact: malformed line and NaN give exit 1 with the line number" {
    grain
    printf '# comment\n1 2 3\n\n4 five 6\n' > pts.tsv
    run "$SH_BIN/sh-contact" g.h5 pts.tsv
    assert_failure 1
    assert_output --partial "line 4"
    printf '1 2 3\nnan 0 0\n' | { run "$SH_BIN/sh-contact" g.h5 -; assert_failure 1; assert_output --partial "line 2"; assert_output --partial "not finite"; }
    printf '1 2 3 4\n' > extra.tsv
    run "$SH_BIN/sh-contact" g.h5 extra.tsv
    assert_failure 1
    assert_output --partial "line 1"
}

@test "sh-contact: surface points give ~0, offsets along the normal give d" {
    grain
    # surface points and normals from the grid: use the tool's own feet.
    printf '0 0 0\n400 0 0\n0 300 0\n0 0 -350\n-300 10 20\n' > far.tsv
    run "$SH_BIN/sh-contact" g.h5 far.tsv
    assert_success
    assert_line --index 1 --partial "# foot_x"
    # feet are surface points: projecting them gives distance ~ 0
    grep -v '^#' <<<"$output" | awk '{ print $1, $2, $3 }' > feet.tsv
    run "$SH_BIN/sh-contact" g.h5 feet.tsv
    assert_success
    grep -v '^#' <<<"$output" | awk '{ d = $4 < 0 ? -$4 : $4; if (d > 1e-8 || $9 != 1) bad++ } END { exit bad > 0 }'
    # p = foot + d n (d = 0.75 outside, -0.25 inside); n = (p0 - foot)/dist0
    "$SH_BIN/sh-contact" g.h5 far.tsv | grep -v '^#' > r0.tsv
    paste far.tsv r0.tsv | awk '{ n1 = ($1-$4)/$7; n2 = ($2-$5)/$7; n3 = ($3-$6)/$7;
        printf "%.17g %.17g %.17g\n", $4 + 0.75*n1, $5 + 0.75*n2, $6 + 0.75*n3
        printf "%.17g %.17g %.17g\n", $4 - 0.25*n1, $5 - 0.25*n2, $6 - 0.25*n3 }' > off.tsv
    run "$SH_BIN/sh-contact" --global g.h5 off.tsv
    assert_success
    grep -v '^#' <<<"$output" | awk 'NR % 2 == 1 { e = $4 - 0.75 } NR % 2 == 0 { e = $4 + 0.25 }
        { if (e < 0) e = -e; if (e > 1e-8) { print "line", NR, $4; bad++ } } END { exit bad > 0 }'
}

@test "sh-contact: methods and thread counts agree" {
    grain
    printf '10 20 30\n250 -40 5\n-5 -5 -200\n' > p.tsv
    a=$("$SH_BIN/sh-contact" --threads 1 g.h5 p.tsv | grep -v '^#')
    b=$("$SH_BIN/sh-contact" --threads 2 g.h5 p.tsv | grep -v '^#')
    [ "$a" = "$b" ]
    run "$SH_BIN/sh-contact" --method huwallner --max-iter 50 g.h5 p.tsv
    assert_success
    run "$SH_BIN/sh-contact" --shape 3 g.h5 p.tsv
    assert_failure 1
    assert_output --partial "holds 1 shape"
}

@test "sh-contact --no-basin-check: the default's basin check is never worse, often better" {
    grain
    # 3000 points in the grain's box (grain 20001: radius 90-170 file units);
    # the basin check keeps the closest of its Newton runs, so its |dist| can
    # only be smaller; without it 0.5-1.5 % of such queries end in a
    # non-global basin (docs/CONTACT.md), so some must differ
    "$PYTHON" -c '
import numpy as np
rng = np.random.default_rng(11)
np.savetxt("p.tsv", rng.uniform(-220, 220, (3000, 3)))'
    "$SH_BIN/sh-contact" g.h5 p.tsv -o a.tsv
    "$SH_BIN/sh-contact" --no-basin-check g.h5 p.tsv -o b.tsv
    run "$PYTHON" - <<'PY'
import numpy as np
a = np.loadtxt("a.tsv"); b = np.loadtxt("b.tsv")
da, db = np.abs(a[:, 3]), np.abs(b[:, 3])
assert np.all(a[:, 8] == 1) and np.all(b[:, 8] == 1)
assert np.all(da <= db + 1e-9 * 170), (da - db).max()
better = int(np.sum(da < db - 1e-6))
assert better >= 1, better
print("ok", better)
PY
    assert_output --partial "ok"
}

@test "pipelines/paper-5.1-closest-points.sh runs (reduced)" {
    run "$REPO_ROOT/pipelines/paper-5.1-closest-points.sh" out 50
    assert_success
    assert_output --partial "second order, Hu-Wallner"
    [ -s out/report-20001.txt ] && [ -s out/hist-20076.tsv ] && [ -s out/closest.tsv ]
    [ "$(grep -vc '^#' out/closest.tsv)" -eq 3 ]
}
