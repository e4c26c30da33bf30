#!/bin/sh
# swap-stage-python-shape.sh -- the formats are open: replace sh-fit by a
# 20-line Python/h5py script that writes an SH shape file by hand (an
# ellipsoid with semi-axes 1, 0.7, 0.4 m, whose coefficients are exact in the
# paper's real SH), then use it in the rest of the pipeline unchanged:
# sh-info (its volume must be 4/3 pi abc), sh-pack (two ellipsoids in a box),
# sh-dda (a short run) and sh-export.
#
#   pipelines/swap-stage-python-shape.sh [OUTDIR]   (default out/swap-stage)
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-info" ]; then SH_BIN=$root/build/bin; fi
if [ -n "${SH_BIN:-}" ]; then PATH=$SH_BIN:$PATH; fi
out=${1:-out/swap-stage}
mkdir -p "$out"

# 1. the replaced stage: a shape file written by Python alone (docs/FORMATS.md 2)
/usr/bin/python3 - "$out/ellipsoid.h5" <<'PY'
import sys, os, h5py, numpy as np
a, b, c = 1.0, 0.7, 0.4                      # semi-axes, m
N = 1                                        # x = a sin t cos p etc. are degree 1
coef = np.zeros((3, (N + 1) ** 2))
k = lambda n, m: n * n + n + m              # coefficient index (FORMATS 0)
coef[0, k(1, 1)] = -a * np.sqrt(8 * np.pi / 3)    # Y_1^1  = -sqrt(3/8pi) sin t cos p
coef[1, k(1, -1)] = -b * np.sqrt(8 * np.pi / 3)   # Y_1^-1 = -sqrt(3/8pi) sin t sin p
coef[2, k(1, 0)] = c * np.sqrt(4 * np.pi / 3)     # Y_1^0  =  sqrt(3/4pi) cos t
path = sys.argv[1]
with h5py.File(path + ".tmp", "w") as f:
    f.attrs["format"] = "shdda-shape"
    f.attrs["format_version"] = np.int32(1)
    f.attrs["length_unit"] = "m"
    f.attrs["history"] = "written by pipelines/swap-stage-python-shape.sh"
    g = f.create_group("shapes/0")
    g.attrs["degree"] = np.int32(N)
    g.attrs["name"] = "ellipsoid-1-0.7-0.4"
    g.attrs["length_unit"] = "m"
    g.create_dataset("coef", data=coef)
os.replace(path + ".tmp", path)
PY

# 2. the rest of the pipeline, unchanged
sh-info --json "$out/ellipsoid.h5" > "$out/ellipsoid.json"
# the exact quadrature must give 4/3 pi abc to rounding (1e-12)
/usr/bin/python3 -c '
import json, math, sys
v = json.load(open(sys.argv[1]))[0]["volume"]; want = 4 / 3 * math.pi * 1 * 0.7 * 0.4
print("ellipsoid volume %.15g m^3 (exact %.15g, rel. error %.1e)" % (v, want, abs(v - want) / want))
sys.exit(abs(v - want) > 1e-12 * want)' "$out/ellipsoid.json"
printf '%s\n' '-1.2 0 0.41 1 0 0 0 0.5 0 0' '1.2 0 0.41 1 0 0 0 -0.5 0 0' > "$out/positions.tsv"
sh-pack -q "$out/ellipsoid.h5" --positions "$out/positions.tsv" --esd 1.2 --orient identity \
        --wall-box 5,3,3,0,0,1.5 --gravity 0,0,-9.81 --dt 0.001 --steps 500 \
        --material sand,2650,0.3,0 -o "$out/scene.h5" --force
sh-dda -q --force "$out/scene.h5" -o "$out/traj.h5"
if command -v sh-export > /dev/null 2>&1; then
    sh-export -q --force "$out/traj.h5" --every 10 -o "$out/vtk"
fi
echo "outputs in $out"
