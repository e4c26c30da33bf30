#!/usr/bin/env bats
# sh-fit on real-grain inputs: meshes (native and meshio), voxel images
# (TIFF, raw, HDF5), point clouds; the hard cases; reports; the pipeline.
load helpers

# grain.stl / grain.ply / grain.obj: the fitted surface of grain 20001
mkgrain() {
    "$SH_BIN/sh-fit" -q -N 9 "$G20001" -o ref.h5 --mesh-out grain.stl
}

# balls.tif / balls.raw / balls.h5: two spheres (radius 9 voxels) joined by a
# contact bar, plus a speck; 48 x 28 x 28 uint8 (0/255)
mkballs() {
    "$PYTHON" - <<'PY'
import numpy as np, struct, h5py
nz, ny, nx = 28, 28, 48
z, y, x = np.mgrid[0:nz, 0:ny, 0:nx].astype(float)
img = np.zeros((nz, ny, nx), np.uint8)
for cx in (13.5, 34.5):
    img[(x - cx)**2 + (y - 13.5)**2 + (z - 13.5)**2 < 81] = 255
img[12:15, 12:15, 13:35] = 255          # contact bar
img[2, 2, 2] = 255                       # speck
img.tofile("balls.raw")
with h5py.File("balls.h5", "w") as f:
    f["image"] = img
def tiff(path, vol):
    pages, h, w = vol.shape
    out = bytearray(b"II*\0" + struct.pack("<I", 8))
    off = 8
    for p in range(pages):
        data = off + 2 + 12 * 9 + 4
        nxt = data + h * w if p + 1 < pages else 0
        ent = [(256, 4, w), (257, 4, h), (258, 3, 8), (259, 3, 1), (262, 3, 1),
               (273, 4, data), (277, 3, 1), (278, 4, h), (279, 4, h * w)]
        out += struct.pack("<H", len(ent))
        for t, ty, v in ent:
            out += struct.pack("<HHI", t, ty, 1) + (struct.pack("<HH", v, 0) if ty == 3 else struct.pack("<I", v))
        out += struct.pack("<I", nxt) + vol[p].tobytes()
        off = data + h * w
    open(path, "wb").write(bytes(out))
tiff("balls.tif", img)
tiff("empty.tif", np.zeros((8, 8, 8), np.uint8))
PY
}

@test "sh-fit mesh: STL native, PLY/OBJ/VTK via meshio, same surface" {
    mkgrain
    "$PYTHON" "$REPO_ROOT/python/sh_mesh_helper.py" read grain.stl > /dev/null
    for f in grain.ply grain.obj grain.vtk; do
        "$PYTHON" -c 'import meshio, sys; m = meshio.read("grain.stl"); meshio.write(sys.argv[1], m)' "$f"
    done
    run "$SH_BIN/sh-fit" grain.stl -o s.h5
    assert_success
    [[ "$output" == "grain: degree 15 (mesh, normal), RMS "* ]]
    run "$SH_BIN/sh-fit" -q grain.ply -o p.h5 --meshio
    assert_success
    run "$SH_BIN/sh-fit" -q grain.obj -o o.h5 --meshio
    assert_success
    run "$SH_BIN/sh-fit" -q grain.vtk -o v.h5
    assert_success
    # same coefficients: STL is float32, the others hold its values exactly
    run "$PYTHON" - <<'PY'
import h5py, numpy as np
c = [h5py.File(f, "r")["shapes/0/coef"][()] for f in ("s.h5", "p.h5", "o.h5", "v.h5")]
s = np.abs(c[0]).max()
for x in c[1:]:
    assert np.abs(x - c[0]).max() <= 1e-6 * s, np.abs(x - c[0]).max() / s
g = h5py.File("s.h5", "r")["shapes/0/fit"].attrs
assert g["input_kind"] in ("mesh", b"mesh") and int(g["degree"]) == 15
assert float(g["rms_rel"]) < 2e-3 and abs(float(g["volume_error"])) < 2e-3
print("ok")
PY
    assert_output "ok"
}

