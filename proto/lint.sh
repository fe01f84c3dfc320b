#!/usr/bin/env bash
# Lints the lfd.v1 API with buf's default (STANDARD) rules.
# Needs `buf` (npm install -g @bufbuild/buf). Exit status is buf's.
set -euo pipefail
cd "$(dirname "$0")"
if ! command -v buf >/dev/null; then
  echo "lint.sh: buf not found; install it with: npm install -g @bufbuild/buf" >&2
  exit 2
fi
buf lint
echo "buf lint: clean"
