#!/bin/sh
# Run every benchmark binary of a build directory (default build/) from the
# repository root and collect their Markdown output in BUILD/bench/results.md.
# docs/BENCHMARKS.md holds the curated results of such a run.
set -u
cd "$(dirname "$0")/.."
b=${1:-build}
out="$b/bench/results.md"
cpu=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //')
{
    echo "# shdda benchmark run"
    echo
    echo "- date: $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    echo "- commit: $(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
    echo "- machine: $cpu, $(nproc) cores, $(grep -o -w -m1 avx512f /proc/cpuinfo || echo no-avx512)"
    echo "- build: $b (make NATIVE=${NATIVE:-1})"
    echo
} > "$out"
rc=0
for x in "$b"/bench/bench_*; do
    [ -x "$x" ] || continue
    echo "running $x ..." >&2
    if ! "$x" >> "$out"; then
        echo "bench: $x failed" >&2
        rc=1
    fi
    echo >> "$out"
done
cat "$out"
echo "bench: results in $out" >&2
# speed-against-error pictures from the same run
/usr/bin/python3 python/sh_bench_plots.py "$out" "$b/bench" >&2 || rc=1
exit $rc
