#!/usr/bin/env bats
# sh-pack: build scenes; sh-info on scenes.

load helpers

setup_file() {
    "$SH_BIN/sh-fit" -q -N 8 "$G20001" "$G20002" -o "$BATS_FILE_TMPDIR/g.h5"
}

@test "sh-pack --help and --version" {
    run --separate-stderr "$SH_BIN/sh-pack" --help
    assert_success
    assert_output --partial "Usage: sh-pack"
    assert_output --partial "--hourglass"
    [ -z "$stderr" ]
    run "$SH_BIN/sh-pack" --version
    assert_success
    assert_output --regexp '^sh-pack \(shdda\) [0-9]+\.[0-9]+'
}

@test "sh-pack: bad option, no output, no region exit 2" {
    run "$SH_BIN/sh-pack" --bogus
    assert_failure 2
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5"
    assert_failure 2
    assert_output --partial "no output file"
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" -n 5 -o s.h5
    assert_failure 2
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --box 1,1 -n 5 -o s.h5
    assert_failure 2
    assert_only_files
}

@test "sh-pack: missing and corrupt shape files exit 1, no output" {
    run --separate-stderr "$SH_BIN/sh-pack" nosuch.h5 --box 5,5,5 -n 2 -o s.h5
    assert_failure 1
    [[ "$stderr" == "sh-pack: nosuch.h5: "* ]]
    head -c 3000 /dev/urandom > junk.h5
    run --separate-stderr "$SH_BIN/sh-pack" junk.h5 --box 5,5,5 -n 2 -o s.h5
    assert_failure 1
    [[ "$stderr" == "sh-pack: junk.h5: not an HDF5 file"* ]]
    assert_only_files junk.h5
}

@test "sh-pack: RSA scene round trip through sh-info and h5py" {
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --esd 1 --box 6,6,6 -n 20 \
        --wall-box 6.2,6.2,6.2 --open-top --dt 0.001 --steps 10 \
        --gravity 0,0,-9.81 --seed 4 -o s.h5
    assert_success
    assert_output --partial "20 bodies"
    run --separate-stderr "$SH_BIN/sh-info" s.h5
    assert_success
    assert_line "kind: scene"
    assert_line "bodies: 20"
    assert_line "walls: 5"
    assert_line "gravity: 0 0 -9.81"
    f=$(value solid_fraction <<<"$output")
    # 20 grains of ESD 1 m (pi/6 m^3 each) in 216 m^3
    # (printed to 10 digits)
    close "$f" "$(awk 'BEGIN { printf "%.15g", 20 * 3.14159265358979 / 6 / 216 }')" 1e-8
    "$PYTHON" -c '
import h5py, numpy as np, sys
with h5py.File(sys.argv[1], "r") as f:
    assert f.attrs["format"] == "shdda-scene" and f.attrs["length_unit"] == "m"
    b = f["bodies"]
    q = b["quaternion"][()]
    assert q.shape == (20, 4) and np.allclose((q * q).sum(1), 1, atol=1e-12)
    p = b["position"][()]
    assert (abs(p) < 3).all()
    assert f["walls/kind"].shape == (5,) and f["run"].attrs["dt"] == 0.001
' s.h5
    # the same seed gives the same file contents
    run "$SH_BIN/sh-pack" -q "$BATS_FILE_TMPDIR/g.h5" --esd 1 --box 6,6,6 -n 20 \
        --wall-box 6.2,6.2,6.2 --open-top --dt 0.001 --steps 10 \
        --gravity 0,0,-9.81 --seed 4 -o s2.h5
    assert_success
    "$PYTHON" -c '
import h5py, numpy as np, sys
a, b = (h5py.File(x, "r")["bodies/position"][()] for x in sys.argv[1:3])
assert np.array_equal(a, b)
' s.h5 s2.h5
}

