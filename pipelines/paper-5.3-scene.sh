#!/bin/sh
# paper-5.3-scene.sh -- the scene of Fan et al. (2019) Sec. 5.3: a random
# group of real sand grains in a 10 x 10 x 10 m outline above a fixed
# "hourglass" (square frustum open at top and bottom: top edge 22 m, bottom
# edge 6.6 m, height 9 m), gravity -9.81 m/s^2 along z, dt = 0.001 s, 2000
# steps.  (An EXAMPLE of sh-pack(1).)
#
#   pipelines/paper-5.3-scene.sh [OUTDIR] [N]   (default out/paper-5.3, 60)
#
# The hourglass's bottom square is at z = 0, its top at z = 9 m; the grains
# (the eight shipped Ottawa grains, radial degree 14, equivalent-sphere
# diameter 1.5 m, random orientations, seed 1) are placed by random
# sequential addition without overlap in the box x, y in [-5, 5],
# z in [9.5, 19.5] m.  The paper does not give the number or size of its
# grains; N and the size are choices.  Writes OUTDIR/grains.h5 and
# OUTDIR/scene.h5 and prints sh-info of the scene.
set -eu

root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-pack" ]; then
    SH_BIN=$root/build/bin
fi
if [ -n "${SH_BIN:-}" ]; then
    PATH=$SH_BIN:$PATH
fi
samples=$root/samples/vcctl-ottawa-sand
out=${1:-out/paper-5.3}
n=${2:-60}
mkdir -p "$out"

sh-fit -q -N 14 "$samples"/Ottawa-sand-anm-*.dat -o "$out/grains.h5" --force
sh-pack -q "$out/grains.h5" --esd 1.5 --orient random --seed 1 \
        --box 10,10,10,0,0,10.5 -n "$n" \
        --hourglass 22,6.6,9,0,0,0 \
        --gravity 0,0,-9.81 --dt 0.001 --steps 2000 \
        -o "$out/scene.h5" --force
sh-info "$out/scene.h5"
