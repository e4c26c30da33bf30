#!/bin/sh
# demo.sh -- the shdda pipeline on the shipped real grains (make demo).
#
#   pipelines/demo.sh [BINDIR]     (default: build/bin)
#
# fit (VCCTL anm -> SH shapes) -> info -> pack (30 grains above the paper's
# hourglass) -> dda (1500 steps) -> export (ParaView .vtp/.pvd, PNG pictures,
# energy and contact plots).  Outputs go to out/demo/ and the script ends by
# listing where they are.
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${1:-$root/build/bin}
case "$bin" in /*) ;; *) bin=$root/$bin ;; esac
PATH=$bin:$PATH
out=$root/out/demo
mkdir -p "$out"
samples=$root/samples/vcctl-ottawa-sand
t0=$(date +%s)

echo "== 1. sh-fit: 8 real Ottawa sand grains (NIST VCCTL) -> SH shape library"
sh-fit -q --force -N 14 "$samples"/Ottawa-sand-anm-*.dat -o "$out/grains.h5"
sh-info "$out/grains.h5" > "$out/grains.txt"
awk -F': ' '$1=="name"{n=$2} $1=="volume"{v=$2} $1=="sphericity"{printf "   %-24s volume %-14s sphericity %s\n", n, v, $2}' "$out/grains.txt"

echo "== 2-4. sh-pack -> sh-dda -> sh-export: 30 real grains fall into the paper's hourglass (Sec. 5.3)"
SH_BIN=$bin "$root/pipelines/paper-5.3-hourglass.sh" "$out/hourglass" 1500 30 | sed -n '/^| /p'


echo
echo "demo finished in $(( $(date +%s) - t0 )) s; outputs:"
echo "   shapes:       out/demo/grains.h5 (sh-info: out/demo/grains.txt)"
echo "   scene:        out/demo/hourglass/scene.h5"
echo "   trajectory:   out/demo/hourglass/traj.h5 (report: out/demo/hourglass/report.md)"
echo "   ParaView:     out/demo/hourglass/vtk/trajectory.pvd"
echo "   pictures:     $(cd "$root" && ls out/demo/hourglass/vtk/*.png | tr '\n' ' ')"