@test "sh-pack --solver: pgs and apgd name the cone method in the scene; sh-dda runs them" {
    for m in pgs apgd; do
        run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --esd 1 --box 4,4,4 -n 3 \
            --dt 0.001 --steps 5 --seed 1 --solver $m -o $m.h5
        assert_success
        run "$SH_BIN/sh-info" $m.h5
        assert_line "solver: $m"
        run "$SH_BIN/sh-dda" -q $m.h5 -o t$m.h5
        assert_success
    done
    run --separate-stderr "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --esd 1 --box 4,4,4 -n 3 \
        --solver nsgs -o x.h5
    assert_failure 2
    [[ "$stderr" == *"--solver: cone, pgs, apgd or paper (nsgs)"* ]]
    assert_only_files pgs.h5 apgd.h5 tpgs.h5 tapgd.h5
}

@test "sh-pack: refuses to overwrite without --force" {
    printf '0 0 0\n' > p.tsv
    run "$SH_BIN/sh-pack" -q "$BATS_FILE_TMPDIR/g.h5" --positions p.tsv -o s.h5
    assert_success
    run --separate-stderr "$SH_BIN/sh-pack" -q "$BATS_FILE_TMPDIR/g.h5" --positions p.tsv -o s.h5
    assert_failure 1
    [ "$stderr" = "sh-pack: s.h5: exists (use --force)" ]
    run "$SH_BIN/sh-pack" -q --force "$BATS_FILE_TMPDIR/g.h5" --positions p.tsv -o s.h5
    assert_success
}

@test "sh-pack: bad input gets clear errors and no output file" {
    g=$BATS_FILE_TMPDIR/g.h5
    printf '0 0 0\n0.2 0 0\n' > over.tsv
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --positions over.tsv -o s.h5
    assert_failure 1
    [[ "$stderr" == *"grain 1"*"overlaps body 0"* ]]
    printf '5 0 0\n' > out.tsv
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --positions out.tsv --wall-box 2,2,2 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"wall"* ]]
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --esd -1 --box 5,5,5 -n 3 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"-1"*"not positive"* ]]
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --shape nosuch --box 5,5,5 -n 3 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"nosuch"*"Ottawa-sand-anm-20001"* ]]
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --esd 1 --box 3,3,3 --fraction 0.8 \
        --max-attempts 100 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"placed"*"solid fraction"* ]]
    printf '0 0 nan\n' > nan.tsv
    run "$SH_BIN/sh-pack" "$g" --positions nan.tsv -o s.h5
    assert_failure 1
    assert_only_files over.tsv out.tsv nan.tsv
}

@test "sh-info: a corrupt scene file exits 1" {
    "$PYTHON" -c '
import h5py, sys
with h5py.File(sys.argv[1], "w") as f:
    f.attrs["format"] = "shdda-scene"
    f.attrs["format_version"] = 1
    f.attrs["length_unit"] = "mm"
' bad.h5
    run --separate-stderr "$SH_BIN/sh-info" bad.h5
    assert_failure 1
    [[ "$stderr" == *"bad.h5"*"metres"* ]]
}

@test "pipelines/paper-5.2-scene.sh and paper-5.3-scene.sh build their scenes" {
    run "$REPO_ROOT/pipelines/paper-5.2-scene.sh" o52
    assert_success
    assert_line "bodies: 2"
    assert_line "walls: 6"
    assert_line "n_steps: 1000"
    assert_line "gravity: none"
    run "$REPO_ROOT/pipelines/paper-5.3-scene.sh" o53 20
    assert_success
    assert_line "bodies: 20"
    assert_line "walls: 4"
    assert_line "n_steps: 2000"
    assert_line "gravity: 0 0 -9.81"
}

