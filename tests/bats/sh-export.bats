#!/usr/bin/env bats
# sh-export: shape, scene and trajectory files to VTK XML (.vtp, .pvd), PNG
# snapshots and plots.  Every written .vtp is read back with Debian's python3
# (xml.etree + numpy).

load helpers

setup_file() {
    # one fitted grain (degree 11) and three grains, shared by the tests
    "$SH_BIN/sh-fit" -q -N 10 "$G20001" -o "$BATS_FILE_TMPDIR/g.h5"
    "$SH_BIN/sh-fit" -q -N 6 "$G20001" "$G20002" \
        "$SAMPLES/Ottawa-sand-anm-20013.dat" -o "$BATS_FILE_TMPDIR/g3.h5"
    # a scene (two ellipsoids in a closed 2 x 1 x 1 m box) and a 4-frame
    # trajectory with contacts, written by the unit test program through
    # the scene and trajectory APIs
    SH_TRAJ_FIXTURE_DIR=$BATS_FILE_TMPDIR "$SH_BIN/../tests/test_traj" >/dev/null
    # vtp.py FILE: check a .vtp and print "key: value" lines
    cat > "$BATS_FILE_TMPDIR/vtp.py" <<'EOF'
import sys
import xml.etree.ElementTree as ET
import numpy as np

def fail(msg):
    print(f"vtp.py: {sys.argv[1]}: {msg}", file=sys.stderr)
    sys.exit(1)

def arr(e):
    if e.get("format") != "ascii":
        fail("not ascii")
    a = np.array((e.text or "").split(), dtype=float)
    nc = int(e.get("NumberOfComponents", "1"))
    if a.size % nc:
        fail(f"{e.get('Name')}: {a.size} values for {nc} components")
    return a.reshape(-1, nc) if nc > 1 else a

root = ET.parse(sys.argv[1]).getroot()
if root.tag != "VTKFile" or root.get("type") != "PolyData":
    fail("not PolyData")
p = root.find("PolyData/Piece")
n = int(p.get("NumberOfPoints"))
npoly = int(p.get("NumberOfPolys"))
nvert = int(p.get("NumberOfVerts"))
pts = arr(p.find("Points/DataArray")).reshape(-1, 3)
if pts.shape[0] != n or not np.isfinite(pts).all():
    fail(f"{pts.shape[0]} points, header {n}, or non-finite")
cells = {}
for tag in ("Verts", "Polys"):
    d = {e.get("Name"): arr(e).astype(np.int64) for e in p.findall(tag + "/DataArray")}
    conn = d.get("connectivity", np.zeros(0, np.int64))
    off = d.get("offsets", np.zeros(0, np.int64))
    if off.size and (off[-1] != conn.size or np.any(np.diff(np.r_[0, off]) < 1)):
        fail(f"{tag}: offsets inconsistent")
    if conn.size and (conn.min() < 0 or conn.max() >= n):
        fail(f"{tag}: index out of range")
    cells[tag] = (conn, off)
if cells["Polys"][1].size != npoly or cells["Verts"][1].size != nvert:
    fail("cell counts differ from the header")
print(f"points: {n}\npolys: {npoly}\nverts: {nvert}")
for kind, ntup in (("PointData", n), ("CellData", nvert + npoly)):
    for e in p.findall(kind + "/DataArray"):
        a = arr(e)
        if a.shape[0] != ntup or not np.isfinite(a).all():
            fail(f"{e.get('Name')}: {a.shape[0]} tuples (want {ntup}) or non-finite")
        nc = a.shape[1] if a.ndim > 1 else 1
        if a.size:
            print(f"{kind}.{e.get('Name')}: {a.min():.10g} {a.max():.10g} {nc}")
        else:
            print(f"{kind}.{e.get('Name')}: empty {nc}")
pd = {e.get("Name"): arr(e) for e in p.findall("PointData/DataArray")}
conn, off = cells["Polys"]
if npoly and np.all(np.diff(np.r_[0, off]) == 3):
    tri = conn.reshape(-1, 3)
    # closed and consistently oriented: every directed edge once, and its
    # reverse also present
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    fwd = set(map(tuple, e))
    closed = len(fwd) == len(e) and all((b, a) in fwd for a, b in fwd)
    print(f"closed: {int(closed)}")
    x0, x1, x2 = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    vol = np.einsum("ij,ij->i", x0, np.cross(x1, x2)) / 6   # divergence theorem
    print(f"volume: {vol.sum():.12g}")
    if "body_id" in pd:
        body = pd["body_id"].astype(int)
        for b in np.unique(body):
            print(f"volume.{b}: {vol[body[tri[:, 0]] == b].sum():.12g}")
            c = pts[body == b].mean(axis=0)
            print(f"centre.{b}: {c[0]:.12g} {c[1]:.12g} {c[2]:.12g}")
            print(f"xrange.{b}: {pts[body == b, 0].min():.12g} {pts[body == b, 0].max():.12g}")
for name in ("rotation_angle", "speed"):
    if name in pd and "body_id" in pd:
        for b in np.unique(pd["body_id"].astype(int)):
            v = pd[name][pd["body_id"] == b]
            print(f"{name}.{b}: {v.min():.12g} {v.max():.12g}")
EOF
    # png.py FILE...: per file "FILE: colours N std S" (Pillow, which
    # matplotlib itself needs; much faster to import than matplotlib)
    cat > "$BATS_FILE_TMPDIR/png.py" <<'EOF'
import sys
import numpy as np
from PIL import Image
for path in sys.argv[1:]:
    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=np.int32).reshape(-1, 3)
    print(f"{path}: colours {len(np.unique(rgb, axis=0))} std {rgb.std():.6g}")
