#!/usr/bin/env bats
# sh-export's files read back by VTK itself (Debian's python3-vtk9): the XML
# readers accept them without error, counts are those of the tessellation,
# and the exported closed surface encloses the grain's volume to O(h^2).
load helpers

vtkcheck() { # vtkcheck FILE.vtp -> "points cells error volume"
    "$PYTHON" - "$1" <<'PY'
import sys, vtk
r = vtk.vtkXMLPolyDataReader(); r.SetFileName(sys.argv[1]); r.Update()
pd = r.GetOutput()
tri = vtk.vtkTriangleFilter(); tri.SetInputData(pd); tri.Update()
mp = vtk.vtkMassProperties(); mp.SetInputData(tri.GetOutput()); mp.Update()
print(pd.GetNumberOfPoints(), pd.GetNumberOfCells(), r.GetErrorCode(), mp.GetVolume())
PY
}

@test "VTK reads an exported shape: counts of the 48 x 96 mesh, volume to 2 h^2" {
    "$SH_BIN/sh-fit" -q -N 10 "$G20001" -o g.h5
    "$SH_BIN/sh-export" -q g.h5 -o out --resolution 48
    run vtkcheck out/shapes.vtp
    assert_success
    read -r np nc err vol <<< "$output"
    [ "$err" = 0 ]
    [ "$np" -eq $((48 * 96 + 2)) ]
    [ "$nc" -eq $((2 * 48 * 96)) ]
    want=$("$SH_BIN/sh-info" g.h5 | value volume)
    # the inscribed mesh loses about 1.1 h^2 of the volume for this grain
    # (h = pi/48); 2 h^2 = 8.6e-3 bounds it with margin
    close "$vol" "$want" 0.0086
}

@test "VTK reads every frame of an exported trajectory and the .pvd lists them" {
    "$SH_BIN/sh-fit" -q -N 8 "$G20001" "$G20002" -o g.h5
    printf '%s\n' '-1 0 0 1 0 0 0 1 0 0' '1 0 0 1 0 0 0 -1 0 0' > pos.tsv
    "$SH_BIN/sh-pack" -q g.h5 --positions pos.tsv --unit-sphere --orient identity \
        --wall-box 4.4,2.6,2.6 --dt 0.001 --steps 100 -o scene.h5
    "$SH_BIN/sh-dda" -q scene.h5 --output-every 25 -o traj.h5
    "$SH_BIN/sh-export" -q traj.h5 -o out --resolution 16
    n=0
    for f in out/grains_*.vtp out/walls*.vtp; do
        run vtkcheck "$f"
        assert_success
        read -r np nc err vol <<< "$output"
        [ "$err" = 0 ]
        [ "$np" -gt 0 ]
        n=$((n + 1))
    done
    [ "$n" -ge 6 ]
    run "$PYTHON" -c "
import vtk
r = vtk.vtkXMLPolyDataReader(); import xml.etree.ElementTree as ET
ds = ET.parse('out/trajectory.pvd').getroot().findall('.//DataSet')
print(len(ds))"
    assert_success
    [ "$output" -ge 5 ]
}
