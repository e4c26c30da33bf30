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

@test "sh-contact --no-start-patch: the same feet as the default's patch starts" {
    grain
    # both end on the exact surface at tangential residual <= 1e-12 size
    # (the default tol), so feet agree to ~1e-12 x 170 and distances too;
    # the iteration counts differ (patch steps are counted), so some must
    "$PYTHON" -c '
import numpy as np
rng = np.random.default_rng(12)
np.savetxt("p.tsv", rng.uniform(-220, 220, (2000, 3)))'
    "$SH_BIN/sh-contact" g.h5 p.tsv -o a.tsv
    "$SH_BIN/sh-contact" --no-start-patch g.h5 p.tsv -o b.tsv
    run "$PYTHON" - <<'PY'
import numpy as np
a = np.loadtxt("a.tsv"); b = np.loadtxt("b.tsv")
assert np.all(a[:, 8] == 1) and np.all(b[:, 8] == 1)
assert np.abs(a[:, 3] - b[:, 3]).max() <= 1e-9 * 170, np.abs(a[:, 3] - b[:, 3]).max()
assert np.abs(a[:, 0:3] - b[:, 0:3]).max() <= 1e-6 * 170, np.abs(a[:, 0:3] - b[:, 0:3]).max()
assert np.any(a[:, 7] != b[:, 7])
print("ok")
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

# ---- pair, scene and trajectory modes ---------------------------------------
# The scene fixture of test_traj: an ellipsoid 0.3 x 0.2 x 0.15 m at
# (-0.5, 0, 0) and a sphere r = 0.2 m at (0.5, 0, 0), axis-aligned, in a
# closed 2 x 1 x 1 m box centred at the origin, plus the plane z = -0.5 (the
# box floor again); its 4-frame trajectory starts at the scene's poses.
fixture() { SH_TRAJ_FIXTURE_DIR=$PWD "$SH_BIN/../tests/test_traj" > /dev/null; }

@test "sh-contact SCENE: every wall contact of the ellipsoid-and-sphere box, analytic gaps" {
    fixture
    run "$SH_BIN/sh-contact" scene.h5 --d-contact 0.32
    assert_success
    assert_line --index 0 --partial "9 contacts, 2 bodies, 7 walls, d_contact 0.32 m"
    # gaps: ellipsoid to the x = -1 wall 1 - 0.5 - 0.3 = 0.2, to the y walls
    # 0.5 - 0.2; sphere to each of its 6 walls 0.3 (floor twice: box and
    # plane); the ellipsoid's floor and ceiling (0.35) and the bodies' 0.5
    # are beyond 0.32.  Degree-1 SH shapes are exact: rounding only (1e-12)
    grep -v '^#' <<<"$output" > c.tsv
    [ "$(wc -l < c.tsv)" -eq 9 ]
    awk '{ g = $1 == 0 && $2 == -1 ? 0.2 : 0.3; e = $12 - g; if (e < 0) e = -e;
           if (e > 1e-12 || $21 != 1 || $2 >= 0) bad++ } END { exit bad > 0 }' c.tsv
    # ordered by body, then wall
    sort -s -k1,1n -k2,2nr c.tsv | cmp - c.tsv
}

@test "sh-contact SCENE: the body-body contact, points and normal" {
    fixture
    run "$SH_BIN/sh-contact" scene.h5 --d-contact 0.6 --no-walls
    assert_success
    assert_line --index 0 --partial "1 contact, 2 bodies, 0 walls"
    # a = (-0.2, 0, 0) on the ellipsoid, b = (0.3, 0, 0) on the sphere,
    # n = (-1, 0, 0) from B into A, gap 0.5 (exact shapes: 1e-12)
    grep -v '^#' <<<"$output" | awk '
        function abs(x) { return x < 0 ? -x : x }
        { if ($1 != 0 || $2 != 1 || abs($3 + 0.2) > 1e-12 || abs($6 - 0.3) > 1e-12 ||
              abs($9 + 1) > 1e-12 || abs($12 - 0.5) > 1e-12 || abs($4) + abs($5) > 1e-12) bad++; n++ }
        END { exit (bad > 0 || n != 1) }'
}

@test "sh-contact TRAJ: frame 0 lists the scene's contacts; --frame out of range exits 1" {
    fixture
    "$SH_BIN/sh-contact" scene.h5 --d-contact 0.32 | grep -v '^#' > s.tsv
    "$SH_BIN/sh-contact" traj.h5 --frame 0 --d-contact 0.32 | grep -v '^#' > t0.tsv
    cmp s.tsv t0.tsv
    run "$SH_BIN/sh-contact" traj.h5 --d-contact 0.32
    assert_success
    assert_line --index 0 --partial "frame 3 (step 300"
    run "$SH_BIN/sh-contact" traj.h5 --frame 4
    assert_failure 1
    assert_output --partial "has 4 frames"
}

