"""Cross-check shdda's cone contact solver against Siconos (Debian's
python3-siconos, fc3d NSGS) on the same frictional contact problem
u = W r + q (written by build/tests/test_ccp --dump FILE).  Exits 1 if the
reactions differ by more than 1e-8 of their scale: both solve the exact
Coulomb problem to 1e-13..1e-14, whose solution is unique here."""
import sys, numpy as np
import siconos.numerics as sn
lines = open(sys.argv[1]).read().split("\n")
nc = int(lines[0]); n = 3*nc
W = np.array([[float(x) for x in lines[1+i].split()] for i in range(n)])
q = np.array([float(x) for x in lines[1+n].split()])
mu = np.array([float(x) for x in lines[2+n].split()])
rmine = np.array([float(x) for x in lines[3+n].split()])
fc = sn.FrictionContactProblem(3, nc, W, q, mu)
r = np.zeros(n); u = np.zeros(n)
so = sn.SolverOptions(sn.SICONOS_FRICTION_3D_NSGS)
so.dparam[sn.SICONOS_DPARAM_TOL] = 1e-14
so.iparam[sn.SICONOS_IPARAM_MAX_ITER] = 100000
info = sn.fc3d_nsgs(fc, r, u, so)
print("info", info, "iter", so.iparam[sn.SICONOS_IPARAM_ITER_DONE], "err", so.dparam[sn.SICONOS_DPARAM_RESIDU])
d = np.max(np.abs(r - rmine)); scale = np.max(np.abs(r))
print("max |r - rmine|", d, "scale", scale)
sys.exit(0 if info == 0 and d <= 1e-8 * scale else 1)