EOF
}

vtp() { "$PYTHON" "$BATS_FILE_TMPDIR/vtp.py" "$@"; }

# not_blank PNG...: each has more than 50 distinct colours and a
# non-trivial spread of values (standard deviation > 10 of 255)
not_blank() {
    local out
    out=$("$PYTHON" "$BATS_FILE_TMPDIR/png.py" "$@") || return 1
    echo "$out"
    [ "$(wc -l <<<"$out")" -eq $# ] &&
        awk '{ if (!($3 > 50 && $5 > 10)) bad = 1 } END { exit bad }' <<<"$out"
}

@test "sh-export --help: usage on stdout, exit 0" {
    run --separate-stderr "$SH_BIN/sh-export" --help
    assert_success
    assert_output --partial "Usage: sh-export"
    for opt in --frames --every --resolution --png --plots --color --separate --force; do
        assert_output --partial -- "$opt"
    done
    [ -z "$stderr" ]
}

@test "sh-export --version" {
    run "$SH_BIN/sh-export" --version
    assert_success
    assert_output --regexp '^sh-export \(shdda\) [0-9]+\.[0-9]+'
}

@test "sh-export: bad usage exits 2" {
    g=$BATS_FILE_TMPDIR/g.h5
    run "$SH_BIN/sh-export" --bogus "$g" -o out
    assert_failure 2
    assert_output --partial "unknown option --bogus"
    run "$SH_BIN/sh-export" "$g"
    assert_failure 2
    assert_output --partial "no output directory"
    run "$SH_BIN/sh-export" -o out
    assert_failure 2
    assert_output --partial "no input file"
    run "$SH_BIN/sh-export" "$g" "$g" -o out
    assert_failure 2
    run "$SH_BIN/sh-export" "$g" -o out --resolution 2
    assert_failure 2
    assert_output --partial "--resolution"
    run "$SH_BIN/sh-export" "$g" -o out --frames 5:3
    assert_failure 2
    assert_output --partial "empty range"
    run "$SH_BIN/sh-export" "$g" -o out --frames x
    assert_failure 2
    run "$SH_BIN/sh-export" "$g" -o out --every 0
    assert_failure 2
    run "$SH_BIN/sh-export" "$g" -o out --color red
    assert_failure 2
    run "$SH_BIN/sh-export" "$BATS_FILE_TMPDIR/traj.h5" -o out --frames 9
    assert_failure 2
    assert_output --partial "holds 4 frames"
    assert_only_files
}

@test "sh-export: missing file exits 1, names it, writes nothing" {
    run --separate-stderr "$SH_BIN/sh-export" nosuch.h5 -o out
    assert_failure 1
    [[ "$stderr" == "sh-export: nosuch.h5: "* ]]
    assert_only_files
}

@test "sh-export: corrupt and truncated files exit 1 with a clear message" {
    head -c 4096 /dev/urandom > junk.h5
    run --separate-stderr "$SH_BIN/sh-export" junk.h5 -o out
    assert_failure 1
    [[ "$stderr" == "sh-export: junk.h5: not an HDF5 file"* ]]
    t=$BATS_FILE_TMPDIR/traj.h5
    head -c $(($(stat -c %s "$t") / 2)) "$t" > half.h5
    run --separate-stderr "$SH_BIN/sh-export" half.h5 -o out
    assert_failure 1
    [[ "$stderr" == "sh-export: half.h5: "* ]]
    [ "$(wc -l <<<"$stderr")" -le 2 ]
    # a trajectory whose positions hold a NaN (edited with h5py)
    cp "$t" nan.h5
    "$PYTHON" -c 'import h5py, sys
with h5py.File(sys.argv[1], "r+") as f: f["frames/pos"][2, 1, 0] = float("nan")' nan.h5
    run --separate-stderr "$SH_BIN/sh-export" nan.h5 -o out
    assert_failure 1
    [[ "$stderr" == "sh-export: nan.h5: frame 2: non-finite frames/pos"* ]]
    assert_only_files half.h5 junk.h5 nan.h5
}

@test "sh-export: refuses to overwrite without --force, all or nothing" {
    g=$BATS_FILE_TMPDIR/g.h5
    run "$SH_BIN/sh-export" -q "$g" -o out
    assert_success
    sum=$(md5sum out/shapes.vtp)
    run --separate-stderr "$SH_BIN/sh-export" -q --resolution 8 "$g" -o out
    assert_failure 1
    [[ "$stderr" == *"out/shapes.vtp: exists (use --force)"* ]]
    [ "$(md5sum out/shapes.vtp)" = "$sum" ]
    run "$SH_BIN/sh-export" -q --resolution 8 --force "$g" -o out
    assert_success
    [ "$(md5sum out/shapes.vtp)" != "$sum" ]
    # a failing renderer leaves no output at all (and no temporary files)
    SH_PYTHON=/bin/false run "$SH_BIN/sh-export" -q --png "$g" -o out2
    assert_failure 1
    assert_output --partial "rendering failed"
    [ ! -e out2 ]
    [ -z "$(ls -A out | grep -v '^shapes.vtp$')" ]
}

@test "sh-export: a grain's closed surface encloses its volume to O(h^2)" {
    g=$BATS_FILE_TMPDIR/g.h5
    V=$("$SH_BIN/sh-info" "$g" | value volume)
    for N in 16 32; do
        run "$SH_BIN/sh-export" -q --resolution $N "$g" -o out$N
        assert_success
        vtp out$N/shapes.vtp > s$N.txt
        cat s$N.txt
        [ "$(value points s$N.txt)" -eq $((N * 2 * N + 2)) ]
        [ "$(value polys s$N.txt)" -eq $((2 * N * 2 * N)) ]
        [ "$(value closed s$N.txt)" -eq 1 ]
        [ "$(value PointData.body_id s$N.txt)" = "0 0 1" ]
    done
    # The mesh is inscribed in the surface on a grid of spacing
    # h = pi/N in theta and phi.  Each facet lies inside the surface by its
    # sagitta, on average R (dtheta^2 + sin^2(theta) dphi^2)/12, so the
    # relative volume deficit is (1 + <sin^2 theta>) h^2 / 4 = 0.417 h^2
    # for a sphere (measured: 0.415 h^2).  A grain's curvature varies (this
    # one: about 1.1 h^2), so allow 2 h^2, and check the O(h^2) rate: the
    # error must fall by 3..5.5 when h is halved.
    e16=$(awk -v v="$(value volume s16.txt)" -v V="$V" 'BEGIN { print (V - v) / V }')
    e32=$(awk -v v="$(value volume s32.txt)" -v V="$V" 'BEGIN { print (V - v) / V }')
    echo "volume $V, relative errors $e16 (N=16) $e32 (N=32)"
    for x in "$e16 16" "$e32 32"; do
        awk -v e="${x% *}" -v N="${x#* }" 'BEGIN { h = 3.14159265358979 / N
            a = e < 0 ? -e : e; exit !(a <= 2 * h * h) }'
    done
    awk -v a="$e16" -v b="$e32" 'BEGIN { r = a / b; exit !(r >= 3 && r <= 5.5) }'
}

