#!/usr/bin/env bash
# Container build + smoke test (issue 6).
set -euo pipefail
echo "container: not yet"
