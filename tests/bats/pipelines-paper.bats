#!/usr/bin/env bats
# The paper's Sec. 5.3 and the open-format pipeline, shortened for CI (the
# full runs: pipelines/paper-5.3-hourglass.sh with its defaults, make demo).
load helpers

@test "pipelines/paper-5.3-hourglass.sh: 12 grains, 600 steps, report and pictures" {
    run "$REPO_ROOT/pipelines/paper-5.3-hourglass.sh" out 600 12
    assert_success
    assert_output --partial "| first wall contact | ~850 |"
    [ -f out/report.md ]
    [ -f out/vtk/trajectory.pvd ]
    ls out/vtk/grains_*.png > /dev/null
    [ -f out/vtk/energy.png ]
}

@test "pipelines/swap-stage-python-shape.sh: a shape written by h5py goes through the whole pipeline" {
    run "$REPO_ROOT/pipelines/swap-stage-python-shape.sh" out
    assert_success
    assert_output --partial "ellipsoid volume"
    [ -f out/traj.h5 ]
    [ -f out/vtk/trajectory.pvd ]
}
