#!/usr/bin/env python3
"""Generates the lfd.v1 Python code from ../../proto with grpcio-tools.

The output goes to lfd_client/lfd/v1/ (ignored by git). The generated gRPC
module's absolute import `from lfd.v1 import ...` is rewritten to a package
import so that `lfd_client` works from any working directory.
"""
import pathlib
import sys

from grpc_tools import protoc
import grpc_tools

HERE = pathlib.Path(__file__).resolve().parent
PROTO_ROOT = HERE.parent.parent / "proto"
OUT = HERE / "lfd_client"


def main() -> int:
    include = pathlib.Path(grpc_tools.__file__).parent / "_proto"
    protos = sorted(str(p.relative_to(PROTO_ROOT)) for p in (PROTO_ROOT / "lfd").rglob("*.proto"))
    args = ["grpc_tools.protoc", f"-I{PROTO_ROOT}", f"-I{include}",
            f"--python_out={OUT}", f"--pyi_out={OUT}", f"--grpc_python_out={OUT}", *protos]
    if protoc.main(args) != 0:
        print("generate: protoc failed", file=sys.stderr)
        return 1
    for d in [OUT / "lfd", OUT / "lfd" / "v1"]:
        (d / "__init__.py").touch()
    for f in (OUT / "lfd").rglob("*_pb2*.py"):
        text = f.read_text()
        new = text.replace("from lfd.v1 import", "from lfd_client.lfd.v1 import")
        if new != text:
            f.write_text(new)
    print(f"generate: {', '.join(protos)} -> {OUT / 'lfd'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
