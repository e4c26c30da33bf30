#!/usr/bin/env bats
# python/sh_bench_plots.py draws the speed-against-error pictures from the
# benchmarks' Markdown (make bench); here on a two-table excerpt.
load helpers

@test "sh_bench_plots.py: speed-vs-error and fit-error pictures from benchmark tables" {
    cat > results.md <<'MD'
| method | start | tol | converged | max err / size | mean it | max it | us/query | queries/s | speed-up vs paper HW |
|---|---|---|---|---|---|---|---|---|---|
| huwallner | 65x65 scan | 1e-05 | 19432/20000 | 1.21e-01 | 8.00 | 50 | 12.106 | 82602 | 1.0 |
| newton | k-d index | 1e-10 | 20000/20000 | 6.04e-03 | 3.70 | 15 | 7.049 | 141867 | 1.7 |
| newton | k-d index | 1e-12 | 20000/20000 | 5.04e-03 | 3.98 | 15 | 7.390 | 135312 | 1.6 |

| grain | N | RMS / r_eq | max / r_eq | volume error | fit ms |
|---|---|---|---|---|---|
| g | 2 | 1.30e-01 | 6.61e-01 | -1.85e-01 | 0.4 |
| g | 8 | 3.80e-02 | 3.57e-01 | -2.23e-02 | 4.7 |
| g | 15 | 2.76e-02 | 3.05e-01 | -1.50e-02 | 22.8 |
MD
    run "$PYTHON" "$REPO_ROOT/python/sh_bench_plots.py" results.md plots
    assert_success
    for p in plots/speed-vs-error-projection.png plots/fit-error-vs-degree.png; do
        run "$PYTHON" -c "
import sys, matplotlib.image as im, numpy as np
a = im.imread(sys.argv[1]); print(len(np.unique(a.reshape(-1, a.shape[-1]), axis=0)))" "$p"
        assert_success
        [ "$output" -gt 20 ]   # not blank: axes, text and markers give many colours
    done
    run "$PYTHON" "$REPO_ROOT/python/sh_bench_plots.py" /dev/null plots2
    assert_failure
}

@test "sh_bench_plots.py: a speed table without rows is an error, not a blank picture" {
    # bench_project printed a note between the table's header and its rows
    # until 2026-12-25: the picture came out empty and the script exited 0
    cat > results.md <<'MD'
| method | start | tol | converged | max err / size | mean it | max it | us/query | queries/s | speed-up vs paper HW |
|---|---|---|---|---|---|---|---|---|---|
(reference repaired for 1 of 20000 queries)

| huwallner | 65x65 scan | 1e-05 | 19432/20000 | 1.21e-01 | 8.00 | 50 | 12.106 | 82602 | 1.0 |
MD
    run "$PYTHON" "$REPO_ROOT/python/sh_bench_plots.py" results.md plots
    assert_failure
    [[ "$output" == *"no rows to plot"* ]]
}
