#!/usr/bin/env bash
# Generates the Python client from proto/ and runs its tests against a real
# lfd-server (built here). Exits non-zero on any failure, including "no tests
# collected" (pytest exit 5).
set -euo pipefail
cd "$(dirname "$0")"
ROOT="$(cd ../.. && pwd)"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
(cd "$ROOT" && cargo build --locked -p lfd-service --bin lfd-server)
export LFD_SERVER_BIN="$CARGO_TARGET_DIR/debug/lfd-server"
python3 generate.py
set +e
python3 -m pytest -q -p no:cacheprovider tests "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "python client: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
