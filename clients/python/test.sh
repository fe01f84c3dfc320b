#!/usr/bin/env bash
# Installs the Python client the way a user does, into fresh virtual
# environments, and runs its tests against a real lfd-server (built here):
#  1. `pip install ./clients/python[test]` into a new venv (the build step
#     generates the lfd.v1 modules and .pyi stubs with grpcio-tools), then
#     pytest from outside the source tree, so the installed package is tested;
#  2. `python -m build` (an sdist, then a wheel built from the sdist alone),
#     the wheel installed into another new venv, imported and used.
# Needs PyPI (build requirements and dependencies). Exits non-zero on any
# failure, including "no tests collected" (pytest exit 5).
set -euo pipefail
cd "$(dirname "$0")"
HERE=$PWD
ROOT="$(cd ../.. && pwd)"
PY=${PYTHON:-python3}
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
# the workspace's binaries as the suite's build step makes them (-p alone would
# unify dependency features differently and rebuild them)
(cd "$ROOT" && cargo build --locked --workspace --bins)
export LFD_SERVER_BIN="$CARGO_TARGET_DIR/debug/lfd-server"
WORK=$(mktemp -d "${TMPDIR:-/tmp}/lfd-python.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
PIP=(-m pip install -q --disable-pip-version-check)

echo "python client: pip install ./clients/python[test] into a fresh venv"
"$PY" -m venv "$WORK/venv"
VPY="$WORK/venv/bin/python"
"$VPY" "${PIP[@]}" "$HERE[test]"
(cd "$WORK" && "$VPY" -c "import lfd_client; print('python client: imported', lfd_client.__file__)")

echo "python client: pytest against a real lfd-server"
set +e
(cd "$WORK" && "$VPY" -m pytest -q -p no:cacheprovider --rootdir "$HERE" "$HERE/tests" "$@")
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "python client: pytest collected no tests" >&2
  exit 1
fi
[ "$rc" -eq 0 ] || exit "$rc"

echo "python client: sdist, a wheel from the sdist, installed into a second fresh venv"
"$VPY" "${PIP[@]}" build
"$VPY" -m build -q --outdir "$WORK/dist" "$HERE" >"$WORK/build.log" 2>&1 \
  || { tail -40 "$WORK/build.log" >&2; echo "python client: python -m build failed" >&2; exit 1; }
ls "$WORK/dist"
tar -tzf "$WORK"/dist/lfd_client-*.tar.gz >"$WORK/sdist.txt"
grep -q "proto/lfd/v1/skill_service.proto" "$WORK/sdist.txt" \
  || { echo "python client: the sdist lacks proto/lfd/v1/skill_service.proto" >&2; exit 1; }
"$PY" -m venv "$WORK/wheel-venv"
WPY="$WORK/wheel-venv/bin/python"
"$WPY" "${PIP[@]}" "$WORK"/dist/lfd_client-*.whl
(cd "$WORK" && "$WPY" - <<'PYEOF'
import pathlib
import lfd_client
from lfd_client import pb
pkg = pathlib.Path(lfd_client.__file__).parent
missing = [f for f in ["py.typed", "lfd/v1/skill_service_pb2.py", "lfd/v1/skill_service_pb2.pyi",
                       "lfd/v1/skill_service_pb2_grpc.py"] if not (pkg / f).is_file()]
assert not missing, f"wheel lacks {missing}"
r = pb.ReproduceRequest(name="skills/x", tool_radius=0.0)
assert r.HasField("tool_radius")
print("python client: wheel imports from", pkg)
PYEOF
)
echo "python client: all checks passed"
