#!/usr/bin/python3
"""sh_render.py -- pictures of shdda output without ParaView (matplotlib, Agg).

Run with Debian's /usr/bin/python3 (python3-matplotlib, python3-numpy).
The argument ending in .png is the output; the other positional arguments
are inputs, in any order.

  sh_render.py render OUT.png [--color body|speed|shape] [--box X0,X1,Y0,Y1,Z0,Z1]
                      [--title T] [--elev DEG] [--azim DEG] IN.vtp [IN.vtp ...]
      3-D snapshot (like Figs. 26-37 of Fan et al. 2019) of VTK XML PolyData
      written by sh-export: grain surfaces (files with point data body_id)
      as shaded triangles coloured by body, shape or speed; walls (cell data
      wall_id) as translucent grey polygons; point clouds (contacts) as red
      dots.  --box fixes the view (metres) so that the frames of a run line up.

  sh_render.py lines IN.tsv OUT.png [--x COL] [--y COL,COL,...] [--xlabel L]
                     [--ylabel L] [--title T] [--logy]
      Line plot of columns of a tab-separated file with a header line (e.g.
      sh-export's series.tsv: energies or contact counts against time).
      Default x: the first column; default y: every other numeric column.

  sh_render.py hist IN.tsv OUT.png [--col COL,COL,...] [--bins N]
                    [--xlabel L] [--title T]
      Histograms of columns of a TSV file (e.g. closest-point iteration
      counts of two methods, like Figs. 24-25), overlaid; integer data get
      one bin per integer.

  sh_render.py batch JOBFILE [-q]
      Run several of the above in one process: one job per line, fields
      separated by tabs (sh-export writes such files).

Exit status: 0 success, 1 bad or unreadable data, 2 bad usage.
"""
import math
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np

PROG = "sh_render.py"


class UsageError(Exception):
    pass


class DataError(Exception):
    pass


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return matplotlib, plt


# ---- VTK XML PolyData (ASCII) -------------------------------------------------

def _array(el, path):
    fmt = el.get("format", "ascii")
    if fmt != "ascii":
        raise DataError(f"{path}: DataArray '{el.get('Name')}' is {fmt}, "
                        "only ascii is supported")
    typ = el.get("type", "Float64")
    dt = np.int64 if typ.startswith(("Int", "UInt")) else np.float64
    text = el.text or ""
    try:
        a = np.array(text.split(), dtype=np.float64).astype(dt)
    except ValueError as e:
        raise DataError(f"{path}: DataArray '{el.get('Name')}': {e}") from None
    nc = int(el.get("NumberOfComponents", "1"))
    if nc > 1:
        if a.size % nc:
            raise DataError(f"{path}: DataArray '{el.get('Name')}' has "
                            f"{a.size} values, not a multiple of {nc}")
        a = a.reshape(-1, nc)
    return a


def read_vtp(path):
    """Points (n,3), polygons (list of index arrays), vertex count, point
    and cell data dicts."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        raise DataError(f"{path}: {e}") from None
    if root.tag != "VTKFile" or root.get("type") != "PolyData":
        raise DataError(f"{path}: not a VTK XML PolyData file")
    piece = root.find("PolyData/Piece")
    if piece is None:
        raise DataError(f"{path}: no PolyData/Piece")
    npts = int(piece.get("NumberOfPoints", "0"))
    pts_el = piece.find("Points/DataArray")
    pts = _array(pts_el, path).reshape(-1, 3) if pts_el is not None \
        else np.zeros((0, 3))
    if pts.shape[0] != npts:
        raise DataError(f"{path}: {pts.shape[0]} points, header says {npts}")

    def cells(tag):
        c = piece.find(tag)
        if c is None:
            return []
        arrs = {e.get("Name"): e for e in c.findall("DataArray")}
        if "connectivity" not in arrs or "offsets" not in arrs:
            return []
        conn = _array(arrs["connectivity"], path)
        off = _array(arrs["offsets"], path)
        out, start = [], 0
        for o in off:
            out.append(conn[start:o])
            start = o
        return out

    polys = cells("Polys")
    verts = cells("Verts")
    pd = {e.get("Name"): _array(e, path)
          for e in piece.findall("PointData/DataArray")}
    cd = {e.get("Name"): _array(e, path)
          for e in piece.findall("CellData/DataArray")}
    return pts, polys, len(verts), pd, cd


# ---- render ---------------------------------------------------------------------

def _shade(tris, base, light=(0.3, -0.5, 0.8)):
    """Lambert shading of face colours (N,4) for triangles (N,3,3)."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    ln = np.linalg.norm(n, axis=1)
    ln[ln == 0] = 1
    n /= ln[:, None]
    L = np.asarray(light, float)
    L /= np.linalg.norm(L)
    k = 0.35 + 0.65 * np.clip(n @ L, 0, 1)
    out = base.copy()
    out[:, :3] *= k[:, None]
    return out