@test "sh-pack --generate: real-like shapes stored in the scene, same at any --threads" {
    like="--like $SAMPLES/Ottawa-sand-anm-20001.dat --like $SAMPLES/Ottawa-sand-anm-20002.dat --like $SAMPLES/Ottawa-sand-anm-20013.dat"
    # shellcheck disable=SC2086
    run "$SH_BIN/sh-pack" --generate 4 $like --generate-degree 8 --seed 9 \
        --esd 1 --box 5,5,5 -n 8 --threads 1 -o t1.h5
    assert_success
    assert_output --partial "8 bodies (8 new), 4 shapes"
    # shellcheck disable=SC2086
    run "$SH_BIN/sh-pack" -q --generate 4 $like --generate-degree 8 --seed 9 \
        --esd 1 --box 5,5,5 -n 8 --threads 2 -o t2.h5
    assert_success
    "$PYTHON" -c '
import h5py, numpy as np, sys
a, b = (h5py.File(x, "r") for x in sys.argv[1:3])
names = [a["shapes"][str(i)].attrs["name"] for i in range(4)]
names = [n.decode() if isinstance(n, bytes) else n for n in names]
assert names == ["gen-9-0", "gen-9-1", "gen-9-2", "gen-9-3"], names
for i in range(4):
    ca, cb = a["shapes"][str(i)]["coef"][()], b["shapes"][str(i)]["coef"][()]
    assert ca.shape == (3, 100) and np.array_equal(ca, cb)   # degree 9
assert np.array_equal(a["bodies/position"][()], b["bodies/position"][()])
' t1.h5 t2.h5
    # another seed: other shapes
    # shellcheck disable=SC2086
    "$SH_BIN/sh-pack" -q --generate 4 $like --generate-degree 8 --seed 10 \
        --esd 1 --box 5,5,5 -n 8 -o t3.h5
    "$PYTHON" -c '
import h5py, numpy as np, sys
a, b = (h5py.File(x, "r") for x in sys.argv[1:3])
assert not np.array_equal(a["shapes/0/coef"][()], b["shapes/0/coef"][()])
' t1.h5 t3.h5
}

@test "sh-pack --generate: bad usage exits 2, bad sources exit 1, no output" {
    run "$SH_BIN/sh-pack" --generate 3 --esd 1 --box 5,5,5 -n 3 -o s.h5
    assert_failure 2
    assert_output --partial "--generate needs --like"
    run "$SH_BIN/sh-pack" --like "$G20001" "$BATS_FILE_TMPDIR/g.h5" -o s.h5
    assert_failure 2
    run --separate-stderr "$SH_BIN/sh-pack" --generate 3 --like nosuch.dat \
        --esd 1 --box 5,5,5 -n 3 -o s.h5
    assert_failure 1
    [[ "$stderr" == "sh-pack: nosuch.dat: "* ]]
    run --separate-stderr "$SH_BIN/sh-pack" --generate 3 --like "$G20001" \
        --generate-degree 40 --esd 1 --box 5,5,5 -n 3 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"Ottawa-sand-anm-20001.dat"* ]]
    assert_only_files
}

@test "pipelines/real-like-grains.sh builds its scene" {
    run "$REPO_ROOT/pipelines/real-like-grains.sh" orl 5 12
    assert_success
    assert_line "shapes: 5"
    assert_line "bodies: 12"
}

@test "sh-pack --wall-mesh: a triangle mesh (via the meshio helper) becomes triangle walls" {
    # open-top box [-2,2]^2 x [0,4] as 10 triangles, normals inwards
    "$PYTHON" -c '
import meshio, numpy as np
v = np.array([[x, y, z] for z in (0, 4) for y in (-2, 2) for x in (-2, 2)], float)
quads = [(0, 1, 3, 2), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
tris = []
for q in quads:
    for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3])):
        a, b, c = v[list(t)]
        n = np.cross(b - a, c - a)
        if np.dot(n, np.array([0, 0, 2.0]) - (a + b + c) / 3) < 0:
            t = (t[0], t[2], t[1])
        tris.append(t)
meshio.write("box.vtu", meshio.Mesh(v, [("triangle", np.array(tris))]))
'
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --esd 0.8 --box 3.6,3.6,3.6,0,0,2 \
        -n 10 --wall-mesh box.vtu --seed 2 -o s.h5
    assert_success
    assert_output --partial "10 bodies"
    run "$SH_BIN/sh-info" s.h5
    assert_line "walls: 10"
    assert_line --regexp '^wall_group_0: mesh box.vtu, 10 triangles \(10 primitives, fixed\)$'
    # the same mesh flipped: a grain at the centre is behind the walls
    printf '0 0 2\n' > p.tsv
    run --separate-stderr "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --esd 0.8 \
        --positions p.tsv --wall-mesh box.vtu --flip-mesh -o f.h5
    assert_failure 1
    [[ "$stderr" == *"is outside wall"*"mesh box.vtu, 10 triangles, flipped"* ]]
    # the mesh walls hold grains in sh-dda: 10 grains dropped from up to 3.8 m
    # settle on the mesh floor inside the mesh box (1 s; they land by 0.8 s)
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --esd 0.8 --box 3.6,3.6,3.6,0,0,2 \
        -n 10 --wall-mesh box.vtu --seed 2 --gravity 0,0,-9.81 --dt 0.001 --steps 1000 -o d.h5
    assert_success
    run "$SH_BIN/sh-dda" -q d.h5 -o t.h5
    assert_success
    run "$PYTHON" - <<'PY'
