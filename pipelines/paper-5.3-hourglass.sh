#!/bin/sh
# paper-5.3-hourglass.sh -- Fan et al. (2019) Sec. 5.3, end to end: a random
# group of real Ottawa grains (outline 10 x 10 x 10 m) falls under gravity
# into the fixed hourglass (top edge 22 m, bottom edge 6.6 m, height 9 m,
# open at top and bottom); dt = 1 ms, 2000 steps.  Writes the trajectory,
# a report beside the paper's numbers (first wall contact near step 850, the
# group densifies until about step 1240), ParaView files and pictures.
#
#   pipelines/paper-5.3-hourglass.sh [OUTDIR] [STEPS] [GRAINS]
#        (defaults: out/paper-5.3, the paper's 2000 steps, 60 grains)
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-dda" ]; then SH_BIN=$root/build/bin; fi
if [ -n "${SH_BIN:-}" ]; then PATH=$SH_BIN:$PATH; fi
out=${1:-out/paper-5.3}
steps=${2:-2000}
grains=${3:-60}
mkdir -p "$out"

"$root/pipelines/paper-5.3-scene.sh" "$out" "$grains" > "$out/scene.txt"
sh-dda -q --force "$out/scene.h5" --steps "$steps" --output-every 10 --threads 2 -o "$out/traj.h5"
{
    echo "# Fan et al. (2019) Sec. 5.3 reproduced by shdda ($grains grains, $steps steps)"
    echo
    /usr/bin/python3 "$root/python/sh_traj_report.py" "$out/traj.h5" --paper 5.3
} > "$out/report.md"
cat "$out/report.md"
if command -v sh-export > /dev/null 2>&1; then
    every=$(( steps / 10 / 4 )); [ "$every" -ge 1 ] || every=1
    sh-export -q --force "$out/traj.h5" --every "$every" --png --plots -o "$out/vtk"
fi
echo "outputs in $out"
