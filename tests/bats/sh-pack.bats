#!/usr/bin/env bats
# sh-pack: build scenes; sh-info on scenes.

load helpers

setup_file() {
    "$SH_BIN/sh-fit" -q -N 8 "$G20001" "$G20002" -o "$BATS_FILE_TMPDIR/g.h5"
}

@test "sh-pack --help and --version" {
    run --separate-stderr "$SH_BIN/sh-pack" --help
    assert_success
    assert_output --partial "Usage: sh-pack"
    assert_output --partial "--hourglass"
    [ -z "$stderr" ]
    run "$SH_BIN/sh-pack" --version
    assert_success
    assert_output --regexp '^sh-pack \(shdda\) [0-9]+\.[0-9]+'
}

@test "sh-pack: bad option, no output, no region exit 2" {
    run "$SH_BIN/sh-pack" --bogus
    assert_failure 2
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5"
    assert_failure 2
    assert_output --partial "no output file"
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" -n 5 -o s.h5
    assert_failure 2
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --box 1,1 -n 5 -o s.h5
    assert_failure 2
    assert_only_files
}

@test "sh-pack: missing and corrupt shape files exit 1, no output" {
    run --separate-stderr "$SH_BIN/sh-pack" nosuch.h5 --box 5,5,5 -n 2 -o s.h5
    assert_failure 1
    [[ "$stderr" == "sh-pack: nosuch.h5: "* ]]
    head -c 3000 /dev/urandom > junk.h5
    run --separate-stderr "$SH_BIN/sh-pack" junk.h5 --box 5,5,5 -n 2 -o s.h5
    assert_failure 1
    [[ "$stderr" == "sh-pack: junk.h5: not an HDF5 file"* ]]
    assert_only_files junk.h5
}

@test "sh-pack: RSA scene round trip through sh-info and h5py" {
    run "$SH_BIN/sh-pack" "$BATS_FILE_TMPDIR/g.h5" --esd 1 --box 6,6,6 -n 20 \
        --wall-box 6.2,6.2,6.2 --open-top --dt 0.001 --steps 10 \
        --gravity 0,0,-9.81 --seed 4 -o s.h5
    assert_success
    assert_output --partial "20 bodies"
    run --separate-stderr "$SH_BIN/sh-info" s.h5
    assert_success
    assert_line "kind: scene"
    assert_line "bodies: 20"
    assert_line "walls: 5"
    assert_line "gravity: 0 0 -9.81"
    f=$(value solid_fraction <<<"$output")
    # 20 grains of ESD 1 m (pi/6 m^3 each) in 216 m^3
    # (printed to 10 digits)
    close "$f" "$(awk 'BEGIN { printf "%.15g", 20 * 3.14159265358979 / 6 / 216 }')" 1e-8
    "$PYTHON" -c '
import h5py, numpy as np, sys
with h5py.File(sys.argv[1], "r") as f:
    assert f.attrs["format"] == "shdda-scene" and f.attrs["length_unit"] == "m"
    b = f["bodies"]
    q = b["quaternion"][()]
    assert q.shape == (20, 4) and np.allclose((q * q).sum(1), 1, atol=1e-12)
    p = b["position"][()]
    assert (abs(p) < 3).all()
    assert f["walls/kind"].shape == (5,) and f["run"].attrs["dt"] == 0.001
' s.h5
    # the same seed gives the same file contents
    run "$SH_BIN/sh-pack" -q "$BATS_FILE_TMPDIR/g.h5" --esd 1 --box 6,6,6 -n 20 \
        --wall-box 6.2,6.2,6.2 --open-top --dt 0.001 --steps 10 \
        --gravity 0,0,-9.81 --seed 4 -o s2.h5
    assert_success
    "$PYTHON" -c '
import h5py, numpy as np, sys
a, b = (h5py.File(x, "r")["bodies/position"][()] for x in sys.argv[1:3])
assert np.array_equal(a, b)
' s.h5 s2.h5
}

@test "sh-pack: refuses to overwrite without --force" {
    printf '0 0 0\n' > p.tsv
    run "$SH_BIN/sh-pack" -q "$BATS_FILE_TMPDIR/g.h5" --positions p.tsv -o s.h5
    assert_success
    run --separate-stderr "$SH_BIN/sh-pack" -q "$BATS_FILE_TMPDIR/g.h5" --positions p.tsv -o s.h5
    assert_failure 1
    [ "$stderr" = "sh-pack: s.h5: exists (use --force)" ]
    run "$SH_BIN/sh-pack" -q --force "$BATS_FILE_TMPDIR/g.h5" --positions p.tsv -o s.h5
    assert_success
}

@test "sh-pack: bad input gets clear errors and no output file" {
    g=$BATS_FILE_TMPDIR/g.h5
    printf '0 0 0\n0.2 0 0\n' > over.tsv
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --positions over.tsv -o s.h5
    assert_failure 1
    [[ "$stderr" == *"grain 1"*"overlaps body 0"* ]]
    printf '5 0 0\n' > out.tsv
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --positions out.tsv --wall-box 2,2,2 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"wall"* ]]
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --esd -1 --box 5,5,5 -n 3 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"-1"*"not positive"* ]]
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --shape nosuch --box 5,5,5 -n 3 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"nosuch"*"Ottawa-sand-anm-20001"* ]]
    run --separate-stderr "$SH_BIN/sh-pack" "$g" --esd 1 --box 3,3,3 --fraction 0.8 \
        --max-attempts 100 -o s.h5
    assert_failure 1
    [[ "$stderr" == *"placed"*"solid fraction"* ]]
    printf '0 0 nan\n' > nan.tsv
    run "$SH_BIN/sh-pack" "$g" --positions nan.tsv -o s.h5
    assert_failure 1
    assert_only_files over.tsv out.tsv nan.tsv
}

@test "sh-info: a corrupt scene file exits 1" {
    "$PYTHON" -c '
import h5py, sys
with h5py.File(sys.argv[1], "w") as f:
    f.attrs["format"] = "shdda-scene"
    f.attrs["format_version"] = 1
    f.attrs["length_unit"] = "mm"
' bad.h5
    run --separate-stderr "$SH_BIN/sh-info" bad.h5
    assert_failure 1
    [[ "$stderr" == *"bad.h5"*"metres"* ]]
}

@test "pipelines/paper-5.2-scene.sh and paper-5.3-scene.sh build their scenes" {
    run "$REPO_ROOT/pipelines/paper-5.2-scene.sh" o52
    assert_success
    assert_line "bodies: 2"
    assert_line "walls: 6"
    assert_line "n_steps: 1000"
    assert_line "gravity: none"
    run "$REPO_ROOT/pipelines/paper-5.3-scene.sh" o53 20
    assert_success
    assert_line "bodies: 20"
    assert_line "walls: 4"
    assert_line "n_steps: 2000"
    assert_line "gravity: 0 0 -9.81"
}