import h5py, numpy as np
f = h5py.File("t.h5", "r")
pos = f["frames/pos"][()][-1]
# centroids inside the 4 x 4 box and above the floor by at least the
# smallest grain's inner radius (~0.25 m at ESD 0.8): nothing fell through
assert np.all(np.abs(pos[:, :2]) < 2) and np.all(pos[:, 2] > 0.15), pos
# all came down from their drop heights (>= 0.6 m above their rest)
assert pos[:, 2].max() < 1.6, pos[:, 2].max()
print("ok")
PY
    assert_output "ok"
    run --separate-stderr "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --wall-mesh nosuch.vtu -o n.h5
    assert_failure 1
    [[ "$stderr" == "sh-pack: nosuch.vtu: "* ]]
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --flip-mesh -o n.h5
    assert_failure 2
    assert_only_files box.vtu s.h5 p.tsv d.h5 t.h5
}

@test "sh-pack: size distributions (uniform, lognormal, sieve), uniform orientations, a cylinder region and a moving wall" {
    g=$BATS_FILE_TMPDIR/g.h5
    # uniform diameters in [0.8, 1.2] m: 40 draws, the mean's standard error
    # is 0.4/sqrt(12)/sqrt(40) = 0.018, so |mean - 1| < 0.1 is > 5 sigma
    run "$SH_BIN/sh-pack" -q "$g" --uniform 0.8,1.2 --box 20,20,20 -n 40 --seed 3 -o u.h5
    assert_success
    # lognormal, median 1 m, sigma 0.2, truncated to [0.6, 1.6]: 60 draws,
    # standard error of mean(ln d) 0.2/sqrt(60) = 0.026, bar 0.13 (5 sigma)
    run "$SH_BIN/sh-pack" -q "$g" --lognormal 1,0.2,0.6,1.6 --box 20,20,20 -n 60 --seed 3 -o l.h5
    assert_success
    # a sieve curve by mass between 0.2 and 0.8 mm in a cylinder of radius
    # 10 mm and height 20 mm, in a box whose walls move down at 0.1 m/s
    printf '0.0002 0\n0.0004 0.3\n0.0008 1.0\n' > sieve.tsv
    run "$SH_BIN/sh-pack" -q "$g" --sieve sieve.tsv --cylinder 0.01,0.02 -n 400 \
        --wall-box 0.03,0.03,0.03,0,0,0.015 --wall-velocity 0,0,-0.1 --seed 3 -o c.h5
    assert_success
    "$PYTHON" -c '
import h5py, numpy as np, sys
def esd(path):
    with h5py.File(path, "r") as f:
        b = f["bodies"]
        e = np.array([f["shapes/%d/mass/esd" % s][()] for s in b["shape"][()]]).ravel()
        return e * b["scale"][()], b["position"][()], f
u, _, _ = esd("u.h5")
assert u.min() >= 0.8 - 1e-12 and u.max() <= 1.2 + 1e-12 and abs(u.mean() - 1) < 0.1, u
assert np.ptp(u) > 0.2, u
l, _, _ = esd("l.h5")
assert l.min() >= 0.6 - 1e-12 and l.max() <= 1.6 + 1e-12 and abs(np.log(l).mean()) < 0.13, l
c, p, _ = esd("c.h5")
assert c.min() >= 0.0002 - 1e-15 and c.max() <= 0.0008 + 1e-15, c
# mass fraction passing 0.4 mm: the curve says 0.3; over 5 seeds of 400
# grains it measured 0.24-0.31 (sd ~0.025, a ratio of sums dominated by
# the few large grains), so 0.3 +- 0.1 is 4 sd
w = c ** 3
assert abs(w[c <= 0.0004].sum() / w.sum() - 0.3) < 0.1, w[c <= 0.0004].sum() / w.sum()
# centres inside the cylinder (axis +z through the origin, bottom at z = 0)
assert (np.hypot(p[:, 0], p[:, 1]) <= 0.01).all() and (p[:, 2] >= 0).all() and (p[:, 2] <= 0.02).all()
with h5py.File("c.h5", "r") as f:
    # --orient random (the default) is uniform on SO(3): for 400 Haar
    # quaternions E[w^2] = 1/4 (sd of the mean 0.0125), and the rotated
    # z axis is uniform on the sphere: E[z] = 0 (sd 0.029), E[z^2] = 1/3
    # (sd 0.015); the bars are 5 sd
    q = f["bodies/quaternion"][()]
    w, x, y, z = q.T
    zz = 1 - 2 * (x * x + y * y)      # z component of R e_z
    assert abs((w * w).mean() - 0.25) < 0.0625 and abs(zz.mean()) < 0.15 and abs((zz * zz).mean() - 1 / 3) < 0.075, \
        ((w * w).mean(), zz.mean(), (zz * zz).mean())
    v, m = f["walls/velocity"][()], f["walls/motion"][()]
    assert v.shape == (6, 3) and np.allclose(v, [0, 0, -0.1]) and (m == 2).all(), (v, m)
'
}

