#!/bin/sh
# paper-5.2-two-grains.sh -- Fan et al. (2019) Sec. 5.2, end to end: two real
# Ottawa grains scaled to the unit sphere in a fixed 3.6 x 2 x 2 m box,
# centres 2 m apart, +-1 m/s towards each other, no gravity, dt = 1 ms,
# 1000 steps.  Runs the default solver and the paper mode, then writes a
# report beside the paper's timeline (touch ~300, grain 2 at the front wall
# ~400, grain 1 at the rear wall ~550) and, when sh-export is built, VTK
# files and pictures.
#
#   pipelines/paper-5.2-two-grains.sh [OUTDIR] [STEPS]
#        (defaults: out/paper-5.2 and the paper's 1000 steps)
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-dda" ]; then SH_BIN=$root/build/bin; fi
if [ -n "${SH_BIN:-}" ]; then PATH=$SH_BIN:$PATH; fi
out=${1:-out/paper-5.2}
steps=${2:-1000}
mkdir -p "$out"

# 1. the scene (sh-fit + sh-pack; see paper-5.2-scene.sh)
"$root/pipelines/paper-5.2-scene.sh" "$out" > "$out/scene.txt"

# 2. the run: default (velocity-level Coulomb cone) and the paper's mode
#    (position-level gap condition, fixed tangent, projection-contraction)
sh-dda -q --force "$out/scene.h5" --steps "$steps" --output-every 1 -o "$out/traj-cone.h5"
sh-dda -q --force "$out/scene.h5" --steps "$steps" --output-every 1 --solver paper -o "$out/traj-paper.h5"

# 3. the report
{
    echo "# Fan et al. (2019) Sec. 5.2 reproduced by shdda"
    echo
    echo "## default solver (cone)"
    /usr/bin/python3 "$root/python/sh_traj_report.py" "$out/traj-cone.h5" --paper 5.2
    echo
    echo "## paper mode"
    /usr/bin/python3 "$root/python/sh_traj_report.py" "$out/traj-paper.h5" --paper 5.2
} > "$out/report.md"
cat "$out/report.md"

# 4. pictures and ParaView files, when sh-export exists
if command -v sh-export > /dev/null 2>&1; then
    sh-export -q --force "$out/traj-paper.h5" --every 50 -o "$out/vtk" --png > /dev/null 2>&1 ||
        echo "paper-5.2-two-grains.sh: sh-export failed (pictures skipped)" >&2
fi
echo "outputs in $out"