@test "sh-fit mesh: same coefficients at any BLAS and OpenMP thread count" {
    # the normal equations go through the system BLAS (dsyrk); a threaded
    # OpenBLAS would sum in a thread-dependent order, so sh_init makes it
    # serial: the outputs must agree bit for bit, not just to rounding
    mkgrain
    OPENBLAS_NUM_THREADS=1 "$SH_BIN/sh-fit" -q grain.stl -o a.h5 --threads 1
    OPENBLAS_NUM_THREADS=2 "$SH_BIN/sh-fit" -q grain.stl -o b.h5 --threads 2
    OPENBLAS_NUM_THREADS=2 "$SH_BIN/sh-fit" -q grain.stl -o c.h5 --method qr
    OPENBLAS_NUM_THREADS=1 "$SH_BIN/sh-fit" -q grain.stl -o d.h5 --method qr
    run "$PYTHON" - <<'PY'
import h5py, numpy as np
c = [h5py.File(f, "r")["shapes/0/coef"][()] for f in ("a.h5", "b.h5", "c.h5", "d.h5")]
assert np.array_equal(c[0], c[1]), "normal equations differ with threads"
assert np.array_equal(c[2], c[3]), "QR differs with threads"
# normal equations and QR solve the same problem; the mesh fit's condition
# number is O(10) so they agree to ~1e-13 of the coefficient scale
assert np.abs(c[0] - c[2]).max() <= 1e-10 * np.abs(c[0]).max()
print("ok")
PY
    assert_output "ok"
}

@test "sh-fit voxels: TIFF --all separates touching grains, drops the speck" {
    mkballs
    run --separate-stderr "$SH_BIN/sh-fit" balls.tif --all -o g.h5 --report r.tsv
    assert_success
    [ "${#lines[@]}" -eq 2 ]
    [[ "${lines[0]}" == "balls-1: degree 15 (voxels, normal)"* ]]
    [[ "$stderr" == *"split from a component of 2 touching grains"* ]]
    [[ "$stderr" == *"dropped 1 speck"* ]]
    # each part about one ball: 4/3 pi 9^3 = 3054 voxels (within 15 %: the
    # cut through the bar)
    awk -F'\t' 'NR > 1 { v = $14; if (v < 0.85 * 3054 || v > 1.15 * 3054) exit 1 }' r.tsv
    [ "$(awk -F'\t' 'NR > 1' r.tsv | wc -l)" -eq 2 ]
    run --separate-stderr "$SH_BIN/sh-fit" balls.tif --all --no-split -o n.h5
    [[ "$status" -ne 0 || "$stderr" == *warning* ]]
}

@test "sh-fit voxels: raw (--dims --type) and HDF5 give the TIFF's result" {
    mkballs
    "$SH_BIN/sh-fit" -q balls.tif -o t.h5 --report t.tsv
    "$SH_BIN/sh-fit" -q balls.raw --dims 48,28,28 --type uint8 -o r.h5 --report r.tsv
    "$SH_BIN/sh-fit" -q balls.h5 --dataset image -o h.h5 --report h.tsv
    [ "$(cut -f14 t.tsv)" = "$(cut -f14 r.tsv)" ]
    [ "$(cut -f14 t.tsv)" = "$(cut -f14 h.tsv)" ]
    run "$SH_BIN/sh-fit" balls.raw --dims 48,28,27 -o x.h5
    assert_failure 1
    assert_output --partial "size"
    run "$SH_BIN/sh-fit" balls.raw -o x.h5
    assert_failure 2
}

