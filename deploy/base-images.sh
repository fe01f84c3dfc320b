#!/usr/bin/env bash
# Makes the two base images deploy/Dockerfile starts from, for machines that
# cannot pull from a container registry (CI here has no registry access):
#   docker.io/library/debian:bookworm-slim     Debian's own packages, via mmdebstrap
#   docker.io/library/rust:1.95-slim-bookworm  that base + gcc, libc6-dev and a copy of
#                                              this machine's Rust toolchain
# Named like the official images, so the Dockerfile is the same one that builds with
# `docker build` anywhere else. Skips an image that already exists (FORCE=1 remakes).
set -euo pipefail

BASE=docker.io/library/debian:bookworm-slim
BUILDER=docker.io/library/rust:1.95-slim-bookworm
WORK=$(mktemp -d /tmp/lfd-base.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

have() { [ "${FORCE:-0}" != 1 ] && podman image exists "$1"; }

# Like the official slim images: no docs, man pages or locales.
SLIM=(
  --variant=minbase
  # merged /usr without the usrmerge package (which pulls in perl)
  --hook-dir=/usr/share/mmdebstrap/hooks/merged-usr
  --dpkgopt='path-exclude=/usr/share/doc/*'
  --dpkgopt='path-include=/usr/share/doc/*/copyright'
  --dpkgopt='path-exclude=/usr/share/man/*'
  --dpkgopt='path-exclude=/usr/share/locale/*'
  --dpkgopt='path-exclude=/usr/share/info/*'
  # no fsync per unpacked file: the tree is tarred up right after
  --dpkgopt=force-unsafe-io
)

make_base() {
  mmdebstrap --quiet "${SLIM[@]}" bookworm "$WORK/base.tar" >"$WORK/base.log" 2>&1 \
    || { tail -40 "$WORK/base.log" >&2; echo "base-images: mmdebstrap ($BASE) failed" >&2; return 1; }
  podman import --quiet --change 'CMD ["/bin/bash"]' "$WORK/base.tar" "$BASE" >/dev/null
  rm -f "$WORK/base.tar"
}

make_builder() {
  # The toolchain goes to /usr/local/rust, on PATH as in the official image; no rustup.
  mmdebstrap --quiet "${SLIM[@]}" --include=ca-certificates,gcc,libc6-dev \
    --customize-hook="mkdir -p \"\$1/usr/local/rust\" && cp -a $SYSROOT/bin $SYSROOT/lib $SYSROOT/libexec $SYSROOT/etc \"\$1/usr/local/rust/\"" \
    bookworm "$WORK/builder.tar" >"$WORK/builder.log" 2>&1 \
    || { tail -40 "$WORK/builder.log" >&2; echo "base-images: mmdebstrap ($BUILDER) failed" >&2; return 1; }
  podman import --quiet \
    --change 'ENV PATH=/usr/local/cargo/bin:/usr/local/rust/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV CARGO_HOME=/usr/local/cargo' \
    --change 'ENV RUST_VERSION=1.95.0' \
    --change 'CMD ["/bin/bash"]' \
    "$WORK/builder.tar" "$BUILDER" >/dev/null
  rm -f "$WORK/builder.tar"
}

# The two are independent and mostly wait on downloads and disk: make them side by side.
pids=()
if have "$BASE"; then
  echo "base-images: $BASE already present"
else
  echo "base-images: making $BASE with mmdebstrap (machine's apt sources)"
  make_base & pids+=($!)
fi
if have "$BUILDER"; then
  echo "base-images: $BUILDER already present"
else
  command -v rustc >/dev/null || { echo "base-images: rustc not found on this machine" >&2; exit 1; }
  SYSROOT=$(rustc --print sysroot)
  VERSION=$(rustc --version)
  case "$VERSION" in
    "rustc 1.95."*) ;;
    *) echo "base-images: warning: host toolchain is '$VERSION', image is tagged 1.95" >&2 ;;
  esac
  echo "base-images: making $BUILDER ($VERSION from $SYSROOT)"
  make_builder & pids+=($!)
fi
rc=0
for p in "${pids[@]}"; do wait "$p" || rc=1; done
[ $rc = 0 ] || { echo "base-images: failed" >&2; exit 1; }
