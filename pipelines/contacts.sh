#!/bin/sh
# contacts.sh -- contacts between SH-bodies with sh-contact (the EXAMPLES of
# sh-contact(1), pair, scene and trajectory modes).
#
#   pipelines/contacts.sh [OUTDIR] [STEPS]
#        (defaults: out/contacts, 500 steps of the Sec. 5.2 collision)
#
# SH_BIN: directory holding the tools (default: build/bin of this tree if
# built, else the PATH).  Writes into OUTDIR:
#   a.h5, b.h5            Ottawa grains 20001 and 20013 (radial degree 10)
#   pair.tsv              the contacts of the two grains, B 290 file units
#                         along x from A and turned (gap 2.96), within 5
#   paper-5.2/            the Sec. 5.2 scene (paper-5.2-scene.sh) and
#                         traj.h5, STEPS steps of sh-dda
#   scene-contacts.tsv    the scene's contacts within 0.5 m (walls too)
#   traj-contacts.tsv     the grain-grain contacts of the last frame (1 mm:
#                         the grains collide at about step 460)
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-contact" ]; then
    SH_BIN=$root/build/bin
fi
if [ -n "${SH_BIN:-}" ]; then
    PATH=$SH_BIN:$PATH
fi
samples=$root/samples/vcctl-ottawa-sand
out=${1:-out/contacts}
steps=${2:-500}
mkdir -p "$out"

# 1. two grains placed by hand: A at the origin, B at x = 290 turned 30
#    degrees about z (pose x,y,z,qw,qx,qy,qz: the centroid goes to x,y,z)
sh-fit -q --from anm -N 10 "$samples/Ottawa-sand-anm-20001.dat" -o "$out/a.h5" --force
sh-fit -q --from anm -N 10 "$samples/Ottawa-sand-anm-20013.dat" -o "$out/b.h5" --force
sh-contact "$out/a.h5" "$out/b.h5" --pose-b 290,0,0,0.9659258262890683,0,0,0.25881904510252074 \
    --d-contact 5 -o "$out/pair.tsv" --force

# 2. a scene: every body-body and body-wall contact within 0.5 m
"$root/pipelines/paper-5.2-scene.sh" "$out/paper-5.2" > /dev/null
sh-contact "$out/paper-5.2/scene.h5" --d-contact 0.5 -o "$out/scene-contacts.tsv" --force

# 3. a simulated frame: the last of a short run, grain-grain contacts only
sh-dda -q --force "$out/paper-5.2/scene.h5" --steps "$steps" --output-every 50 \
    -o "$out/paper-5.2/traj.h5"
sh-contact "$out/paper-5.2/traj.h5" --no-walls --d-contact 0.001 \
    -o "$out/traj-contacts.tsv" --force

for f in pair scene-contacts traj-contacts; do
    printf '%s: %s contacts\n' "$f" "$(grep -vc '^#' "$out/$f.tsv" || true)"
done
