#!/bin/sh
# fit-real-grains.sh -- build a shape library from real-grain inputs with its
# fit-error report (the EXAMPLES of sh-fit(1)).
#
#   pipelines/fit-real-grains.sh [OUTDIR]      (default OUTDIR: out/fit-real)
#
# Steps (SH_BIN: directory of sh-fit, default build/bin of this tree):
#   1. surface meshes of three shipped VCCTL grains (sh-fit --mesh-out), as a
#      scanner or a segmentation program would give them;
#   2. a voxel scan of one of them (a 40^3 TIFF written from the mesh by the
#      meshio helper's numpy, thresholded in sh-fit);
#   3. sh-fit on the meshes -> OUTDIR/grains.h5 with OUTDIR/report.tsv,
#      sh-fit --all on the scan -> OUTDIR/scan-grains.h5, report.json.
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-fit" ]; then
    SH_BIN=$root/build/bin
fi
if [ -n "${SH_BIN:-}" ]; then
    PATH=$SH_BIN:$PATH
fi
samples=$root/samples/vcctl-ottawa-sand
out=${1:-out/fit-real}
mkdir -p "$out"

# 1. meshes of three grains (their exact SH surfaces, 64 x 128 grid)
for g in 20001 20013 20039; do
    sh-fit -q -N 14 "$samples/Ottawa-sand-anm-$g.dat" -o "$out/anm-$g.h5" \
           --mesh-out "$out/grain-$g.stl" --force
done

# 2. a voxel scan of grain 20013: inside test against its STL mesh by ray
#    parity along x (numpy only), 40 voxels across
/usr/bin/python3 - "$out/grain-20013.stl" "$out/scan.raw" <<'PY'
import sys, struct, numpy as np
data = open(sys.argv[1], "rb").read()
n = struct.unpack("<I", data[80:84])[0]
t = np.frombuffer(data[84:], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), count=n)["v"].astype(float)
lo, hi = t.reshape(-1, 3).min(0), t.reshape(-1, 3).max(0)
N = 40; h = (hi - lo).max() / (N - 6)
c = 0.5 * (lo + hi)
ax = (np.arange(N) - (N - 1) / 2) * h
img = np.zeros((N, N, N), np.uint8)
a, b, cc = t[:, 0], t[:, 1], t[:, 2]
for k, z in enumerate(ax + c[2]):
    for j, y in enumerate(ax + c[1]):
        # triangles whose (y, z) projection contains (y, z): crossings in x
        d = (b[:, 1] - a[:, 1]) * (cc[:, 2] - a[:, 2]) - (b[:, 2] - a[:, 2]) * (cc[:, 1] - a[:, 1])
        l1 = ((b[:, 1] - y) * (cc[:, 2] - z) - (b[:, 2] - z) * (cc[:, 1] - y)) / np.where(d == 0, 1, d)
        l2 = ((cc[:, 1] - y) * (a[:, 2] - z) - (cc[:, 2] - z) * (a[:, 1] - y)) / np.where(d == 0, 1, d)
        l3 = 1 - l1 - l2
        hit = (d != 0) & (l1 >= 0) & (l2 >= 0) & (l3 >= 0)
        xs = np.sort((l1 * a[:, 0] + l2 * b[:, 0] + l3 * cc[:, 0])[hit])
        xv = ax + c[0]
        img[k, j] = (np.searchsorted(xs, xv) % 2 == 1) * 255
img.tofile(sys.argv[2])
PY

# 3. fit: meshes into one library with a TSV report; the scan with --all
sh-fit "$out"/grain-20001.stl "$out"/grain-20013.stl "$out"/grain-20039.stl \
       -o "$out/grains.h5" --report "$out/report.tsv" --force
sh-fit "$out/scan.raw" --dims 40,40,40 --type uint8 --all \
       -o "$out/scan-grains.h5" --report "$out/report.json" --force
cat "$out/report.tsv"
