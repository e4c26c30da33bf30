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
