#!/bin/sh
# paper-5.2-scene.sh -- the scene of Fan et al. (2019) Sec. 5.2: two real
# sand grains scaled to the unit sphere (farthest surface point 1 m from the
# centroid, the paper's Sec. 5.1 rule) in a fixed 3.6 x 2.0 x 2.0 m box,
# centres 2 m apart on the x axis, velocities +-(1, 0, 0) m/s towards each
# other, no gravity, dt = 0.001 s, 1000 steps.  (An EXAMPLE of sh-pack(1).)
#
#   pipelines/paper-5.2-scene.sh [OUTDIR]     (default OUTDIR: out/paper-5.2)
#
# Writes OUTDIR/grains.h5 (Ottawa grains 20001 and 20002, radial degree 14),
# OUTDIR/positions.tsv and OUTDIR/scene.h5, and prints sh-info of the scene.
# The grains' orientations are uniformly random; the first seed (1, 2, ...)
# whose grains fit the box without touching it is used (the paper does not
# give its orientations), so the scene is the same on every machine.
set -eu

root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-pack" ]; then
    SH_BIN=$root/build/bin
fi
if [ -n "${SH_BIN:-}" ]; then
    PATH=$SH_BIN:$PATH
fi
samples=$root/samples/vcctl-ottawa-sand
out=${1:-out/paper-5.2}
mkdir -p "$out"

sh-fit -q -N 14 "$samples/Ottawa-sand-anm-20001.dat" \
       "$samples/Ottawa-sand-anm-20002.dat" -o "$out/grains.h5" --force
# x y z vx vy vz (m, m/s)
printf '%s\n' '# x y z vx vy vz' '-1 0 0 1 0 0' '1 0 0 -1 0 0' \
    > "$out/positions.tsv"
seed=1
while :; do
    if sh-pack -q "$out/grains.h5" --positions "$out/positions.tsv" \
               --unit-sphere --orient random --seed "$seed" \
               --wall-box 3.6,2,2 --dt 0.001 --steps 1000 \
               -o "$out/scene.h5" --force 2>/dev/null; then
        break
    fi
    seed=$((seed + 1))
    if [ "$seed" -gt 100 ]; then
        echo "paper-5.2-scene.sh: no orientation seed <= 100 fits the box" >&2
        exit 1
    fi
done
echo "orientation seed: $seed"
sh-info "$out/scene.h5"
