#!/usr/bin/env bash
# The project's test command: every crate's unit and integration tests, release build (the
# geometry tests do real work); then the Python tests (the `boxoverlap` package against
# NumPy/SciPy and the CLI; scripts/ray_overlap.py on a local, loopback-only Ray cluster,
# against the release binary); then one closing line with the totals.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# OpenCV for crates/localize, libtorch for crates/model, Ray and pytest for the Python tests
# (no-ops once installed), and the Python package (rebuilt each time: it is the code under test).
bash scripts/install-system-deps.sh
bash scripts/setup-libtorch.sh
bash scripts/setup-ray.sh
bash scripts/setup-python.sh
log=$(mktemp)
# Tests that skip for want of ../shared/data record themselves here (crates/testdata).
export BOXOVERLAP_SKIPPED=$(mktemp)
trap 'rm -f "$log" "$BOXOVERLAP_SKIPPED"' EXIT
status=0
cargo test --workspace --exclude boxoverlap-python --release --locked --no-fail-fast --lib --bins --tests "$@" 2>&1 | tee "$log" || status=$?
passed=$(grep -Eo '^test result: .* ([0-9]+) passed' "$log" | grep -Eo '[0-9]+ passed' | awk '{s += $1} END {print s + 0}')
failed=$(grep -Eo '[0-9]+ failed;' "$log" | awk '{s += $1} END {print s + 0}')
# A test binary that cannot start (a library it links is missing) prints no result line: count
# it from cargo's "test failed" lines beyond those of binaries whose tests failed.
unstarted=$(( $(grep -c '^error: test failed, to rerun pass' "$log" || true) - $(grep -c '^test result: FAILED' "$log" || true) ))
if [ "$unstarted" -gt 0 ]; then
    echo "error: $unstarted Rust test binar$([ "$unstarted" = 1 ] && echo y || echo ies) did not run (see above)" >&2
    failed=$((failed + unstarted))
fi
skipped=$(wc -l < "$BOXOVERLAP_SKIPPED")
if [ "$skipped" != "0" ]; then
    echo "Rust tests that skipped for want of real data:" >&2
    cat "$BOXOVERLAP_SKIPPED" >&2
    if [ -d ../shared/data ]; then
        echo "error: ../shared/data is here, so a skip is a failure" >&2
        status=1
    fi
fi
# The Python tests drive the binary itself.
cargo build --release --locked --bin boxoverlap
pylog=$(mktemp)
# pytest keeps its last three runs' temporary folders (gigabytes of overlap outputs and
# models): this run's go in one folder that leaves with it.
pytmp=$(mktemp -d)
trap 'rm -rf "$log" "$pylog" "$BOXOVERLAP_SKIPPED" "$pytmp"' EXIT
.venv/bin/python -m pytest tests/python -q -p no:cacheprovider --basetemp "$pytmp/pytest" 2>&1 | tee "$pylog" || status=$?
py_passed=$(grep -Eo '[0-9]+ passed' "$pylog" | tail -n 1 | grep -Eo '[0-9]+' || echo 0)
py_failed=$(grep -Eo '[0-9]+ failed' "$pylog" | tail -n 1 | grep -Eo '[0-9]+' || echo 0)
py_skipped=$(grep -Eo '[0-9]+ skipped' "$pylog" | tail -n 1 | grep -Eo '[0-9]+' || echo 0)
if [ "$py_skipped" != "0" ]; then
    echo "error: $py_skipped Python test(s) skipped; they must run here" >&2
    status=1
fi
echo
echo "Rust: ${passed} passed, ${failed} failed, ${skipped} skipped (real data missing); Python: ${py_passed} passed, ${py_failed} failed, ${py_skipped} skipped"
echo "$((passed + py_passed)) passed, $((failed + py_failed)) failed"
exit "$status"
