"""Cross-check shdda's cone contact solvers against Siconos (Debian's
python3-siconos, fc3d NSGS) on the same frictional contact problem
u = W r + q (written by build/tests/test_ccp --dump FILE: W, q, mu, then one
line of reactions per shdda solver: projected Gauss-Seidel, then APGD).
Exits 1 if any solver's reactions differ by more than 1e-8 of their scale:
all solve the exact Coulomb problem to a residual of 1e-13..1e-14 m/s, whose
solution is unique here; on W ~ 1e-3 (m/s)/N that leaves ~1e-10 N on forces
of ~1e3 N, i.e. ~1e-13 relative, so 1e-8 is a wide margin."""
import sys, numpy as np
import siconos.numerics as sn
lines = [l for l in open(sys.argv[1]).read().split("\n") if l.strip()]
nc = int(lines[0]); n = 3*nc
W = np.array([[float(x) for x in lines[1+i].split()] for i in range(n)])
q = np.array([float(x) for x in lines[1+n].split()])
mu = np.array([float(x) for x in lines[2+n].split()])
mine = [np.array([float(x) for x in l.split()]) for l in lines[3+n:]]
fc = sn.FrictionContactProblem(3, nc, W, q, mu)
r = np.zeros(n); u = np.zeros(n)
so = sn.SolverOptions(sn.SICONOS_FRICTION_3D_NSGS)
so.dparam[sn.SICONOS_DPARAM_TOL] = 1e-14
so.iparam[sn.SICONOS_IPARAM_MAX_ITER] = 100000
info = sn.fc3d_nsgs(fc, r, u, so)
print("info", info, "iter", so.iparam[sn.SICONOS_IPARAM_ITER_DONE], "err", so.dparam[sn.SICONOS_DPARAM_RESIDU])
scale = np.max(np.abs(r)); ok = info == 0 and len(mine) >= 1
for name, rm in zip(["pgs", "apgd"], mine):
    d = np.max(np.abs(r - rm))
    print(name, "max |r - rmine|", d, "scale", scale)
    ok = ok and d <= 1e-8 * scale
sys.exit(0 if ok else 1)
