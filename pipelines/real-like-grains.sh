#!/bin/sh
# real-like-grains.sh -- random real-like grains: K new shapes whose
# spherical-harmonic amplitude spectra follow the eight shipped Ottawa sand
# grains (mean and covariance of ln A_n per degree, random phases,
# certified star-shaped; shdda/genshape.h), packed by random sequential
# addition in a box.  (An EXAMPLE of sh-pack(1).)
#
#   pipelines/real-like-grains.sh [OUTDIR] [K] [N]   (default out/real-like, 12, 40)
#
# Radial degree 14 (shape degree 15), equivalent-sphere diameter 1 m, random
# orientations, seed 5, box 6 x 6 x 6 m.  The generated shapes are stored in
# the scene (names gen-5-0 ... gen-5-K-1).  Writes OUTDIR/scene.h5 and
# prints sh-info of the scene.
set -eu

root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-pack" ]; then
    SH_BIN=$root/build/bin
fi
if [ -n "${SH_BIN:-}" ]; then
    PATH=$SH_BIN:$PATH
fi
samples=$root/samples/vcctl-ottawa-sand
out=${1:-out/real-like}
k=${2:-12}
n=${3:-40}
mkdir -p "$out"

like=
for f in "$samples"/Ottawa-sand-anm-*.dat; do
    like="$like --like $f"
done
# shellcheck disable=SC2086
sh-pack -q --generate "$k" $like --generate-degree 14 --seed 5 \
        --esd 1 --box 6,6,6 -n "$n" -o "$out/scene.h5" --force
sh-info "$out/scene.h5"