@test "sh-fit voxels: grey image, partial-volume level against the threshold level" {
    # a ball of radius 8 voxels, 3x3x3 box-blurred into 20..220, as HDF5
    "$PYTHON" - <<'PY'
import numpy as np, h5py
n = 26
z, y, x = np.mgrid[0:n, 0:n, 0:n].astype(float)
b = ((x - 12.7)**2 + (y - 13.1)**2 + (z - 12.9)**2 < 64).astype(float)
g = np.zeros_like(b)
for dz in (-1, 0, 1):
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            g += np.roll(np.roll(np.roll(b, dz, 0), dy, 1), dx, 2)
with h5py.File("grey.h5", "w") as f:
    f["image"] = (20 + 200 * g / 27).astype(np.float32)
    f["image"].attrs["voxels"] = b.sum()
PY
    # --threshold 120: the 50 % level between the plateaus (Otsu would pick
    # its own, and the threshold-level volume depends on it)
    run --separate-stderr "$SH_BIN/sh-fit" -v grey.h5 -o pv.h5 --threshold 120
    assert_success
    [[ "$stderr" == *"grey levels: background 20, grain 220"* ]]
    run "$SH_BIN/sh-fit" -q grey.h5 -o th.h5 --grey-level threshold --threshold 120
    assert_success
    run --separate-stderr "$SH_BIN/sh-fit" grey.h5 -o x.h5 --grey-level mean
    assert_failure 2
    [[ "$stderr" == *"--grey-level: volume or threshold (mean)"* ]]
    # the blur preserves the sum, so the partial-volume level recovers the
    # voxel-count volume to the fit's own error (0.5 % at r = 8 voxels;
    # measured -0.005 %); the threshold level moves inward by ~ sigma^2 / r
    # = (2/3) / 8 voxel, i.e. 3 sigma^2 / r^2 = -3 % in volume to first
    # order (measured -4.5 %): between -2.5 % and -6 %
    run "$PYTHON" - <<'PY'
import h5py
v0 = float(h5py.File("grey.h5", "r")["image"].attrs["voxels"])
pv = float(h5py.File("pv.h5", "r")["shapes/0/mass/volume"][()]) / v0 - 1
th = float(h5py.File("th.h5", "r")["shapes/0/mass/volume"][()]) / v0 - 1
assert abs(pv) < 0.005, pv
assert -0.06 < th < -0.025, th
print("ok %.4f %.4f" % (pv, th))
PY
    assert_output --partial "ok"
}

@test "sh-fit voxels: a 5x5x5 internal void is filled at 6-, 18- and 26-connectivity" {
    # the background is labelled with the complementary connectivity (26 for
    # 6, else 6), so a closed cavity never leaks into the outside
    "$PYTHON" - <<'PY'
import numpy as np, h5py
n = 30
z, y, x = np.mgrid[0:n, 0:n, 0:n].astype(float)
b = ((x - 14.5)**2 + (y - 14.5)**2 + (z - 14.5)**2 < 100).astype(np.uint8) * 255
b[12:17, 12:17, 12:17] = 0
with h5py.File("void.h5", "w") as f:
    f["image"] = b
PY
    for c in 6 18 26; do
        run --separate-stderr "$SH_BIN/sh-fit" void.h5 -o v$c.h5 --connectivity $c
        assert_success
        [[ "$stderr" == *"filled 1 internal void (125 voxels)"* ]]
    done
}

@test "sh-fit voxels: salt-and-pepper noise and a grain cut by the image border" {
    # noisy.h5: a ball of radius 10 voxels with 2 % of the voxels flipped;
    # cut.h5: the same ball shifted so 3 voxels of it lie outside the image
    "$PYTHON" - <<'PY'
import numpy as np, h5py
n = 30
z, y, x = np.mgrid[0:n, 0:n, 0:n].astype(float)
b = ((x - 14.5)**2 + (y - 14.5)**2 + (z - 14.5)**2 < 100).astype(np.uint8)
rng = np.random.default_rng(7)
flip = rng.random(b.shape) < 0.02
noisy = np.where(flip, 1 - b, b).astype(np.uint8) * 255
c = ((x - 7.5)**2 + (y - 14.5)**2 + (z - 14.5)**2 < 100).astype(np.uint8) * 255
with h5py.File("noisy.h5", "w") as f:
    f["image"] = noisy
    f["image"].attrs["voxels"] = b.sum()
with h5py.File("cut.h5", "w") as f:
    f["image"] = c
PY
    run --separate-stderr "$SH_BIN/sh-fit" noisy.h5 -o n.h5
    assert_success
    [[ "$stderr" == *"dropped "*" speck"* ]]
    [[ "$stderr" == *"filled "*" internal void"* ]]
    run --separate-stderr "$SH_BIN/sh-fit" cut.h5 -o c.h5
    assert_success
    [[ "$stderr" == *"grain reaches the image border"* ]]
    # noise: the specks go, the pepper inside is filled, and the salt on the
    # surface adds/removes ~ 2 % of the ~1300 surface voxels either way
    # (net ~ 0): the volume stays within 1 % of the clean ball's voxel count
    run "$PYTHON" - <<'PY'
import h5py
v0 = float(h5py.File("noisy.h5", "r")["image"].attrs["voxels"])
v = float(h5py.File("n.h5", "r")["shapes/0/mass/volume"][()])
assert abs(v / v0 - 1) < 0.01, v / v0 - 1
g = h5py.File("c.h5", "r")["shapes/0/fit"].attrs
assert int(g["touches_border"]) == 1
print("ok")
PY
    assert_output "ok"
}