@test "sh-contact A B --pose-b: each contact's gap is the point distance from b to A" {
    grain
    # the same grain twice, B shifted and turned (q = 30 deg about z) to a
    # gap of about 7 (size ~ 200); A at the origin with identity pose:
    # world = A's body frame - centroid
    run "$SH_BIN/sh-contact" g.h5 g.h5 --pose-b "405,40,0,0.9659258262890683,0,0,0.25881904510252074" --d-contact 40
    assert_success
    grep -v '^#' <<<"$output" > pair.tsv
    [ "$(wc -l < pair.tsv)" -ge 1 ]
    # independent check by the point mode (another algorithm, the
    # projection of sh-contact(1)): b, in A's body frame, is at distance
    # |gap| from A, with the foot at a (both to 1e-9 x size, size ~ 200)
    c=$("$SH_BIN/sh-info" g.h5 | awk '/^centroid:/ { print $2, $3, $4 }')
    awk -v c="$c" 'BEGIN { split(c, k, " ") } { printf "%.17g %.17g %.17g\n", $6 + k[1], $7 + k[2], $8 + k[3] }' pair.tsv > b.tsv
    "$SH_BIN/sh-contact" g.h5 b.tsv | grep -v '^#' > proj.tsv
    paste pair.tsv proj.tsv | awk -v c="$c" '
        function abs(x) { return x < 0 ? -x : x }
        BEGIN { split(c, k, " ") }
        { if ($12 <= 0) bad++; d = abs($26) - abs($12); if (abs(d) > 2e-7) bad++;
          e = abs($23 - k[1] - $3) + abs($24 - k[2] - $4) + abs($25 - k[3] - $5); if (e > 2e-7) bad++ }
        END { exit bad > 0 }'
    # swapping the bodies gives the same gaps
    run "$SH_BIN/sh-contact" g.h5 g.h5 --pose-a "405,40,0,0.9659258262890683,0,0,0.25881904510252074" --pose-b 0,0,0 --d-contact 40
    assert_success
    diff <(cut -f12 pair.tsv | sort -g | awk '{ printf "%.9g\n", $1 }') \
         <(grep -v '^#' <<<"$output" | cut -f12 | sort -g | awk '{ printf "%.9g\n", $1 }')
}

@test "sh-contact A B: a deep overlap on B's medial axis is two feature-1 lines at one point" {
    # grains 20013 and 20088 overlapping by 8.8 % (tests/unit/test_pair.c,
    # test_deep_kink: the pose recorded from bench_pair_check seed 99 pair
    # 805, degree-10 radial files); the deepest point of A lies equidistant
    # to two feet of B: one line per foot, the same point a, feet apart, the
    # same gap (the two feet's distances agree to 1e-15 there), and the gap
    # the library's verified value -0.0883342814532 (its independent
    # reference, a zoom of the exact signed distance, lies 4.5e-11 above;
    # 1e-9 is the issue's distance bar)
    "$SH_BIN/sh-fit" -q --from anm -N 10 "$SAMPLES/Ottawa-sand-anm-20013.dat" -o a.h5 --force
    "$SH_BIN/sh-fit" -q --from anm -N 10 "$SAMPLES/Ottawa-sand-anm-20088.dat" -o b.h5 --force
    run "$SH_BIN/sh-contact" a.h5 b.h5 \
        --pose-a "0,0,0,0.39725080467587198,-0.67957151028662754,0.46039417448476733,-0.41037978104630585,0.0080162253123583459" \
        --pose-b "0.014537147732477464,-0.19325435779724406,-0.92716004897576954,-0.81928467959930817,0.27148064163445335,-0.45440781009879544,0.22041873131116038,0.004925466266790246" \
        --d-contact 0.02
    assert_success
    grep -v '^#' <<<"$output" | awk -F'\t' '$19 == 1' > kink.tsv
    [ "$(wc -l < kink.tsv)" -eq 2 ]
    awk -F'\t' '
        function abs(x) { return x < 0 ? -x : x }
        NR == 1 { for (i = 3; i <= 8; i++) v[i] = $i; g = $12; next }
        { da = abs($3 - v[3]) + abs($4 - v[4]) + abs($5 - v[5]);
          db = abs($6 - v[6]) + abs($7 - v[7]) + abs($8 - v[8]);
          if (da > 1e-12 || db < 1e-3 || abs($12 - g) > 1e-12 || abs(g + 0.0883342814532) > 1e-9 || $21 != 1) exit 1 }' kink.tsv
}

@test "sh-contact SCENE: a packed scene has no overlap, same list at 1 and 2 threads" {
    grain
    "$SH_BIN/sh-pack" -q g.h5 --esd 1 --box 5,5,5 -n 30 --seed 3 -o pk.h5
    "$SH_BIN/sh-contact" pk.h5 --d-contact 0.3 --threads 1 > t1.tsv
    "$SH_BIN/sh-contact" pk.h5 --d-contact 0.3 --threads 2 > t2.tsv
    cmp t1.tsv t2.tsv
    # sh-pack places non-overlapping grains: every gap > 0, at least one pair close
    grep -v '^#' t1.tsv | awk '{ n++; if ($12 <= 0 || $21 != 1) bad++ } END { exit (bad > 0 || n < 1) }'
}

@test "sh-contact: pair and scene modes reject bad usage and bad files" {
    grain
    fixture
    run "$SH_BIN/sh-contact" g.h5 g.h5
    assert_failure 2
    assert_output --partial "--pose-b"
    run "$SH_BIN/sh-contact" g.h5 g.h5 --pose-b 1,2
    assert_failure 2
    assert_output --partial "3, 7 or 8 numbers"
    run "$SH_BIN/sh-contact" g.h5 g.h5 --pose-b 300,0,0,2,0,0,0
    assert_failure 2
    assert_output --partial "unit length"
    run "$SH_BIN/sh-contact" g.h5 --pose-b 300,0,0
    assert_failure 2
    run "$SH_BIN/sh-contact" g.h5 g.h5 --pose-b 300,0,0 --shape-b 3
    assert_failure 1
    assert_output --partial "holds 1 shape"
    run "$SH_BIN/sh-contact" g.h5 scene.h5 --pose-b 300,0,0
    assert_failure 1
    assert_output --partial "scene.h5"
    run "$SH_BIN/sh-contact" scene.h5 --d-contact -1
    assert_failure 2
    # refuses to overwrite; no half-written output
    echo keep > out.tsv
    run "$SH_BIN/sh-contact" scene.h5 -o out.tsv
    assert_failure
    [ "$(cat out.tsv)" = keep ]
}
