#!/usr/bin/env bats
# The example pipeline of the man pages runs.

load helpers

@test "pipelines/fit-anm.sh runs and writes its outputs" {
    run "$REPO_ROOT/pipelines/fit-anm.sh" out
    assert_success
    v=$(awk '$1 == "volume" { print $2 }' <<<"$output")
    close "$v" 1.016771e7 1e-6 || { echo "volume '$v'"; false; }
    [ -s out/grain.h5 ] && [ -s out/grains.h5 ] && [ -s out/grain.txt ]
    "$PYTHON" -c 'import json,sys; d = json.load(open(sys.argv[1])); assert len(d) == 3' out/grains.json
}

@test "pipelines/contacts.sh runs: pair, scene and trajectory contacts" {
    run "$REPO_ROOT/pipelines/contacts.sh" out 500
    assert_success
    assert_line "pair: 1 contacts"
    # the pair's one contact: B 290 file units along x and turned 30 degrees,
    # gap 2.963 (measured; the grains are r_max 211 and 125)
    g=$(grep -v '^#' out/pair.tsv | cut -f12)
    close "$g" 2.9631259757866 1e-9 || { echo "gap '$g'"; false; }
    # the Sec. 5.2 box: the grains near the walls, none touching them
    grep -v '^#' out/scene-contacts.tsv | awk '{ n++; if ($12 <= 0) bad++ } END { exit (bad > 0 || n < 6) }'
    # step 500: the grains have collided (at ~460): a contact within 1 mm
    grep -v '^#' out/traj-contacts.tsv | awk '$1 == 0 && $2 == 1 { n++ } END { exit n < 1 }'
}