@test "sh-fit voxels: tiled and compressed TIFFs (LZW, Deflate, PackBits, predictor, big-endian)" {
    # one grey grain image written in seven TIFF layouts by an independent
    # writer (tests/tiff_writer.py); the reader must give the same voxels, so
    # the fits are identical bit for bit to the HDF5 copy's
    "$PYTHON" - "$REPO_ROOT/tests" <<'PY'
import sys, numpy as np, h5py
sys.path.insert(0, sys.argv[1])
from tiff_writer import write_tiff
n = 30
z, y, x = np.mgrid[0:n, 0:n - 3, 0:n + 7].astype(float)
r = np.sqrt((x - 18.2)**2 / 1.3 + (y - 13.1)**2 + (z - 14.6)**2)
g8 = np.clip(20 + 200 / (1 + np.exp(2.5 * (r - 9))), 0, 255).astype(np.uint8)
g16 = g8.astype(np.uint16) * 257
with h5py.File("g8.h5", "w") as f: f["image"] = g8
with h5py.File("g16.h5", "w") as f: f["image"] = g16
write_tiff("strips.tif", g8, rows=4)
write_tiff("tiles.tif", g8, tile=(16, 16))
write_tiff("lzw.tif", g8, rows=5, comp=5, pred=2)
write_tiff("lzwtiles16be.tif", g16, tile=(16, 32), comp=5, pred=2, big=True)
write_tiff("deflate.tif", g16, rows=7, comp=8, pred=2)
write_tiff("deflatetiles.tif", g8, tile=(32, 16), comp=8)
write_tiff("packbits.tif", g8, comp=32773)
# 96 x 96 pages of noise around a ball, one LZW strip per page: the code
# table fills (4094 entries) and is cleared several times per page
z, y, x = np.mgrid[0:24, 0:96, 0:96].astype(float)
rng = np.random.default_rng(3)
big = (rng.integers(0, 40, x.shape) + 180 * ((x - 47)**2 + (y - 51)**2 + (z - 12)**2 < 64)).astype(np.uint8)
with h5py.File("big.h5", "w") as f: f["image"] = big
write_tiff("lzwbig.tif", big, comp=5)
b = bytearray(open("lzw.tif", "rb").read()); b[20:40] = b"\xff" * 20  # inside strip 1
open("badlzw.tif", "wb").write(bytes(b))
PY
    "$SH_BIN/sh-fit" -q g8.h5 -o ref8.h5
    "$SH_BIN/sh-fit" -q g16.h5 -o ref16.h5
    for t in strips tiles lzw deflatetiles packbits; do
        run --separate-stderr "$SH_BIN/sh-fit" -q $t.tif -o $t.h5
        assert_success
    done
    "$SH_BIN/sh-fit" -q big.h5 -o refbig.h5
    run --separate-stderr "$SH_BIN/sh-fit" -q lzwbig.tif -o lzwbig.h5
    assert_success
    for t in lzwtiles16be deflate; do
        run --separate-stderr "$SH_BIN/sh-fit" -q $t.tif -o $t.h5
        assert_success
    done
    run "$PYTHON" - <<'PY'
import h5py, numpy as np
c = lambda f: h5py.File(f, "r")["shapes/0/coef"][()]
for t in ("strips", "tiles", "lzw", "deflatetiles", "packbits"):
    assert np.array_equal(c(t + ".h5"), c("ref8.h5")), t
for t in ("lzwtiles16be", "deflate"):
    assert np.array_equal(c(t + ".h5"), c("ref16.h5")), t
assert np.array_equal(c("lzwbig.h5"), c("refbig.h5")), "lzwbig"
print("ok")
PY
    assert_output "ok"
    run --separate-stderr "$SH_BIN/sh-fit" badlzw.tif -o bad.h5
    assert_failure 1
    [[ "$stderr" == *"badlzw.tif"*"corrupt"* ]]
    [ ! -e bad.h5 ]
}

@test "sh-fit voxels: empty image exits 1 naming it, writes nothing" {
    mkballs
    rm -f balls.*
    run --separate-stderr "$SH_BIN/sh-fit" empty.tif -o g.h5
    assert_failure 1
    [[ "$stderr" == "sh-fit: empty.tif: empty image"* ]]
    assert_only_files empty.tif
}