@test "sh-export: several shapes side by side, or one file each" {
    g3=$BATS_FILE_TMPDIR/g3.h5
    run "$SH_BIN/sh-export" "$g3" -o out
    assert_success
    assert_output "$g3: 1 file written to out/"
    vtp out/shapes.vtp > s.txt
    [ "$(value PointData.body_id s.txt)" = "0 2 1" ]
    [ "$(value points s.txt)" -eq $((3 * (32 * 64 + 2))) ]
    [ "$(value closed s.txt)" -eq 1 ]
    # side by side: the x ranges do not overlap
    read -r a0 a1 <<<"$(value xrange.0 s.txt)"
    read -r b0 b1 <<<"$(value xrange.1 s.txt)"
    read -r c0 c1 <<<"$(value xrange.2 s.txt)"
    awk -v a="$a1" -v b="$b0" -v c="$b1" -v d="$c0" 'BEGIN { exit !(a < b && c < d) }'
    # each shape's volume is the one sh-info reports (same tolerance and
    # reason as the volume test: 2 h^2 with h = pi/32)
    i=0
    for V in $("$SH_BIN/sh-info" "$g3" | awk -F': ' '$1 == "volume" { print $2 }'); do
        close "$(value volume.$i s.txt)" "$V" 0.0193 || { echo "shape $i"; false; }
        i=$((i + 1))
    done
    [ $i -eq 3 ]
    run "$SH_BIN/sh-export" -q --separate --resolution 8 "$g3" -o sep
    assert_success
    [ "$(ls sep | tr '\n' ' ')" = "shape_0000.vtp shape_0001.vtp shape_0002.vtp " ]
    [ "$(vtp sep/shape_0002.vtp | value PointData.body_id)" = "2 2 1" ]
}

