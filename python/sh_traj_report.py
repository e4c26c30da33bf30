#!/usr/bin/python3
"""sh_traj_report.py -- events of an shdda trajectory (docs/FORMATS.md) as a
short text report: first step each pair of bodies (or body and wall) carries
a contact force, first step each body touches any wall, the number of
contacts per step, energies and the largest overlap.

    sh_traj_report.py TRAJ.h5 [--paper 5.2|5.3]

With --paper the report puts the paper's numbers beside ours (Fan et al.
2019, Sec. 5.2: grains touch near step 300, grain 2 reaches the front wall
near step 400, grain 1 the rear wall near step 550; Sec. 5.3: first wall
contact near step 850, the group densifies until about step 1240).
Runs on Debian's /usr/bin/python3 with python3-h5py and python3-numpy."""
import sys
import h5py
import numpy as np


def load(path):
    f = h5py.File(path, "r")
    if f.attrs.get("format", b"") not in (b"shdda-trajectory", "shdda-trajectory"):
        sys.exit(f"sh_traj_report: {path}: not an shdda trajectory")
    fr = f["frames"]
    d = {k: fr[k][...] for k in fr}
    c = {k: f["contacts"][k][...] for k in f["contacts"]}
    e = {k: f["energy"][k][...] for k in f["energy"]}
    s = {k: f["stats"][k][...] for k in f["stats"]}
    return f, d, c, e, s


def main():
    args = sys.argv[1:]
    if not args or args[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    path = args[0]
    paper = args[args.index("--paper") + 1] if "--paper" in args else None
    f, d, c, e, s = load(path)
    steps = d["step"]
    nb = d["pos"].shape[1]
    first_pair = {}
    first_wall = {}
    for fi, st in enumerate(steps):
        a0, n = d["contact_start"][fi], d["contact_count"][fi]
        for k in range(a0, a0 + n):
            if np.linalg.norm(c["force"][k]) <= 0:
                continue
            a, b = int(c["body_a"][k]), int(c["body_b"][k])
            if b >= 0:
                first_pair.setdefault((a, b), int(st))
            else:
                first_wall.setdefault(a, int(st))
                first_pair.setdefault((a, b), int(st))
    status = f.attrs.get("status", b"")
    status = status.decode() if isinstance(status, bytes) else status
    print(f"trajectory: {path}")
    print(f"status: {status}")
    print(f"bodies: {nb}, frames: {len(steps)}, last step: {int(steps[-1])}")
    ke = e["kinetic"]
    print(f"kinetic energy: start {ke[0]:.6g} J, end {ke[-1]:.6g} J, max {ke.max():.6g} J")
    print(f"largest overlap: {s['max_overlap'].max():.3g} m")
    print(f"contacts per step: max {s['n_contacts'].max()}, active max {s['n_active'].max()}")
    print(f"solver iterations per step: mean {s['iterations'].mean():.1f}, max {s['iterations'].max()}")
    bb = sorted((v, k) for k, v in first_pair.items() if k[1] >= 0)
    for st, (a, b) in bb[:10]:
        print(f"first contact force between grains {a + 1} and {b + 1}: step {st}")
    for a in sorted(first_wall):
        print(f"grain {a + 1} first touches a wall: step {first_wall[a]}")
    if paper == "5.2":
        t = bb[0][0] if bb else None
        print()
        print("| event | paper (Sec. 5.2) | shdda |")
        print("|---|---|---|")
        print(f"| grains touch | ~300 | {t} |")
        print(f"| grain 2 reaches the front wall | ~400 | {first_wall.get(1)} |")
        print(f"| grain 1 reaches the rear wall | ~550 | {first_wall.get(0)} |")
    if paper == "5.3":
        fw = min(first_wall.values()) if first_wall else None
        # densest moment: smallest bounding-box volume of all grain centres
        vols = [np.prod(p.max(axis=0) - p.min(axis=0)) for p in d["pos"]]
        dense = int(steps[int(np.argmin(vols))])
        print()
        print("| event | paper (Sec. 5.3) | shdda |")
        print("|---|---|---|")
        print(f"| first wall contact | ~850 | {fw} |")
        print(f"| densest (smallest box of the centres) | ~1240 | {dense} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
