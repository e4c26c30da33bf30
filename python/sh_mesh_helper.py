#!/usr/bin/python3
"""sh_mesh_helper.py -- meshio bridge for shdda's sh-fit (run by Debian's
/usr/bin/python3 with python3-meshio).

  sh_mesh_helper.py read FILE [FORMAT]   FILE (any format meshio reads) ->
                                         "shdda-mesh 1" stream on stdout
  sh_mesh_helper.py write FILE [FORMAT]  "shdda-mesh 1" stream on stdin ->
                                         FILE in any format meshio writes

The stream (docs/FORMATS.md section 3): one ASCII line
"shdda-mesh 1 NV NT\\n", then NV x 3 float64 little-endian vertex
coordinates, then NT x 3 int32 little-endian 0-based vertex indices
(triangles).  Surface cells are triangulated (polygons by a fan); volume
cells (tetra, hexahedron, wedge, pyramid) contribute their boundary faces
(faces that belong to exactly one cell).  Lines and vertices are ignored.
Errors go to stderr (last line: the reason) with exit status 1.
"""
import sys

import numpy as np

FACES = {  # local faces of volume cells, outward for meshio's node order
    "tetra": [(0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2)],
    "hexahedron": [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5),
                   (2, 3, 7, 6), (3, 0, 4, 7)],
    "wedge": [(0, 2, 1), (3, 4, 5), (0, 1, 4, 3), (1, 2, 5, 4), (2, 0, 3, 5)],
    "pyramid": [(0, 3, 2, 1), (0, 1, 4), (1, 2, 4), (2, 3, 4), (3, 0, 4)],
}
SURFACE = {"triangle": 3, "quad": 4, "polygon": None}


def fan(poly):
    return [(poly[0], poly[i], poly[i + 1]) for i in range(1, len(poly) - 1)]


def triangles(mesh):
    tris = []
    vol_faces = []
    for block in mesh.cells:
        kind, data = block.type, block.data
        base = kind.split("-")[0].rstrip("0123456789") if kind.startswith("polygon") else kind
        if kind == "triangle":
            tris.append(np.asarray(data, dtype=np.int64))
        elif kind == "quad" or kind.startswith("polygon"):
            for poly in np.asarray(data):
                tris.append(np.asarray(fan(list(poly)), dtype=np.int64))
        elif kind in FACES:
            for cell in np.asarray(data):
                for f in FACES[kind]:
                    vol_faces.append(tuple(int(cell[i]) for i in f))
        del base
    if vol_faces:
        count = {}
        for f in vol_faces:
            key = tuple(sorted(f))
            count[key] = count.get(key, 0) + 1
        for f in vol_faces:
            if count[tuple(sorted(f))] == 1:
                tris.append(np.asarray(fan(list(f)), dtype=np.int64))
    if not tris:
        raise ValueError("no surface or volume cells (found: %s)"
                         % ", ".join(b.type for b in mesh.cells) or "none")
    return np.concatenate([t.reshape(-1, 3) for t in tris])


def read(path, fmt=None):
    import meshio
    mesh = meshio.read(path, file_format=fmt)
    pts = np.asarray(mesh.points, dtype="<f8")
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError("points of shape %s" % (pts.shape,))
    if pts.shape[1] == 2:
        raise ValueError("2-D mesh: a closed surface in 3-D is needed")
    tri = triangles(mesh)
    if tri.min() < 0 or tri.max() >= len(pts):
        raise ValueError("cell refers to a missing point")
    out = sys.stdout.buffer
    out.write(b"shdda-mesh 1 %d %d\n" % (len(pts), len(tri)))
    out.write(np.ascontiguousarray(pts).tobytes())
    out.write(np.ascontiguousarray(tri, dtype="<i4").tobytes())
    out.flush()


def write(path, fmt=None):
    import meshio
    inp = sys.stdin.buffer
    hdr = inp.readline().split()
    if len(hdr) != 4 or hdr[0] != b"shdda-mesh" or hdr[1] != b"1":
        raise ValueError("stdin is not a shdda-mesh 1 stream")
    nv, nt = int(hdr[2]), int(hdr[3])
    pts = np.frombuffer(inp.read(24 * nv), dtype="<f8").reshape(nv, 3)
    tri = np.frombuffer(inp.read(12 * nt), dtype="<i4").reshape(nt, 3)
    meshio.write(path, meshio.Mesh(pts, [("triangle", tri)]), file_format=fmt)


def main(argv):
    if len(argv) < 3 or argv[1] not in ("read", "write"):
        sys.stderr.write(__doc__)
        return 2
    fmt = argv[3] if len(argv) > 3 else None
    try:
        (read if argv[1] == "read" else write)(argv[2], fmt)
    except Exception as e:  # one line for the C side's message
        msg = str(e).strip().splitlines()
        sys.stderr.write("%s: %s\n" % (type(e).__name__, msg[-1] if msg else ""))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
