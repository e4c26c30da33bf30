#!/usr/bin/env bats
# sh-info: describe shape files and anm files.

load helpers

setup_file() {
    # one fitted grain shared by the tests of this file
    "$SH_BIN/sh-fit" -q -N 16 "$G20001" -o "$BATS_FILE_TMPDIR/g16.h5"
}

@test "sh-info --help: usage on stdout, exit 0" {
    run --separate-stderr "$SH_BIN/sh-info" --help
    assert_success
    assert_output --partial "Usage: sh-info"
    assert_output --partial "--json"
    [ -z "$stderr" ]
}

@test "sh-info --version" {
    run "$SH_BIN/sh-info" --version
    assert_success
    assert_output --regexp '^sh-info \(shdda\) [0-9]+\.[0-9]+'
}

@test "sh-info: unknown option and no input exit 2" {
    run "$SH_BIN/sh-info" --bogus x.h5
    assert_failure 2
    assert_output --partial "unknown option --bogus"
    run "$SH_BIN/sh-info" -x x.h5
    assert_failure 2
    run "$SH_BIN/sh-info"
    assert_failure 2
    assert_output --partial "no input file"
}

@test "sh-info: missing file exits 1 and names it" {
    run --separate-stderr "$SH_BIN/sh-info" nosuch.h5
    assert_failure 1
    [[ "$stderr" == "sh-info: nosuch.h5: "* ]]
}

@test "sh-info: random bytes exit 1 with a clear message" {
    head -c 4096 /dev/urandom > junk.h5
    run --separate-stderr "$SH_BIN/sh-info" junk.h5
    assert_failure 1
    [[ "$stderr" == "sh-info: junk.h5: not an HDF5 file"* ]]
    head -c 4096 /dev/urandom > junk.bin
    run --separate-stderr "$SH_BIN/sh-info" junk.bin
    assert_failure 1
    [[ "$stderr" == "sh-info: junk.bin: "* ]]
}

@test "sh-info: HDF5 file truncated to half exits 1 with a clear message" {
    f=$BATS_FILE_TMPDIR/g16.h5
    size=$(stat -c %s "$f")
    head -c $((size / 2)) "$f" > half.h5
    run --separate-stderr "$SH_BIN/sh-info" half.h5
    assert_failure 1
    [[ "$stderr" == "sh-info: half.h5: "* ]]
    [ "$(wc -l <<<"$stderr")" -le 2 ]
    run "$SH_BIN/sh-info" --json half.h5
    assert_failure 1
}

@test "sh-info: all documented keys, in order" {
    run --separate-stderr "$SH_BIN/sh-info" "$BATS_FILE_TMPDIR/g16.h5"
    assert_success
    keys=$(awk -F': ' 'NF { print $1 }' <<<"$output" | tr '\n' ' ')
    [ "$keys" = "file kind format_version index name degree length_unit volume area centroid inertia principal_axes bbox esd sphericity r_min r_max " ]
    # vectors: 3 centroid, 3 moments ascending, 9 axes, 6 bbox numbers
    [ "$(value centroid <<<"$output" | wc -w)" -eq 3 ]
    [ "$(value principal_axes <<<"$output" | wc -w)" -eq 9 ]
    [ "$(value bbox <<<"$output" | wc -w)" -eq 6 ]
    value inertia <<<"$output" | awk '{ exit !($1 > 0 && $1 <= $2 && $2 <= $3) }'
    value bbox <<<"$output" | awk '{ exit !($1 < $2 && $3 < $4 && $5 < $6) }'
    r0=$(value r_min <<<"$output"); r1=$(value r_max <<<"$output")
    awk -v a="$r0" -v b="$r1" 'BEGIN { exit !(a > 0 && a < b) }'
}

@test "sh-info --json parses and matches the text output" {
    f=$BATS_FILE_TMPDIR/g16.h5
    run --separate-stderr "$SH_BIN/sh-info" --json "$f" "$f"
    assert_success
    "$PYTHON" -c 'import json,sys; json.load(sys.stdin)' <<<"$output"
    v=$("$SH_BIN/sh-info" "$f" | value volume)
    "$PYTHON" -c '
import json, sys
d = json.load(sys.stdin)
assert isinstance(d, list) and len(d) == 2, d
s = d[0]
assert s["kind"] == "shape" and s["format_version"] == 1 and s["degree"] == 17
assert len(s["centroid"]) == 3 and len(s["bbox"]) == 6
assert len(s["principal_axes"]) == 3 and all(len(a) == 3 for a in s["principal_axes"])
assert abs(s["volume"] - float(sys.argv[1])) <= 1e-9 * s["volume"], (s["volume"], sys.argv[1])
' "$v" <<<"$output"
}

@test "sh-info: VCCTL anm file directly, with and without -N" {
    run --separate-stderr "$SH_BIN/sh-info" -N 16 "$G20001"
    assert_success
    assert_line "kind: anm"
    assert_line "anm_degree: 16"
    assert_line "file_degree: 30"
    assert_line "degree: 17"
    close "$(value volume <<<"$output")" 1.016771e7 1e-6
    run --separate-stderr "$SH_BIN/sh-info" "$G20001"
    assert_success
    assert_line "anm_degree: 30"
    close "$(value volume <<<"$output")" 1.025196e7 1e-6
    run --separate-stderr "$SH_BIN/sh-info" -N 40 "$G20001"
    assert_failure 1
    [[ "$stderr" == *40*30* ]]
}

@test "sh-info: a bad file among good ones: others still described, exit 1" {
    run --separate-stderr "$SH_BIN/sh-info" "$BATS_FILE_TMPDIR/g16.h5" nosuch.h5
    assert_failure 1
    assert_line "kind: shape"
    [[ "$stderr" == *"nosuch.h5"* ]]
}

@test "sh-info -o: text output to a file, no overwrite without --force" {
    f=$BATS_FILE_TMPDIR/g16.h5
    run "$SH_BIN/sh-info" -o info.txt "$f"
    assert_success
    assert_output ""
    grep -q '^volume: ' info.txt
    run --separate-stderr "$SH_BIN/sh-info" -o info.txt "$f"
    assert_failure 1
    [ "$stderr" = "sh-info: info.txt: exists (use --force)" ]
    run "$SH_BIN/sh-info" --force --json -o info.txt "$f"
    assert_success
    "$PYTHON" -c 'import json,sys; json.load(open(sys.argv[1]))' info.txt
    # a failing input leaves no output file and no temporary
    run "$SH_BIN/sh-info" -o bad.txt "$f" nosuch.h5
    assert_failure 1
    assert_only_files info.txt
}

@test "sh-info: an incomplete scene file is rejected (exit 1, names the file and what is wrong)" {
    "$PYTHON" -c '
import h5py, sys
with h5py.File(sys.argv[1], "w") as f:
    f.attrs["format"] = "shdda-scene"
    f.attrs["format_version"] = 1
' scene.h5
    run --separate-stderr "$SH_BIN/sh-info" scene.h5
    assert_failure 1
    [[ "$stderr" == "sh-info: scene.h5: "* ]]
    [[ "$stderr" == *"length_unit"* ]]
}