@test "sh-export: scene file -> posed grains, walls and a .pvd" {
    run "$SH_BIN/sh-export" -q "$BATS_FILE_TMPDIR/scene.h5" -o out
    assert_success
    [ "$(ls out | tr '\n' ' ')" = "grains.vtp scene.pvd walls.vtp " ]
    vtp out/grains.vtp > g.txt
    cat g.txt
    [ "$(value points g.txt)" -eq $((2 * 2050)) ]
    [ "$(value closed g.txt)" -eq 1 ]
    [ "$(value PointData.shape_id g.txt)" = "0 1 1" ]
    # bodies at (-0.5, 0, 0) and (0.5, 0, 0): the grid is symmetric, so the
    # vertex mean of an ellipsoid is its centre to rounding
    read -r x y z <<<"$(value centre.0 g.txt)"
    awk -v x="$x" -v y="$y" -v z="$z" 'BEGIN { exit !((x + 0.5)^2 + y^2 + z^2 < 1e-18) }'
    read -r x y z <<<"$(value centre.1 g.txt)"
    awk -v x="$x" -v y="$y" -v z="$z" 'BEGIN { exit !((x - 0.5)^2 + y^2 + z^2 < 1e-18) }'
    # ellipsoid 0.3 x 0.2 x 0.15 m and sphere r = 0.2 m: 4/3 pi a b c, to
    # the O(h^2) tessellation tolerance of the volume test (2 h^2, h = pi/32)
    close "$(value volume.0 g.txt)" 0.0376991118431 0.0193
    close "$(value volume.1 g.txt)" 0.0335103216383 0.0193
    [ "$(value PointData.speed g.txt)" = "1 1 1" ]
    vtp out/walls.vtp > w.txt
    [ "$(value polys w.txt)" -eq 7 ] && [ "$(value points w.txt)" -eq 28 ]
    [ "$(value CellData.wall_id w.txt)" = "0 6 1" ]
    "$PYTHON" - out/walls.vtp <<'EOF'
import sys, numpy as np, xml.etree.ElementTree as ET
p = ET.parse(sys.argv[1]).getroot().find("PolyData/Piece")
x = np.array(p.find("Points/DataArray").text.split(), float).reshape(-1, 3)
assert np.allclose(np.abs(x[:24]), [1, 0.5, 0.5]), x  # the 2 x 1 x 1 m box
# the plane z = -0.5 is drawn as a square in it, centred below the scene's
# centre, larger than the box, counter-clockwise seen from +z (its normal)
sq = x[24:]
assert np.allclose(sq[:, 2], -0.5) and np.allclose(sq.mean(axis=0)[:2], 0), sq
assert np.abs(sq[:, :2]).min() > 1
n = np.cross(sq[1] - sq[0], sq[2] - sq[0])
assert n[2] > 0 and np.allclose(n[:2], 0), n
EOF
    grep -c '<DataSet ' out/scene.pvd | grep -qx 2
}

