#!/bin/sh
# paper-5.1-closest-points.sh -- reproduce Fan et al. (2019) Sec. 5.1 (closest
# point from a point to an SH-surface) and show point queries (the EXAMPLES
# of sh-contact(1)).
#
#   pipelines/paper-5.1-closest-points.sh [OUTDIR] [POINTS]
#        (default OUTDIR: out/paper-5.1, POINTS per sphere: 1000)
#
# SH_BIN: directory holding sh-fit and sh-contact (default: build/bin of this
# tree if built, else the PATH).  Writes into OUTDIR:
#   grain20076.h5, grain20001.h5   Ottawa grains, xyz degree 15 (paper N = 15)
#   report-20076.txt, report-20001.txt   the Sec. 5.1 tables (Markdown)
#   hist-20076.tsv, hist-20001.tsv       iteration histograms (TSV)
#   points.tsv, closest.tsv        a few body-frame queries and their answers
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
if [ -z "${SH_BIN:-}" ] && [ -x "$root/build/bin/sh-contact" ]; then
    SH_BIN=$root/build/bin
fi
if [ -n "${SH_BIN:-}" ]; then
    PATH=$SH_BIN:$PATH
fi
samples=$root/samples/vcctl-ottawa-sand
out=${1:-out/paper-5.1}
n=${2:-1000}
mkdir -p "$out"
for g in 20076 20001; do
    sh-fit -q --from anm -N 14 "$samples/Ottawa-sand-anm-$g.dat" -o "$out/grain$g.h5" --force
    sh-contact --bench-5.1 --points "$n" --seed 20190501 "$out/grain$g.h5" \
        -o "$out/report-$g.txt" --hist "$out/hist-$g.tsv" --force
done
# point queries in the body frame: x y z per line, '#' comments
cat > "$out/points.tsv" <<'PTS'
# x y z (body frame, file units)
0 0 0
300 0 0
0 0 -400
PTS
sh-contact "$out/grain20001.h5" "$out/points.tsv" -o "$out/closest.tsv" --force
sh-contact --global "$out/grain20001.h5" - < "$out/points.tsv" > "$out/closest-global.tsv"
grep -h '^| ' "$out/report-20076.txt"
# iteration histograms as pictures (like the paper's Figs. 24-25)
for g in 20076 20001; do
    sed '1s/^# *//' "$out/hist-$g.tsv" > "$out/hist-$g.plot.tsv"
    /usr/bin/python3 "$root/python/sh_render.py" lines "$out/hist-$g.plot.tsv" "$out/hist-$g.png" \
        --xlabel "iterations" --ylabel "number of queries" \
        --title "Sec. 5.1 closest-point iterations, grain $g" ||
        echo "paper-5.1-closest-points.sh: histogram picture for $g failed" >&2
done
