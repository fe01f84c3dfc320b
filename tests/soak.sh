#!/usr/bin/env bash
# Memory under mixed load: starts lfd-server (default settings, embedded store
# in a temporary directory, 127.0.0.1 only), then for SECONDS (default 60)
# runs two loops of the product's own clients against it:
#   - full skill lifecycles: `lfd scenario run --server` (create, upload,
#     train, reproduce, delete) of a static and a moving scenario (the moving
#     one streams 100 Hz scene updates over Track),
#   - concurrent Reproduce load (`lfd reproduce` of one trained skill with
#     obstacles) and listing.
# It samples the server's resident set size (VmRSS) every second and prints
# the RSS after 10 s, at the end, and their ratio. Not part of the test
# suite (it takes a minute); run it against release binaries:
#   cargo build --release --workspace --bins && bash tests/soak.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_TOTAL=${1:-60}
BIN=${LFD_BIN_DIR:-target/release}
DIR=$(mktemp -d)
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
URL="http://127.0.0.1:$PORT"
"$BIN/lfd-server" --listen "127.0.0.1:$PORT" --store "$DIR/skills.redb" >"$DIR/server.log" 2>&1 &
SERVER=$!
cleanup() { kill "$SERVER" 2>/dev/null || true; kill $(jobs -p) 2>/dev/null || true; rm -rf "$DIR"; }
trap cleanup EXIT
for _ in $(seq 50); do
  "$BIN/lfd-server" health --addr "$URL" >/dev/null 2>&1 && break
  sleep 0.2
done
LFD="$BIN/lfd --server $URL"
# one trained skill for the Reproduce load
$LFD skill create soak --dimension 2 >/dev/null 2>&1
python3 - "$DIR" <<'EOF'
import json, sys
d = sys.argv[1]
sc = json.load(open("tests/data/sweep-0.json"))
for i, demo in enumerate(sc["demonstrations"]):
    with open(f"{d}/demo-{i}.csv", "w") as f:
        f.write("t,x,y\n")
        for r in demo["samples"]:
            f.write(",".join(str(x) for x in r) + "\n")
json.dump({"obstacles": sc["obstacles"]}, open(f"{d}/obstacles.json", "w"))
EOF
$LFD demo upload soak "$DIR"/demo-*.csv >/dev/null 2>&1
$LFD train soak >/dev/null 2>&1
rss() { awk '/VmRSS/ {print $2}' "/proc/$SERVER/status"; }
END=$((SECONDS + SECONDS_TOTAL))
lifecycles() {
  n=0
  while [ $SECONDS -lt $END ]; do
    $LFD scenario run tests/data/sweep-0.json >/dev/null 2>&1
    $LFD scenario run examples/moving-crossing/scenario.json >/dev/null 2>&1
    n=$((n + 2))
  done
  echo "$n" >"$DIR/lifecycles"
}
reproduces() {
  n=0
  while [ $SECONDS -lt $END ]; do
    $LFD reproduce soak --obstacles "$DIR/obstacles.json" >/dev/null 2>&1
    $LFD skill list >/dev/null 2>&1
    n=$((n + 2))
  done
  echo "$n" >"$DIR/reproduces"
}
lifecycles &
L1=$!
reproduces &
L2=$!
START=$SECONDS
RSS10=""
while [ $SECONDS -lt $END ]; do
  sleep 1
  if [ -z "$RSS10" ] && [ $((SECONDS - START)) -ge 10 ]; then RSS10=$(rss); fi
done
wait "$L1" "$L2"
RSS_END=$(rss)
echo "rss after 10 s: ${RSS10} kB; after ${SECONDS_TOTAL} s: ${RSS_END} kB; ratio $(python3 -c "print(round($RSS_END/$RSS10, 3))")"
echo "lifecycles (create, upload, train, reproduce or closed loop, delete): $(cat "$DIR/lifecycles"); reproduce/list calls: $(cat "$DIR/reproduces")"