def cmd_render(out, inputs, color="body", box=None, title=None, elev=22.0,
               azim=-60.0):
    matplotlib, plt = _mpl()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    if not inputs:
        raise UsageError("render: no input .vtp file")
    fig = plt.figure(figsize=(7, 6), dpi=100)
    ax = fig.add_subplot(111, projection="3d")
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    speed_range = None
    grains = []
    for path in inputs:
        pts, polys, nverts, pd, cd = read_vtp(path)
        if len(pts):
            lo = np.minimum(lo, pts.min(axis=0))
            hi = np.maximum(hi, pts.max(axis=0))
        if "body_id" in pd and polys:
            grains.append((pts, polys, pd))
            if "speed" in pd:
                s = pd["speed"]
                r = (float(s.min()), float(s.max()))
                speed_range = r if speed_range is None else \
                    (min(speed_range[0], r[0]), max(speed_range[1], r[1]))
        elif polys:        # walls
            faces = [pts[p] for p in polys]
            pc = Poly3DCollection(faces, facecolors=(0.6, 0.6, 0.65, 0.12),
                                  edgecolors=(0.3, 0.3, 0.35, 0.6),
                                  linewidths=0.6)
            ax.add_collection3d(pc)
        elif nverts or len(pts):   # point cloud (contacts)
            ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c="red", s=12,
                       depthshade=False)
    cmap_body = matplotlib.colormaps["tab20"]
    cmap_speed = matplotlib.colormaps["viridis"]
    mappable = None
    for pts, polys, pd in grains:
        tri = np.array([p for p in polys if len(p) == 3], dtype=np.int64)
        if tri.size == 0:
            continue
        faces = pts[tri]
        first = tri[:, 0]
        if color == "speed" and "speed" in pd:
            lo_s, hi_s = speed_range
            span = hi_s - lo_s if hi_s > lo_s else 1.0
            base = cmap_speed((pd["speed"][first] - lo_s) / span)
            if mappable is None:
                mappable = matplotlib.cm.ScalarMappable(
                    norm=matplotlib.colors.Normalize(lo_s, lo_s + span),
                    cmap=cmap_speed)
        else:
            key = "shape_id" if color == "shape" and "shape_id" in pd \
                else "body_id"
            k = pd[key][first].astype(np.int64)
            # tab20 holds dark/light pairs: take the dark ones first, so
            # that neighbouring ids differ clearly
            base = cmap_body(((2 * k + (k // 10) % 2) % 20) / 19.999)
        fc = _shade(faces, np.asarray(base, float))
        ax.add_collection3d(Poly3DCollection(faces, facecolors=fc,
                                             edgecolors="none"))
    if box is not None:
        lo = np.array(box[0::2], float)
        hi = np.array(box[1::2], float)
    if not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)):
        lo, hi = -np.ones(3), np.ones(3)
    span = np.maximum(hi - lo, 1e-12 * max(1.0, float(np.abs(hi).max())))
    ax.set_xlim(lo[0], lo[0] + span[0])
    ax.set_ylim(lo[1], lo[1] + span[1])
    ax.set_zlim(lo[2], lo[2] + span[2])
    ax.set_box_aspect(tuple(span / span.max()))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.view_init(elev=elev, azim=azim)
    if mappable is not None:
        mappable.set_array([])
        fig.colorbar(mappable, ax=ax, shrink=0.6, label="speed (m/s)")
    if title:
        ax.set_title(title)
    _save(fig, out)
    plt.close(fig)


def _save(fig, out):
    tmp = f"{out}.tmp.{os.getpid()}.png"
    try:
        fig.savefig(tmp)
        os.replace(tmp, out)
    except OSError as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise DataError(f"{out}: {e}") from None


# ---- TSV plots --------------------------------------------------------------------

def read_tsv(path):
    try:
        with open(path, encoding="utf-8") as f:
            lines = [ln.rstrip("\n") for ln in f if ln.strip()]
    except OSError as e:
        raise DataError(f"{path}: {e}") from None
    lines = [ln for ln in lines if not ln.startswith("#")] or [""]
    header = lines[0].split("\t")
    rows = [ln.split("\t") for ln in lines[1:]]
    if not rows:
        raise DataError(f"{path}: no data rows")
    cols = {}
    for j, name in enumerate(header):
        vals = []
        for i, r in enumerate(rows):
            if len(r) != len(header):
                raise DataError(f"{path}: line {i + 2}: {len(r)} fields, "
                                f"header has {len(header)}")
            try:
                vals.append(float(r[j]))
            except ValueError:
                vals = None
                break
        if vals is not None:
            cols[name] = np.array(vals)
    return header, cols


def _pick(cols, names, path):
    for n in names:
        if n not in cols:
            raise DataError(f"{path}: no numeric column '{n}' (have: "
                            f"{', '.join(cols)})")
    return names


def cmd_lines(out, inputs, x=None, y=None, xlabel=None, ylabel=None,
              title=None, logy=False):
    _, plt = _mpl()
    if len(inputs) != 1:
        raise UsageError("lines: exactly one input TSV file")
    path = inputs[0]
    header, cols = read_tsv(path)
    if not cols:
        raise DataError(f"{path}: no numeric columns")
    xn = x or next(h for h in header if h in cols)
    _pick(cols, [xn], path)
    yn = y.split(",") if y else [h for h in header if h in cols and h != xn]
    _pick(cols, yn, path)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    for n in yn:
        ax.plot(cols[xn], cols[n], label=n, lw=1.5)
    ax.set_xlabel(xlabel or xn)
    if ylabel:
        ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    if len(yn) > 1:
        ax.legend()
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save(fig, out)
    plt.close(fig)


def cmd_hist(out, inputs, col=None, bins=None, xlabel=None, title=None):
    _, plt = _mpl()
    if len(inputs) != 1:
        raise UsageError("hist: exactly one input TSV file")
    path = inputs[0]
    header, cols = read_tsv(path)
    names = col.split(",") if col else [h for h in header if h in cols]
    _pick(cols, names, path)
    if not names:
        raise DataError(f"{path}: no numeric columns")
    data = [cols[n][np.isfinite(cols[n])] for n in names]
    allv = np.concatenate(data)
    if allv.size == 0:
        raise DataError(f"{path}: no finite values")
    if bins is None and np.all(allv == np.round(allv)) and \
            allv.max() - allv.min() <= 500:
        edges = np.arange(allv.min() - 0.5, allv.max() + 1.5)
    else:
        edges = np.histogram_bin_edges(allv, bins=bins or 30)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    for n, d in zip(names, data):
        ax.hist(d, bins=edges, histtype="stepfilled" if len(names) == 1
                else "step", lw=1.5, label=f"{n} (n={d.size}, mean "
                f"{d.mean():.3g})")
    ax.set_xlabel(xlabel or (names[0] if len(names) == 1 else "value"))
    ax.set_ylabel("count")
    ax.legend()
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save(fig, out)
    plt.close(fig)


# ---- command line -------------------------------------------------------------

OPTS = {
    "render": {"--color": str, "--box": str, "--title": str, "--elev": float,
               "--azim": float},
    "lines": {"--x": str, "--y": str, "--xlabel": str, "--ylabel": str,
              "--title": str, "--logy": None},
    "hist": {"--col": str, "--bins": int, "--xlabel": str, "--title": str},
}


def run(argv):
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        if not argv:
            raise UsageError("no command")
        return
    cmd, rest = argv[0], argv[1:]
    if cmd == "batch":
        quiet = "-q" in rest
        rest = [a for a in rest if a != "-q"]
        if len(rest) != 1:
            raise UsageError("batch: one job file")
        try:
            with open(rest[0], encoding="utf-8") as f:
                jobs = [ln.rstrip("\n") for ln in f if ln.strip()]
        except OSError as e:
            raise DataError(f"{rest[0]}: {e}") from None
        for i, ln in enumerate(jobs):
            try:
                run(ln.split("\t"))
            except (UsageError, DataError) as e:
                raise type(e)(f"{rest[0]}: job {i + 1}: {e}") from None
        return
    if cmd not in OPTS:
        raise UsageError(f"unknown command '{cmd}' (render, lines, hist, "
                         "batch)")
    kw, pos, i = {}, [], 0
    while i < len(rest):
        a = rest[i]
        if a.startswith("--"):
            if a not in OPTS[cmd]:
                raise UsageError(f"{cmd}: unknown option {a}")
            conv = OPTS[cmd][a]
            if conv is None:
                kw[a[2:]] = True
            else:
                if i + 1 >= len(rest):
                    raise UsageError(f"{cmd}: option {a}: missing argument")
                try:
                    kw[a[2:]] = conv(rest[i + 1])
                except ValueError:
                    raise UsageError(f"{cmd}: option {a}: bad value "
                                     f"'{rest[i + 1]}'") from None
                i += 1
        else:
            pos.append(a)
        i += 1
    outs = [p for p in pos if p.lower().endswith(".png")]
    if len(outs) != 1:
        raise UsageError(f"{cmd}: exactly one output file ending in .png "
                         f"(got {len(outs)})")
    inputs = [p for p in pos if p not in outs]
    if cmd == "render":
        if "color" in kw and kw["color"] not in ("body", "speed", "shape"):
            raise UsageError("render: --color body, speed or shape")
        if "box" in kw:
            try:
                b = [float(v) for v in kw["box"].split(",")]
            except ValueError:
                b = []
            if len(b) != 6 or not all(math.isfinite(v) for v in b):
                raise UsageError("render: --box needs 6 numbers "
                                 "X0,X1,Y0,Y1,Z0,Z1")
            kw["box"] = b
        cmd_render(outs[0], inputs, **kw)
    elif cmd == "lines":
        cmd_lines(outs[0], inputs, **kw)
    else:
        cmd_hist(outs[0], inputs, **kw)


def main():
    try:
        run(sys.argv[1:])
    except UsageError as e:
        print(f"{PROG}: {e}\nTry '{PROG} --help' for more information.",
              file=sys.stderr)
        return 2
    except DataError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
