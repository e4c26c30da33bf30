#!/usr/bin/python3
"""sh_bench_plots.py -- speed-against-error pictures from a benchmark run.

    sh_bench_plots.py RESULTS.md OUTDIR

RESULTS.md is what `make bench` collects (build/bench/results.md).  Draws
  speed-vs-error-projection.png  point-to-surface methods: time per query
                                 against the achieved error (bench_project)
  fit-error-vs-degree.png        fit error and fit time against degree N
                                 (bench_fit)
Tables are found by their header text, so the benchmarks' Markdown is the
only interface.  Debian's /usr/bin/python3 with python3-matplotlib."""
import os
import re
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt


def tables(text):
    """Yield (header cells, rows of cells) for every Markdown table."""
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and re.match(r"^\|[-| ]+\|$", lines[i + 1]):
            head = [c.strip() for c in lines[i].strip("|").split("|")]
            rows = []
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip("|").split("|")])
                i += 1
            yield head, rows
        else:
            i += 1


def num(s):
    try:
        return float(s.split()[0].replace("×", ""))
    except (ValueError, IndexError):
        return None


def main():
    if len(sys.argv) != 3 or sys.argv[1] in ("-h", "--help"):
        print(__doc__)
        return 0 if len(sys.argv) > 1 and sys.argv[1] in ("-h", "--help") else 2
    text = open(sys.argv[1], encoding="utf-8").read()
    out = sys.argv[2]
    os.makedirs(out, exist_ok=True)
    made = []
    for head, rows in tables(text):
        if "us/query" in head and "max err / size" in head and "method" in head:
            im, ie, it = head.index("method"), head.index("max err / size"), head.index("us/query")
            ist = head.index("start") if "start" in head else None
            itol = head.index("tol") if "tol" in head else None
            fig, ax = plt.subplots(figsize=(6.4, 4.4))
            groups = {}
            for r in rows:
                e, t = num(r[ie]), num(r[it])
                if e is None or t is None or e <= 0:
                    continue
                key = r[im] + (" (" + r[ist] + ")" if ist is not None else "")
                groups.setdefault(key, []).append((t, e, r[itol] if itol is not None else ""))
            if not groups:
                print("sh_bench_plots.py: the point-to-surface table has no rows to plot",
                      file=sys.stderr)
                return 1
            for key, pts in groups.items():
                # along the tolerances (error falling), not by time: noise
                # would zigzag the line and scramble the label
                pts.sort(key=lambda q: -q[1])
                ax.loglog([p[0] for p in pts], [p[1] for p in pts], "o-", label=key + ", tol " +
                          ", ".join(p[2] for p in pts))
            ax.set_xlabel("time per query (µs, one core)")
            ax.set_ylabel("largest distance error / grain size")
            ax.set_title("Point to surface: speed against error")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=6, loc="center right")
            p = os.path.join(out, "speed-vs-error-projection.png")
            fig.tight_layout()
            fig.savefig(p, dpi=120)
            plt.close(fig)
            made.append(p)
        if "RMS / r_eq" in head and "N" in head and "fit ms" in head:
            iN, ir, imx, it = head.index("N"), head.index("RMS / r_eq"), head.index("max / r_eq"), head.index("fit ms")
            N = [num(r[iN]) for r in rows]
            fig, ax = plt.subplots(figsize=(6.4, 4.4))
            ax.semilogy(N, [num(r[ir]) for r in rows], "o-", label="RMS / r_eq")
            ax.semilogy(N, [num(r[imx]) for r in rows], "s-", label="max / r_eq")
            ax2 = ax.twinx()
            ax2.plot(N, [num(r[it]) for r in rows], "k^--", label="fit time (ms)")
            ax2.set_ylabel("fit time (ms)")
            ax.set_xlabel("degree N")
            ax.set_ylabel("surface error / equivalent radius")
            ax.set_title("Fit error and time against degree")
            ax.legend(loc="upper center", fontsize=8)
            ax.grid(True, which="both", alpha=0.3)
            p = os.path.join(out, "fit-error-vs-degree.png")
            fig.tight_layout()
            fig.savefig(p, dpi=120)
            plt.close(fig)
            made.append(p)
    for p in made:
        print(p)
    if not made:
        print("sh_bench_plots.py: no benchmark tables found in " + sys.argv[1], file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