@test "sh-pack --lattice --jitter: each centre within the jitter of its lattice node, spread as a uniform draw" {
    g=$BATS_FILE_TMPDIR/g.h5
    # 125 grains of 0.2 m on a lattice in a 30 m box (6 nodes per axis, about
    # 6 m apart): far apart, so a grain off the box faces takes its first
    # try (grains on a face may be retried and nudged inwards: not checked)
    run "$SH_BIN/sh-pack" -q "$g" --esd 0.2 --box 30,30,30 --lattice -n 125 --seed 5 -o j0.h5
    assert_success
    run "$SH_BIN/sh-pack" -q "$g" --esd 0.2 --box 30,30,30 --lattice -n 125 --jitter 0.3 --seed 5 -o j3.h5
    assert_success
    "$PYTHON" -c '
import h5py, numpy as np
p0 = h5py.File("j0.h5", "r")["bodies/position"][()]
p3 = h5py.File("j3.h5", "r")["bodies/position"][()]
assert p0.shape == p3.shape == (125, 3), (p0.shape, p3.shape)
inner = (np.abs(p0) < 12).all(axis=1)      # off the faces at +-14.9 m
assert inner.sum() >= 30, inner.sum()
# without jitter the inner centres are lattice nodes: equal steps per axis
sp = []
for d in range(3):
    v = np.unique(np.round(p0[inner, d], 9))
    assert len(v) >= 2 and np.allclose(np.diff(v), np.diff(v)[0]), v
    sp.append(np.diff(v)[0])
a = min(sp)
# with jitter 0.3: per axis uniform in +-0.3 a about the node
e = (p3 - p0)[inner]
assert np.abs(e).max() <= 0.3 * a + 1e-9, (np.abs(e).max(), a)
# n = 3 x (>= 30) uniform draws on [-0.3 a, 0.3 a]: sd 0.3 a / sqrt(3); the
# sample sd has a relative sd of sqrt(0.8 / (4 n)) <= 4.7 %, so +-25 % is
# more than 5 sd; the mean has sd <= 0.019 a, bar 0.1 a (5 sd)
s0 = 0.3 * a / np.sqrt(3)
assert abs(e.std() / s0 - 1) < 0.25 and abs(e.mean()) < 0.1 * a, (e.std(), s0, e.mean(), a)
'
    run "$SH_BIN/sh-pack" -q "$g" --esd 0.2 --box 30,30,30 --lattice -n 27 --jitter 0.6 -o bad.h5
    assert_failure
    [ ! -e bad.h5 ]
}
