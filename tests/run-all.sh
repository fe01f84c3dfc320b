#!/usr/bin/env bash
# The whole test suite, on a fresh machine: installs what the tests need
# (tests/setup.sh), then runs the Rust tests (unit, property, golden, and the
# end-to-end binary with real gRPC, ROS master, PostgreSQL), the Python and C++
# client tests, the bounded coverage-guided fuzzing (fuzz/run.sh), and the
# container smoke test.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tests/setup.sh
echo "== cargo build"
cargo build --workspace --locked --bins
echo "== cargo test"
cargo test --workspace --locked --no-fail-fast
echo "== fuzz"
bash fuzz/run.sh 30
echo "== python client"
bash clients/python/test.sh
echo "== c++ client"
bash clients/cpp/test.sh
echo "== container"
bash deploy/ci.sh
echo "== all suites passed"
