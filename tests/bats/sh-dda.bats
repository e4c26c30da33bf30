#!/usr/bin/env bats
# sh-dda: usage, bad input, failure with a valid partial trajectory,
# bit-identical restart, the same result at any --threads, and the paper's
# Sec. 5.2 pipeline (shortened).
load helpers

# two unit-sphere grains flying at each other in a box (the paper's 5.2)
make_scene() {
    "$SH_BIN/sh-fit" -q -N 8 "$G20001" "$G20002" -o g.h5
    printf '%s\n' '-1 0 0 1 0 0 0 1 0 0' '1 0 0 1 0 0 0 -1 0 0' > pos.tsv
    "$SH_BIN/sh-pack" -q g.h5 --positions pos.tsv --unit-sphere --orient identity \
        --wall-box 4.4,2.6,2.6 --dt 0.001 --steps "${1:-200}" -o scene.h5
}

h5val() { # h5val FILE EXPR : evaluate a python expression on h5py file f
    "$PYTHON" -c "import h5py, numpy as np; f = h5py.File('$1', 'r'); print($2)"
}

@test "sh-dda --help and --version" {
    run "$SH_BIN/sh-dda" --help
    assert_success
    assert_output --partial "Usage: sh-dda"
    assert_output --partial "--restart"
    run "$SH_BIN/sh-dda" --version
    assert_success
    assert_output --partial "sh-dda (shdda)"
}

@test "sh-dda: bad option and missing operands are usage errors (exit 2)" {
    run "$SH_BIN/sh-dda" --no-such-option x.h5 -o t.h5
    assert_failure 2
    run "$SH_BIN/sh-dda" -o t.h5
    assert_failure 2
    run "$SH_BIN/sh-dda" --solver magic x.h5 -o t.h5
    assert_failure 2
    assert_output --partial "unknown solver"
}

@test "sh-dda: missing and corrupt scene files: exit 1, message names the file, no output" {
    run "$SH_BIN/sh-dda" nope.h5 -o t.h5
    assert_failure 1
    assert_output --partial "nope.h5"
    head -c 3000 /dev/urandom > junk.h5
    run "$SH_BIN/sh-dda" junk.h5 -o t.h5
    assert_failure 1
    assert_output --partial "junk.h5"
    [ ! -e t.h5 ]
}

@test "sh-dda: runs a scene, refuses to overwrite, overwrites with --force" {
    make_scene 100
    run "$SH_BIN/sh-dda" -q scene.h5 -o t.h5
    assert_success
    [ "$(h5val t.h5 "f.attrs['status'].decode() if isinstance(f.attrs['status'], bytes) else f.attrs['status']")" = complete ]
    [ "$(h5val t.h5 "int(f['frames/step'][-1])")" = 100 ]
    run "$SH_BIN/sh-dda" -q scene.h5 -o t.h5
    assert_failure 1
    assert_output --partial "exists"
    run "$SH_BIN/sh-dda" -q --force scene.h5 -o t.h5
    assert_success
}

@test "sh-dda: progress on stderr (steps/s, contacts, largest overlap, energy), none with -q" {
    make_scene 300
    run "$SH_BIN/sh-dda" scene.h5 -o t.h5
    assert_success
    assert_output --partial "sh-dda: step 300/300"
    assert_output --partial "steps/s"
    assert_output --partial "contacts "
    assert_output --partial "overlap max "
    assert_output --partial "energy "
    run "$SH_BIN/sh-dda" -q --force scene.h5 -o t.h5
    assert_success
    assert_output ""
}

