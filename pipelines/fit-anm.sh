#!/bin/sh
# fit-anm.sh -- fit SH-body shapes to VCCTL anm coefficient files and
# summarise them (the EXAMPLES of sh-fit(1) and sh-info(1)).
#
#   pipelines/fit-anm.sh [OUTDIR]        (default OUTDIR: out/fit-anm)
#
# SH_BIN: directory holding sh-fit and sh-info (default: build/bin of this
# tree if built, else the PATH).  Writes into OUTDIR:
#   grain.h5    Ottawa sand grain 20001 at its VCCTL truncation degree 16
#   grains.h5   three grains at their full degree (30), one file
#   grain.txt   sh-info of grain.h5 ("key: value" lines)
#   grains.json sh-info --json of grains.h5
# and prints the volume and ESD of grain 20001 (file units).
set -eu

root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-fit" ]; then
    SH_BIN=$root/build/bin
fi
if [ -n "${SH_BIN:-}" ]; then
    PATH=$SH_BIN:$PATH
fi
samples=$root/samples/vcctl-ottawa-sand
out=${1:-out/fit-anm}
mkdir -p "$out"

# One grain, radial degree 16 (the shape has degree 17).
sh-fit --from anm -N 16 "$samples/Ottawa-sand-anm-20001.dat" \
       -o "$out/grain.h5" --force
sh-info "$out/grain.h5" > "$out/grain.txt"

# Several grains into one file, each at the file's degree.
sh-fit -q --from anm "$samples/Ottawa-sand-anm-20002.dat" \
       "$samples/Ottawa-sand-anm-20013.dat" \
       "$samples/Ottawa-sand-anm-20039.dat" -o "$out/grains.h5" --force
sh-info --json "$out/grains.h5" > "$out/grains.json"

# Pick values out of the "key: value" lines.
awk -F': ' '$1 == "volume" || $1 == "esd" { print $1, $2 }' "$out/grain.txt"
