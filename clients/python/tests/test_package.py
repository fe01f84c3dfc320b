"""The installed package: where it comes from, its generated modules and typed stubs."""
import importlib.util
import pathlib

import lfd_client
from lfd_client import pb, pb_grpc

SOURCE_TREE = pathlib.Path(__file__).resolve().parent.parent


def test_imported_from_the_installation_not_the_source_tree():
    where = pathlib.Path(lfd_client.__file__).resolve()
    assert SOURCE_TREE not in where.parents, (
        f"lfd_client was imported from the source tree ({where}); the tests must use the installed package")
    assert "site-packages" in where.parts, where


def test_generated_modules_and_typed_stubs_are_installed():
    pkg = pathlib.Path(lfd_client.__file__).resolve().parent
    gen = pkg / "lfd" / "v1"
    for f in ["skill_service_pb2.py", "skill_service_pb2.pyi", "skill_service_pb2_grpc.py"]:
        assert (gen / f).is_file(), f"{f} missing from the installed package ({gen})"
    assert (pkg / "py.typed").is_file(), "py.typed marker missing (PEP 561)"
    stub = (gen / "skill_service_pb2.pyi").read_text()
    assert "class ReproduceRequest" in stub and "tool_radius: float" in stub
    assert importlib.util.find_spec("lfd_client.lfd.v1.skill_service_pb2") is not None
    assert hasattr(pb_grpc, "SkillServiceStub")


def test_zero_tool_radius_is_sent_as_a_value():
    # proto3 `optional`: an explicit 0 is present on the wire, an unset field is not.
    req = pb.ReproduceRequest(name="skills/x")
    assert not req.HasField("tool_radius") and not req.HasField("margin")
    req.tool_radius = 0.0
    assert req.HasField("tool_radius")
    assert pb.ReproduceRequest.FromString(req.SerializeToString()).HasField("tool_radius")