@test "sh-export: trajectory -> frames, contacts, .pvd, series.tsv, frame selection" {
    t=$BATS_FILE_TMPDIR/traj.h5
    run "$SH_BIN/sh-export" "$t" -o out
    assert_success
    assert_output "$t: 11 files written to out/"
    for f in 0 1 2 3; do
        [ -f out/grains_000$f.vtp ] && [ -f out/contacts_000$f.vtp ]
    done
    [ -f out/walls.vtp ] && [ -f out/series.tsv ]
    # every file of the collection exists, times are the frames' times
    "$PYTHON" - out/trajectory.pvd <<'EOF'
import os, sys, xml.etree.ElementTree as ET
ds = ET.parse(sys.argv[1]).getroot().findall("Collection/DataSet")
assert len(ds) == 12, len(ds)
for d in ds:
    assert os.path.exists(os.path.join(os.path.dirname(sys.argv[1]), d.get("file"))), d.get("file")
times = sorted({float(d.get("timestep")) for d in ds})
assert len(times) == 4 and all(abs(a - b) < 1e-12 for a, b in zip(times, [0, .1, .2, .3])), times
assert {d.get("name") for d in ds} == {"grains", "walls", "contacts"}
EOF
    # frame 3 (t = 0.3 s): body 0 at x = -0.5 + t, rotated by 2 t about z;
    # body 1 by 3 t
    vtp out/grains_0003.vtp > g.txt
    read -r x y z <<<"$(value centre.0 g.txt)"
    awk -v x="$x" 'BEGIN { exit !((x + 0.2)^2 < 1e-18) }'
    [ "$(value rotation_angle.0 g.txt)" = "0.6 0.6" ]
    [ "$(value rotation_angle.1 g.txt)" = "0.9 0.9" ]
    [ "$(value closed g.txt)" -eq 1 ]
    # contacts of frame 2: two, body-body and body-wall, with their data
    vtp out/contacts_0002.vtp > c.txt
    cat c.txt
    [ "$(value points c.txt)" -eq 2 ] && [ "$(value verts c.txt)" -eq 2 ]
    [ "$(value PointData.body_b c.txt)" = "-2 1 1" ]
    [ "$(value PointData.normal_force c.txt)" = "5 10 1" ]
    [ "$(value PointData.force c.txt | cut -d' ' -f3)" = 3 ]
    vtp out/contacts_0000.vtp > c0.txt
    [ "$(value points c0.txt)" -eq 0 ] && [ "$(value PointData.force c0.txt)" = "empty 3" ]
    # series.tsv: header and one row per frame
    [ "$(wc -l < out/series.tsv)" -eq 5 ]
    [ "$(head -1 out/series.tsv | cut -f3,4,10)" = "$(printf 'time\tkinetic\tn_contacts')" ]
    [ "$(awk -F'\t' 'NR == 5 { print $4, $10, $16 }' out/series.tsv)" = "7 3 3" ]
    # selection: --frames A:B inclusive, --every K
    run "$SH_BIN/sh-export" -q --frames 1:2 "$t" -o sel
    assert_success
    [ "$(ls sel/grains_* | xargs -n1 basename | tr '\n' ' ')" = "grains_0001.vtp grains_0002.vtp " ]
    run "$SH_BIN/sh-export" -q --frames 1: --every 2 --resolution 4 "$t" -o sel2
    assert_success
    [ "$(ls sel2/grains_* | xargs -n1 basename | tr '\n' ' ')" = "grains_0001.vtp grains_0003.vtp " ]
    [ "$(grep -c '<DataSet ' sel2/trajectory.pvd)" -eq 6 ]
    [ "$(vtp sel2/grains_0001.vtp | value points)" -eq $((2 * (4 * 8 + 2))) ]
}

