"""Build hooks of the ``lfd-client`` package (the metadata is in pyproject.toml).

- ``build_py`` generates the lfd.v1 protobuf/gRPC modules and their ``.pyi``
  stubs with grpcio-tools (a build requirement) into the package being built,
  so a plain ``pip install ./clients/python``, a wheel and an editable install
  all import without a separate generation step.
- ``sdist`` copies the ``.proto`` files into the source distribution
  (``proto/``), so a wheel can be built from the sdist alone.
"""
import pathlib
import shutil
import sys

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import generate  # noqa: E402


class BuildPyWithProto(build_py):
    """Runs the normal build, then generates the lfd.v1 modules into it."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            target = HERE / "lfd_client"  # editable: the package is the source tree
        else:
            target = pathlib.Path(self.build_lib) / "lfd_client"
        written = generate.generate(target)
        self.announce(f"lfd_client: generated {len(written)} files from the lfd.v1 protos", level=2)

    def get_outputs(self, include_bytecode=True):
        # Lets setuptools list the generated files in the wheel's RECORD.
        outs = list(super().get_outputs(include_bytecode))
        gen = pathlib.Path(self.build_lib) / "lfd_client" / "lfd"
        if gen.exists():
            outs += [str(p) for p in gen.rglob("*") if p.is_file()]
        return outs


class SdistWithProto(sdist):
    """Adds the .proto files under proto/ in the source distribution."""

    def make_release_tree(self, base_dir, files):
        super().make_release_tree(base_dir, files)
        root = generate.proto_root()
        for rel in generate.protos(root):
            dst = pathlib.Path(base_dir) / "proto" / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(root / rel, dst)


setup(cmdclass={"build_py": BuildPyWithProto, "sdist": SdistWithProto})
