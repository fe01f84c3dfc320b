#!/usr/bin/env bash
# The whole test suite, on a fresh machine: installs what the tests need
# (tests/setup.sh), then runs the Rust tests (unit, property, golden, and the
# end-to-end binary with real gRPC, ROS master, PostgreSQL), the Python and C++
# client tests, the bounded coverage-guided fuzzing (fuzz/run.sh), and the
# container smoke test. Each suite prints its wall-clock time, and a table of
# all of them is printed at the end, so a slow suite is seen before CI's limit.
set -euo pipefail
cd "$(dirname "$0")/.."

times=()
suite() {
    local name=$1
    shift
    echo "== $name"
    local start=$SECONDS
    "$@"
    local took=$((SECONDS - start))
    echo "== $name took ${took} s"
    times+=("$(printf '%-14s %5d s' "$name" "$took")")
}

suite setup bash tests/setup.sh
suite "cargo build" cargo build --workspace --locked --bins
suite "cargo test" cargo test --workspace --locked --no-fail-fast
suite fuzz bash fuzz/run.sh 30
suite "python client" bash clients/python/test.sh
suite "c++ client" bash clients/cpp/test.sh
suite container bash deploy/ci.sh
echo "== suite times"
printf '%s\n' "${times[@]}"
echo "== all suites passed in ${SECONDS} s"