@test "sh-fit points: x y z and x y z nx ny nz clouds" {
    mkgrain
    "$PYTHON" - <<'PY'
import numpy as np, meshio
m = meshio.read("grain.stl")
p = np.unique(m.points, axis=0)
np.savetxt("pts.xyz", p)
PY
    run "$SH_BIN/sh-fit" pts.xyz --from points -N 10 -o g.h5 --report r.json
    assert_success
    [[ "$output" == "pts: degree 10 (points, normal)"* ]]
    "$PYTHON" -c 'import json; d = json.load(open("r.json"))[0]; assert d["rms_rel"] < 5e-3, d' 
    printf '1 2 3\n4 5\n' > bad.xyz
    run "$SH_BIN/sh-fit" bad.xyz -o b.h5
    assert_failure 1
    assert_output --partial "line 2"
}

@test "sh-fit mesh: C-shaped body is refused, open mesh is closed and reported" {
    "$PYTHON" - <<'PY'
import numpy as np, meshio
na, nb, arc = 60, 16, np.radians(300)
a = np.linspace(0, arc, na); b = np.linspace(0, 2 * np.pi, nb, endpoint=False)
A, B = np.meshgrid(a, b, indexing="ij")
r = 1 + 0.3 * np.cos(B)
pts = np.c_[(r * np.cos(A)).ravel(), (r * np.sin(A)).ravel(), (0.3 * np.sin(B)).ravel()]
pts = np.vstack([pts, [1, 0, 0], [np.cos(arc), np.sin(arc), 0]])
c0, c1 = len(pts) - 2, len(pts) - 1
tri = []
for i in range(na - 1):
    for j in range(nb):
        p, q = i * nb + j, i * nb + (j + 1) % nb
        tri += [(p, p + nb, q), (q, p + nb, q + nb)]
for j in range(nb):
    tri += [(c0, j, (j + 1) % nb), (c1, (na - 1) * nb + (j + 1) % nb, (na - 1) * nb + j)]
meshio.write("c.stl", meshio.Mesh(pts, [("triangle", np.array(tri))]))
# open: a sphere with a cap cut off
u = np.linspace(0.3, np.pi, 30); v = np.linspace(0, 2 * np.pi, 40, endpoint=False)
U, V = np.meshgrid(u, v, indexing="ij")
sp = np.c_[(np.sin(U) * np.cos(V)).ravel(), (np.sin(U) * np.sin(V)).ravel(), np.cos(U).ravel()]
t = []
for i in range(29):
    for j in range(40):
        p, q = i * 40 + j, i * 40 + (j + 1) % 40
        t += [(p, p + 40, q), (q, p + 40, q + 40)]
meshio.write("open.ply", meshio.Mesh(sp, [("triangle", np.array(t))]))
PY
    run --separate-stderr "$SH_BIN/sh-fit" c.stl -o c.h5
    assert_failure 1
    [[ "$stderr" == "sh-fit: c.stl: not star-shaped about its centroid: "* ]]
    [ ! -e c.h5 ]
    run --separate-stderr "$SH_BIN/sh-fit" open.ply -o o.h5 -N 8
    assert_success
    # the open cap (40 edges) and the unwelded south-pole ring: closed, reported
    [[ "$stderr" == *"open mesh: closed "*" boundary edges)"* ]]
}

@test "sh-fit: --target-error picks a degree, --report - prints TSV" {
    mkgrain
    run "$SH_BIN/sh-fit" grain.stl --target-error 0.01 -o g.h5 --report -
    assert_success
    [ "${#lines[@]}" -eq 2 ]
    [[ "${lines[0]}" == name*degree* ]]
    d=$(awk -F'\t' 'NR == 2 { print $5 }' <<<"$output")
    [ "$d" -ge 2 ] && [ "$d" -lt 15 ]
    run "$SH_BIN/sh-fit" grain.stl --method quadrature -N 12 -o q.h5 -q
    assert_success
    [ "$("$SH_BIN/sh-info" q.h5 | value degree)" = 12 ]
}

@test "pipelines/fit-real-grains.sh runs and writes its library and report" {
    run "$REPO_ROOT/pipelines/fit-real-grains.sh" out
    assert_success
    [ -s out/grains.h5 ] && [ -s out/report.tsv ] && [ -s out/scan-grains.h5 ]
    [ "$(awk -F'\t' 'NR > 1' out/report.tsv | wc -l)" -ge 3 ]
}