@test "sh-dda: an overlap above --d-overlap is warned about once, and the run goes on" {
    make_scene 400
    # the impact near step 260 leaves overlaps of ~1e-6 m: far above 1e-12 m
    run "$SH_BIN/sh-dda" scene.h5 --d-overlap 1e-12 -o t.h5
    assert_success
    assert_output --partial "scene.h5: warning: step "
    assert_output --partial "exceeds d_overlap 1e-12 m"
    [ "$(printf '%s\n' "$output" | grep -c 'exceeds d_overlap')" = 1 ]
    [ "$(h5val t.h5 "int(f['frames/step'][-1])")" = 400 ]
    # at the default threshold (1e-3 of the smallest radius) this run warns of nothing
    run "$SH_BIN/sh-dda" --force scene.h5 -o t.h5
    assert_success
    refute_output --partial "exceeds d_overlap"
}

@test "sh-dda: a time step too large stops with exit 1 and keeps the trajectory so far" {
    make_scene 100
    run "$SH_BIN/sh-dda" -q scene.h5 --dt 0.5 -o t.h5
    assert_failure 1
    assert_output --partial "too large"
    [ -f t.h5 ]
    run h5val t.h5 "f.attrs['status']"
    assert_output --partial "too large"
    [ "$(h5val t.h5 "len(f['frames/step'])")" -ge 1 ]
}

@test "sh-dda: a contact solver that does not converge stops with exit 1 and keeps the frames before it" {
    # one PGS sweep cannot settle the impact near step 260: the residual is
    # above the 1e-4 r_min per step the simulator accepts from a capped solver
    make_scene 400
    run "$SH_BIN/sh-dda" -q scene.h5 --max-iter 1 -o t.h5
    assert_failure 1
    assert_output --partial "scene.h5: step "
    assert_output --partial "contact solver did not converge in 1 iterations"
    # the message names the trajectory's last frame, and the file ends there
    last=$(printf '%s' "$output" | sed -n 's/.*trajectory kept up to step \([0-9]*\)).*/\1/p')
    [ -n "$last" ]
    [ "$(h5val t.h5 "int(f['frames/step'][-1])")" = "$last" ]
    run h5val t.h5 "f.attrs['status']"
    assert_output --partial "did not converge"
}

@test "sh-dda: a checkpoint with a NaN in the state is refused with exit 1 and no output" {
    make_scene 400
    "$SH_BIN/sh-dda" -q scene.h5 --steps 300 --checkpoint ck.h5 -o first.h5
    "$PYTHON" -c "import h5py, numpy as np; f = h5py.File('ck.h5', 'r+'); v = f['vel'][...]; v.flat[0] = np.nan; f['vel'][...] = v"
    run "$SH_BIN/sh-dda" -q scene.h5 --restart ck.h5 -o second.h5
    assert_failure 1
    assert_output --partial "ck.h5: checkpoint holds non-finite values"
    [ ! -e second.h5 ]
}

@test "sh-dda: --restart from a checkpoint is bit-identical to a straight run" {
    make_scene 600
    "$SH_BIN/sh-dda" -q scene.h5 --output-every 50 -o straight.h5
    "$SH_BIN/sh-dda" -q scene.h5 --steps 300 --checkpoint ck.h5 -o first.h5
    # at step 300 the grains are in contact: the checkpoint carries the
    # narrow phase's warm seeds (meta[3]), so the restart depends on them
    [ "$(h5val ck.h5 "int(f['meta'][3])")" -ge 1 ]
    # the whole state round-trips: read back and written again (no steps
    # run), every dataset is byte-identical, the warm seeds included
    "$SH_BIN/sh-dda" -q scene.h5 --restart ck.h5 --steps 300 --checkpoint ck2.h5 -o zero.h5
    run "$PYTHON" -c "import h5py; a = h5py.File('ck.h5', 'r'); b = h5py.File('ck2.h5', 'r'); print(sorted(a) == sorted(b) and 'seed_params' in a and all(a[k][...].tobytes() == b[k][...].tobytes() for k in a))"
    assert_output True
    "$SH_BIN/sh-dda" -q scene.h5 --restart ck.h5 --output-every 50 -o second.h5
    run h5val straight.h5 "f['frames/pos'][-1].tobytes().hex()"
    a=$output
    run h5val second.h5 "f['frames/pos'][-1].tobytes().hex()"
    [ "$a" = "$output" ]
    run h5val second.h5 "int(f['frames/step'][-1])"
    assert_output 600
}

