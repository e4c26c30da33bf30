#!/usr/bin/env bats
# sh-fit: anm -> HDF5 shape file.

load helpers

@test "sh-fit --help: usage on stdout, exit 0" {
    run --separate-stderr "$SH_BIN/sh-fit" --help
    assert_success
    assert_output --partial "Usage: sh-fit"
    assert_output --partial "--from"
    assert_output --partial "--force"
    [ -z "$stderr" ]
}

@test "sh-fit --version" {
    run "$SH_BIN/sh-fit" --version
    assert_success
    assert_output --regexp '^sh-fit \(shdda\) [0-9]+\.[0-9]+'
}

@test "sh-fit: unknown option exits 2" {
    run --separate-stderr "$SH_BIN/sh-fit" --bogus "$G20001" -o g.h5
    assert_failure 2
    [[ "$stderr" == *"sh-fit: unknown option --bogus"* ]]
    assert_only_files
}

@test "sh-fit: bad or missing numbers exit 2" {
    run --separate-stderr "$SH_BIN/sh-fit" -N abc "$G20001" -o g.h5
    assert_failure 2
    [[ "$stderr" == *"-N: not an integer (abc)"* ]]
    run --separate-stderr "$SH_BIN/sh-fit" -N -3 "$G20001" -o g.h5
    assert_failure 2
    run --separate-stderr "$SH_BIN/sh-fit" "$G20001" -o g.h5 --threads x
    assert_failure 2
    [[ "$stderr" == *"--threads: not an integer (x)"* ]]
    run --separate-stderr "$SH_BIN/sh-fit" "$G20001" -o
    assert_failure 2
    [[ "$stderr" == *"missing argument"* ]]
    assert_only_files
}

@test "sh-fit: no input, no -o, -o - exit 2" {
    run "$SH_BIN/sh-fit" -o g.h5
    assert_failure 2
    run "$SH_BIN/sh-fit" "$G20001"
    assert_failure 2
    assert_output --partial "no output file"
    run "$SH_BIN/sh-fit" "$G20001" -o -
    assert_failure 2
    assert_only_files
}

@test "sh-fit: unknown --from kind and unknown suffix exit 2" {
    run --separate-stderr "$SH_BIN/sh-fit" --from stl x.stl -o g.h5
    assert_failure 2
    [[ "$stderr" == *"--from stl: unknown input kind"* ]]
    run "$SH_BIN/sh-fit" grain.foo -o g.h5
    assert_failure 2
    assert_output --partial "--from"
    run "$SH_BIN/sh-fit" grain.stl -o g.h5
    assert_failure 1
    assert_only_files
}

@test "sh-fit: missing input file exits 1, names it, writes nothing" {
    run --separate-stderr "$SH_BIN/sh-fit" --from anm nosuch-anm.dat -o g.h5
    assert_failure 1
    [[ "$stderr" == "sh-fit: nosuch-anm.dat: "* ]]
    assert_only_files
}

@test "sh-fit: truncated anm file exits 1, names the coefficient, no output" {
    head -n 500 "$G20001" > cut.dat
    run --separate-stderr "$SH_BIN/sh-fit" cut.dat -o g.h5
    assert_failure 1
    [[ "$stderr" == "sh-fit: cut.dat: "* ]]
    [[ "$stderr" == *"n=22, m=6"* ]]
    assert_only_files cut.dat
}

@test "sh-fit: file cut mid-line exits 1 naming the line" {
    head -c 20000 "$G20001" > cut.dat
    run --separate-stderr "$SH_BIN/sh-fit" cut.dat -o g.h5
    assert_failure 1
    [[ "$stderr" == "sh-fit: cut.dat: "* ]]
    [[ "$stderr" == *line* || "$stderr" == *"n="* ]]
    assert_only_files cut.dat
}

@test "sh-fit: NaN coefficient exits 1, names the line" {
    sed '10s/15.4006660476/nan/' "$G20001" > nan.dat
    grep -q nan nan.dat
    run --separate-stderr "$SH_BIN/sh-fit" nan.dat -o g.h5
    assert_failure 1
    [[ "$stderr" == "sh-fit: nan.dat: "* ]]
    [[ "$stderr" == *"line 10"* ]]
    assert_only_files nan.dat
}

@test "sh-fit: one bad input among several: exit 1, nothing written" {
    sed '3s/12.3128295797/inf/' "$G20001" > inf.dat
    run --separate-stderr "$SH_BIN/sh-fit" "$G20001" inf.dat -o g.h5
    assert_failure 1
    [[ "$stderr" == *"inf.dat: line 3"* ]]
    assert_only_files inf.dat
}

@test "sh-fit: -N above the file's degree exits 1 naming both degrees" {
    # Exit 1, not 2: the option is well-formed; it conflicts with the data.
    run --separate-stderr "$SH_BIN/sh-fit" -N 40 "$G20001" -o g.h5
    assert_failure 1
    [[ "$stderr" == "sh-fit: $G20001: "* ]]
    [[ "$stderr" == *40* && "$stderr" == *30* ]]
    assert_only_files
    run "$SH_BIN/sh-fit" -N 100 "$G20001" -o g.h5
    assert_failure 2
}

