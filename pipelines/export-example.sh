#!/bin/sh
# export-example.sh -- look at SH-body grains without ParaView, and get files
# for ParaView (the EXAMPLES of sh-export(1)).
#
#   pipelines/export-example.sh [OUTDIR [TRAJECTORY.h5]]   (default OUTDIR: out/export)
#
# SH_BIN: directory holding sh-fit and sh-export (default: build/bin of this
# tree if built, else the PATH).  Writes into OUTDIR:
#   grain.h5, grains.h5   Ottawa sand grain 20001, and three grains (sh-fit)
#   grain/shapes.vtp      the grain's triangulated surface (open in ParaView)
#   grain/shapes.png      a picture of it (matplotlib)
#   grains/shape_NNNN.vtp one file per grain, each in its own body frame
#   run/                  only if a trajectory (sh-dda output) is given:
#                         grains_NNNN.vtp, contacts_NNNN.vtp, walls.vtp,
#                         trajectory.pvd (open this one in ParaView and
#                         press play), series.tsv, energy.png, contacts.png
set -eu

root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-export" ]; then
    SH_BIN=$root/build/bin
fi
if [ -n "${SH_BIN:-}" ]; then
    PATH=$SH_BIN:$PATH
fi
samples=$root/samples/vcctl-ottawa-sand
out=${1:-out/export}
mkdir -p "$out"

# One grain at radial degree 10: surface grid 32 x 64, plus a PNG.
sh-fit -q -N 10 "$samples/Ottawa-sand-anm-20001.dat" -o "$out/grain.h5" --force
sh-export --png --force "$out/grain.h5" -o "$out/grain"

# Three grains, one .vtp each, coarser grid (16 x 32).
sh-fit -q -N 8 "$samples/Ottawa-sand-anm-20002.dat" \
       "$samples/Ottawa-sand-anm-20013.dat" \
       "$samples/Ottawa-sand-anm-20039.dat" -o "$out/grains.h5" --force
sh-export --separate --resolution 16 --force "$out/grains.h5" -o "$out/grains"

# A run: every 10th frame for ParaView, pictures of frames 0..100 (every
# 50th, coloured by speed), and the energy and contact-count plots.
if [ $# -ge 2 ]; then
    sh-export --every 10 --force "$2" -o "$out/run"
    sh-export --frames 0:100 --every 50 --png --color speed --plots --force \
              --resolution 16 "$2" -o "$out/run-png"
fi
