#!/usr/bin/env bash
# Bounded coverage-guided fuzzing (libFuzzer through cargo fuzz) of every
# target in fuzz/fuzz_targets/, SECONDS_PER_TARGET each (default 30), on the
# stable toolchain (RUSTC_BOOTSTRAP=1 lets it take the sanitizer flags).
# Starts from the kept corpus (fuzz/corpus/<target>/) and the found crashes
# (fuzz/regressions/<target>/); what the run adds goes to fuzz/target/grown/
# (the repository stays clean). Fails if any target finds a crash, a
# timeout or an out-of-memory; the input is left in fuzz/artifacts/<target>/.
#
#   fuzz/run.sh [SECONDS_PER_TARGET]
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-30}"
CARGO_FUZZ_VERSION=0.13.2
export RUSTC_BOOTSTRAP=1
# The project's crates forbid `unsafe`: what the targets look for are panics
# and broken invariants, so AddressSanitizer is off by default (it slows the
# cold build and every execution); FUZZ_SANITIZER=address turns it on.
sanitizer="${FUZZ_SANITIZER:-none}"
# Panics keep their backtraces; the errors (anyhow) of refused inputs do not
# capture one each.
export RUST_LIB_BACKTRACE=0

if ! cargo fuzz --version 2>/dev/null | grep -qF "$CARGO_FUZZ_VERSION"; then
  echo "fuzz: installing cargo-fuzz $CARGO_FUZZ_VERSION"
  cargo install cargo-fuzz --version "$CARGO_FUZZ_VERSION" --locked
fi

targets=$(sed -n 's/^name = "\(.*\)"$/\1/p' fuzz/Cargo.toml | grep -v '^lfd-fuzz$')
echo "fuzz: building $(echo $targets | wc -w) targets"
cargo fuzz build -s "$sanitizer"

failed=()
for t in $targets; do
  grown="fuzz/target/grown/$t"
  mkdir -p "$grown" "fuzz/regressions/$t"
  log="fuzz/target/grown/$t.log"
  echo "fuzz: $t for ${secs}s"
  if cargo fuzz run -s "$sanitizer" "$t" "$grown" "fuzz/corpus/$t" "fuzz/regressions/$t" -- \
      -max_total_time="$secs" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
      >"$log" 2>&1; then
    # The figures of the run: executions, coverage, corpus.
    grep -aE '^#[0-9]+[[:space:]]+DONE|^Done [0-9]+ runs' "$log" | sed "s/^/fuzz: $t: /"
  else
    echo "fuzz: $t FAILED; the end of its log:"
    tail -n 60 "$log"
    failed+=("$t")
  fi
done

if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzz: crashes in ${failed[*]}; inputs in fuzz/artifacts/<target>/ (reproduce with"
  echo "      RUSTC_BOOTSTRAP=1 cargo fuzz run <target> <file>; keep the fixed one in fuzz/regressions/<target>/)"
  exit 1
fi
echo "fuzz: all targets clean"