@test "sh-dda: a version-1 checkpoint (no warm seeds) is refused with exit 1 and no output" {
    make_scene 400
    "$SH_BIN/sh-dda" -q scene.h5 --steps 300 --checkpoint ck.h5 -o first.h5
    # make it look like a version-1 checkpoint: meta[4] held the byte size
    # of the old per-pair cache record
    "$PYTHON" -c "import h5py; f = h5py.File('ck.h5', 'r+'); m = f['meta'][...]; m[4] = 304; f['meta'][...] = m; f.attrs['format_version'] = 1"
    run "$SH_BIN/sh-dda" -q scene.h5 --restart ck.h5 -o second.h5
    assert_failure 1
    assert_output --partial "ck.h5: checkpoint format version 1"
    [ ! -e second.h5 ]
}

@test "sh-dda: the same trajectory at 1 and 2 threads" {
    make_scene 400
    "$SH_BIN/sh-dda" -q scene.h5 --threads 1 -o t1.h5
    "$SH_BIN/sh-dda" -q scene.h5 --threads 2 -o t2.h5
    run h5val t1.h5 "f['frames/pos'][...].tobytes().hex()[:4000] + str(f['frames/quat'][-1])"
    a=$output
    run h5val t2.h5 "f['frames/pos'][...].tobytes().hex()[:4000] + str(f['frames/quat'][-1])"
    [ "$a" = "$output" ]
}

@test "pipelines/paper-5.2-two-grains.sh runs (200 steps) and reports beside the paper" {
    run "$REPO_ROOT/pipelines/paper-5.2-two-grains.sh" out 200
    assert_success
    assert_output --partial "| grains touch | ~300 |"
    [ -f out/report.md ]
}

@test "sh-dda --solver apgd and --solver pgs: the same motion of the two grains" {
    # the two-grain problems have unique solutions; both solvers stop at a
    # residual of 1e-10 of the grain radius per step, so over 600 steps the
    # positions agree to ~1e-7 m; 1e-6 m is the bar (grains of radius ~1 m)
    make_scene 600
    "$SH_BIN/sh-dda" -q scene.h5 --solver pgs -o tp.h5
    "$SH_BIN/sh-dda" -q scene.h5 --solver apgd -o ta.h5
    run h5val ta.h5 "'%.3g' % np.abs(f['frames/pos'][-1] - h5py.File('tp.h5','r')['frames/pos'][-1]).max()"
    assert_success
    "$PYTHON" -c "import sys; sys.exit(0 if float('$output') <= 1e-6 else 1)"
    run h5val ta.h5 "int(np.sum(f['frames/contact_count'][()]))"
    [ "$output" -gt 0 ]
}

@test "sh-dda --one-sided-search: the same collision of two grains as the default (both sides)" {
    # one contact region between the two grains: seeding from both bodies
    # finds the same common-normal pair (polished to ~1e-15 m) as seeding
    # from one, so over 400 steps the positions agree to rounding; 1e-9 m
    # is the bar (grains of radius ~1 m)
    make_scene 400
    "$SH_BIN/sh-dda" -q scene.h5 -o tb.h5
    "$SH_BIN/sh-dda" -q scene.h5 --one-sided-search -o t1.h5
    run h5val t1.h5 "'%.3g' % np.abs(f['frames/pos'][-1] - h5py.File('tb.h5','r')['frames/pos'][-1]).max()"
    assert_success
    "$PYTHON" -c "import sys; sys.exit(0 if float('$output') <= 1e-9 else 1)"
    run h5val t1.h5 "int(np.sum(f['frames/contact_count'][()]))"
    [ "$output" -gt 0 ]
    run "$SH_BIN/sh-dda" --help
    assert_output --partial "--one-sided-search"
}
