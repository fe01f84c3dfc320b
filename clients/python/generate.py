#!/usr/bin/env python3
"""Generates the lfd.v1 protobuf and gRPC modules of ``lfd_client`` with grpcio-tools.

The package build runs this (``setup.py``'s build step), so ``pip install
./clients/python`` and a wheel built from this directory or from its sdist
carry the generated modules and their typed ``.pyi`` stubs. Run it by hand
only to work on the client in place::

    python3 clients/python/generate.py        # writes lfd_client/lfd/v1/*_pb2*.py(i)

The ``.proto`` files come from ``proto/`` beside this file (an sdist carries
them there) or from the repository's top-level ``proto/``. The generated gRPC
module's absolute import ``from lfd.v1 import ...`` is rewritten to a package
import, so that ``lfd_client`` works from any working directory.
"""
from __future__ import annotations

import pathlib
import sys
from typing import List

HERE = pathlib.Path(__file__).resolve().parent
PROTO_FILE = pathlib.Path("lfd") / "v1" / "skill_service.proto"


def proto_root() -> pathlib.Path:
    """The directory holding ``lfd/v1/*.proto``: a copy beside this file (in an
    sdist) or the repository's ``proto/``."""
    for root in (HERE / "proto", HERE.parent.parent / "proto"):
        if (root / PROTO_FILE).is_file():
            return root
    raise FileNotFoundError(
        f"lfd_client build: {PROTO_FILE} not found under {HERE / 'proto'} or "
        f"{HERE.parent.parent / 'proto'}; build from a checkout of the repository or from its sdist")


def protos(root: pathlib.Path) -> List[str]:
    return sorted(str(p.relative_to(root)) for p in (root / "lfd").rglob("*.proto"))


def generate(out: pathlib.Path, root: pathlib.Path | None = None) -> List[pathlib.Path]:
    """Writes ``lfd/v1/*_pb2.py``, ``*_pb2.pyi`` and ``*_pb2_grpc.py`` (with
    ``__init__.py`` files) under ``out`` (the ``lfd_client`` package directory)
    and returns the files written."""
    from grpc_tools import protoc
    import grpc_tools

    root = root or proto_root()
    include = pathlib.Path(grpc_tools.__file__).parent / "_proto"
    files = protos(root)
    out.mkdir(parents=True, exist_ok=True)
    args = ["grpc_tools.protoc", f"-I{root}", f"-I{include}",
            f"--python_out={out}", f"--pyi_out={out}", f"--grpc_python_out={out}", *files]
    if protoc.main(args) != 0:
        raise RuntimeError(f"lfd_client build: protoc failed on {', '.join(files)} (in {root})")
    written = []
    for d in (out / "lfd", out / "lfd" / "v1"):
        init = d / "__init__.py"
        if not init.exists():
            init.write_text('"""Generated from the lfd.v1 .proto files; do not edit."""\n')
        written.append(init)
    for f in sorted((out / "lfd").rglob("*_pb2*.py*")):
        text = f.read_text()
        new = text.replace("from lfd.v1 import", "from lfd_client.lfd.v1 import")
        if new != text:
            f.write_text(new)
        written.append(f)
    return written


def main() -> int:
    try:
        written = generate(HERE / "lfd_client")
    except (FileNotFoundError, RuntimeError) as e:
        print(e, file=sys.stderr)
        return 1
    print(f"generate: {len(written)} files under {HERE / 'lfd_client' / 'lfd'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