@test "sh-fit: refuses to overwrite without --force, overwrites with it" {
    run "$SH_BIN/sh-fit" -q -N 4 "$G20001" -o g.h5
    assert_success
    assert_output ""
    sum1=$(cksum < g.h5)
    run --separate-stderr "$SH_BIN/sh-fit" -N 5 "$G20001" -o g.h5
    assert_failure 1
    [ "$stderr" = "sh-fit: g.h5: exists (use --force)" ]
    [ "$(cksum < g.h5)" = "$sum1" ]
    run "$SH_BIN/sh-fit" -N 5 "$G20001" -o g.h5 --force
    assert_success
    [ "$(cksum < g.h5)" != "$sum1" ]
    [ "$("$SH_BIN/sh-info" g.h5 | value degree)" = 6 ]
    assert_only_files g.h5
}

@test "sh-fit: summary line per shape; several inputs give several shapes" {
    run --separate-stderr "$SH_BIN/sh-fit" -N 8 "$G20001" "$G20002" -o g.h5
    assert_success
    [ "${#lines[@]}" -eq 2 ]
    [[ "${lines[0]}" == "Ottawa-sand-anm-20001: degree 9 (anm degree 8 of 30), volume "*", ESD "* ]]
    [[ "${lines[1]}" == "Ottawa-sand-anm-20002: "* ]]
    run "$SH_BIN/sh-info" g.h5
    assert_success
    [ "$(grep -c '^name: ' <<<"$output")" -eq 2 ]
    assert_line "name: Ottawa-sand-anm-20002"
}

@test "sh-fit: the same file twice gets distinct shape names" {
    cp "$G20001" a-anm.dat
    run --separate-stderr "$SH_BIN/sh-fit" -N 3 a-anm.dat a-anm.dat -o g.h5
    assert_success
    [[ "$stderr" == *"warning"* ]]
    run "$SH_BIN/sh-info" g.h5
    assert_line "name: a-anm"
    assert_line "name: a-anm-2"
}

@test "sh-fit -> sh-info round trip: V(20001, N=16) = 1.016771e7" {
    run "$SH_BIN/sh-fit" --from anm -N 16 "$G20001" -o g.h5
    assert_success
    run "$SH_BIN/sh-info" g.h5
    assert_success
    assert_line "kind: shape"
    assert_line "format_version: 1"
    assert_line "name: Ottawa-sand-anm-20001"
    assert_line "degree: 17"
    v=$(value volume <<<"$output")
    close "$v" 1.016771e7 1e-6 || { echo "volume $v"; false; }
    a=$(value area <<<"$output")
    close "$a" 2.975669e5 1e-4 || { echo "area $a"; false; }
    e=$(value esd <<<"$output")
    close "$e" 268.79 2e-5 || { echo "esd $e"; false; }
}

@test "sh-fit: HDF5 file has format_version 1 and the documented attributes" {
    "$SH_BIN/sh-fit" -q -N 6 "$G20001" -o g.h5
    run "$PYTHON" - g.h5 "$G20001" <<'PY'
import sys, h5py
path, src = sys.argv[1], sys.argv[2]
def s(v):
    return v.decode() if isinstance(v, bytes) else str(v)
with h5py.File(path, "r") as f:
    a = f.attrs
    assert int(a["format_version"]) == 1, a["format_version"]
    assert "shape" in s(a["format"]), a["format"]
    assert s(a["format"]) == "shdda-shape", a["format"]
    for k in ("sh_convention", "coef_ordering", "length_unit", "history",
              "creator", "inputs"):
        assert k in a, "missing root attribute " + k
    # provenance: the full command line and the input file
    assert "sh-fit -q -N 6 " + src + " -o g.h5" in s(a["history"]), a["history"]
    assert s(a["inputs"]) == src, a["inputs"]
    assert s(a["length_unit"]) == "file units"
    g = f["shapes/0"]
    assert int(g.attrs["degree"]) == 7
    assert s(g.attrs["name"]) == "Ottawa-sand-anm-20001"
    assert s(g.attrs["length_unit"]) == "file units"
    assert s(g.attrs["source"]) == src
    assert g["coef"].shape == (3, 64), g["coef"].shape
    assert g["coef_chart2"].shape == (3, 64)
    for k in ("volume", "centroid", "inertia", "principal_moments",
              "principal_axes", "area", "bbox", "esd", "sphericity"):
        assert k in g["mass"], "missing mass/" + k
    assert len(f["shapes"]) == 1
print("ok")
PY
    assert_success
    assert_output "ok"
}

@test "sh-fit: -v reports degrees on stderr; --threads and --seed accepted" {
    run --separate-stderr "$SH_BIN/sh-fit" -v --threads 1 --seed 7 -N 2 "$G20001" -o g.h5
    assert_success
    [[ "$stderr" == *"anm degree 2 (file degree 30)"* ]]
}

@test "sh-fit: symmetry violation warns on stderr (not with -q), still fits" {
    sed '4s/4.8117368257/4.9117368257/' "$G20001" > sym-anm.dat
    run --separate-stderr "$SH_BIN/sh-fit" -N 4 sym-anm.dat -o g.h5
    assert_success
    [[ "$stderr" == "sh-fit: sym-anm.dat: warning: 1 coefficient pair violates"* ]]
    [[ "$stderr" == *"0.1"* ]]
    [[ "$output" == "sym-anm: degree 5 "* ]]
    run --separate-stderr "$SH_BIN/sh-fit" -q -N 4 sym-anm.dat -o g.h5 --force
    assert_success
    [ -z "$output" ] && [ -z "$stderr" ]
}
