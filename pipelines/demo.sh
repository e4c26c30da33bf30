#!/bin/sh
# demo.sh -- the shdda pipeline on the shipped real grains (make demo).
#
#   pipelines/demo.sh [BINDIR]     (default: build/bin)
#
# Stages that exist run in order: fit (VCCTL anm -> SH shapes) -> info, and,
# when the tools are built, pack -> dda -> export.  Outputs go to out/demo/
# and the script ends by listing where they are.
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

if [ -x "$bin/sh-pack" ] && [ -x "$bin/sh-dda" ] && [ -x "$bin/sh-export" ] && [ -x "$root/pipelines/demo-hourglass.sh" ]; then
    echo "== 2-4. sh-pack -> sh-dda -> sh-export: small hourglass scene"
    "$root/pipelines/demo-hourglass.sh" "$out" "$bin"
else
    echo "== 2-4. sh-pack, sh-dda, sh-export: not built yet in this version"
fi

echo
echo "demo finished in $(( $(date +%s) - t0 )) s; outputs:"
find "$out" -maxdepth 2 -type f | sort | sed "s|^$root/|   |"