@test "sh-export --png renders non-blank pictures; --plots draws the series" {
    # (a shape file's PNG is checked in the export-example.sh test)
    run "$SH_BIN/sh-export" -q --png --plots --color speed --frames 3 --resolution 12 \
        "$BATS_FILE_TMPDIR/traj.h5" -o tout
    assert_success
    not_blank tout/grains_0003.png tout/energy.png tout/contacts.png
    [ ! -e tout/grains_0000.png ]
    [ -z "$(ls -A tout | grep -i tmp)" ]
}

@test "sh_render.py: TSV histograms; bad input exits 1" {
    r=$REPO_ROOT/python/sh_render.py
    printf 'first_order\tsecond_order\n' > it.tsv
    for i in $(seq 1 200); do
        printf '%d\t%d\n' $((11 + i % 35)) $((3 + (i * 7) % 41)) >> it.tsv
    done
    # (line plots and batch files are exercised by sh-export --plots)
    run "$PYTHON" "$r" hist it.tsv hist.png --title "closest-point iterations"
    assert_success
    not_blank hist.png
    run "$PYTHON" "$r" hist it.tsv bad.png --col nosuch
    assert_failure 1
    assert_output --partial "no numeric column 'nosuch'"
    [ ! -e bad.png ]
    run "$PYTHON" "$r" hist it.tsv
    assert_failure 2
    run "$PYTHON" "$r" render nosuch.vtp x.png
    assert_failure 1
    assert_output --partial "nosuch.vtp"
}

@test "pipelines/export-example.sh (the EXAMPLES of sh-export(1)) runs" {
    run "$REPO_ROOT/pipelines/export-example.sh" ex
    assert_success
    [ -s ex/grain/shapes.vtp ]
    not_blank ex/grain/shapes.png
    [ -s ex/grains/shape_0001.vtp ]
    assert_output --partial "files written to"
}
