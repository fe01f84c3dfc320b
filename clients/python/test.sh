#!/usr/bin/env bash
# Generates the Python client from proto/ and runs its tests against a real lfd-server (issue 4).
set -euo pipefail
echo "python client: not yet"
