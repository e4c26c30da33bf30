#!/usr/bin/env bats
# The default contact solver (isotropic Coulomb cone, projected Gauss-Seidel)
# against Siconos' fc3d NSGS on the same frictional contact problems.
load helpers

@test "cone solver reactions equal Siconos fc3d on a 14-contact frictional problem" {
    run "$SH_BIN/../tests/test_ccp" --dump "$BATS_TEST_TMPDIR/p.txt"
    assert_success
    run "$PYTHON" "$REPO_ROOT/tests/siconos_check.py" "$BATS_TEST_TMPDIR/p.txt"
    assert_success
    assert_output --partial "info 0"
}
