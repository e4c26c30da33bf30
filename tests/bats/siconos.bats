#!/usr/bin/env bats
# The cone contact solvers (isotropic Coulomb cone: projected Gauss-Seidel and
# APGD) against Siconos' fc3d NSGS on the same frictional contact problem.
load helpers

@test "cone solvers (PGS, APGD) reactions equal Siconos fc3d on a 14-contact frictional problem" {
    run "$SH_BIN/../tests/test_ccp" --dump "$BATS_TEST_TMPDIR/p.txt"
    assert_success
    run "$PYTHON" "$REPO_ROOT/tests/siconos_check.py" "$BATS_TEST_TMPDIR/p.txt"
    assert_success
    assert_output --partial "info 0"
    assert_output --partial "apgd max"
}
