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
# the RSS after 10 s, at the end, and their ratio. Then it kills the server
# with SIGKILL while writes and reproductions are under way (a loop of
# CreateSkill calls, each one recorded only after the server acknowledged
# it), restarts it on the same store and checks that every acknowledged
# skill is there and that the trained skill's revision and etag did not
# change. Not part of the test suite (it takes a minute); run it against
# release binaries:
#   cargo build --release --workspace --bins && bash tests/soak.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_TOTAL=${1:-60}
BIN=${LFD_BIN_DIR:-target/release}
DIR=$(mktemp -d)
PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
URL="http://127.0.0.1:$PORT"
start_server() {
  "$BIN/lfd-server" --listen "127.0.0.1:$PORT" --store "$DIR/skills.redb" >>"$DIR/server.log" 2>&1 &
  SERVER=$!
  for _ in $(seq 50); do
    "$BIN/lfd-server" health --addr "$URL" >/dev/null 2>&1 && return 0
    sleep 0.2
  done
  echo "the server did not become healthy" >&2
  return 1
}
cleanup() { kill "$SERVER" 2>/dev/null || true; kill $(jobs -p) 2>/dev/null || true; rm -rf "$DIR"; }
trap cleanup EXIT
start_server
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

# kill -9 under load: acknowledged creations and the trained skill survive
before=$($LFD skill get soak --json | python3 -c 'import json,sys; d=json.load(sys.stdin); print(d["revision"], d["etag"])')
writes() {
  i=0
  while true; do
    i=$((i + 1))
    if $LFD skill create "ack-$i" --dimension 2 >/dev/null 2>&1; then echo "$i" >>"$DIR/acked"; fi
  done
}
load() { while true; do $LFD reproduce soak --obstacles "$DIR/obstacles.json" >/dev/null 2>&1; done; }
: >"$DIR/acked"
writes &
W=$!
load &
R=$!
sleep 3
kill -9 "$SERVER"
wait "$SERVER" 2>/dev/null || true
kill "$W" "$R" 2>/dev/null || true
wait "$W" "$R" 2>/dev/null || true
acked=$(wc -l <"$DIR/acked")
start_server
missing=0
while read -r i; do
  $LFD skill get "ack-$i" >/dev/null 2>&1 || { echo "acknowledged skill ack-$i is missing after kill -9"; missing=$((missing + 1)); }
done <"$DIR/acked"
after=$($LFD skill get soak --json | python3 -c 'import json,sys; d=json.load(sys.stdin); print(d["revision"], d["etag"])')
echo "kill -9 under load: $acked acknowledged creations, $missing missing after the restart; trained skill before/after: $before / $after"
[ "$missing" -eq 0 ] && [ "$before" = "$after" ]
