"""The Python client against a real lfd-server: train, reproduce, verify, errors."""
import json
import uuid

import grpc
import pytest

from lfd_client import Client, pb


def _name(prefix: str) -> str:
    return f"{prefix}-{uuid.uuid4().hex[:8]}"


def test_health_serving(client):
    assert client.health() == 1  # SERVING


def test_reflection_lists_the_service(server):
    reflection = pytest.importorskip("grpc_reflection.v1alpha.reflection_pb2")
    from grpc_reflection.v1alpha import reflection_pb2_grpc
    ch = grpc.insecure_channel(server)
    stub = reflection_pb2_grpc.ServerReflectionStub(ch)
    req = reflection.ServerReflectionRequest(list_services="")
    try:
        responses = list(stub.ServerReflectionInfo(iter([req]), timeout=10))
    except grpc.RpcError as e:
        # Only server reflection v1 may be served; grpcio-reflection 1.76 speaks v1alpha.
        if e.code() != grpc.StatusCode.UNIMPLEMENTED:
            raise
        responses = _reflect_v1(ch)
    names = [s.name for r in responses for s in r.list_services_response.service]
    assert "lfd.v1.SkillService" in names
    ch.close()


def _reflect_v1(ch):
    """Server reflection v1 by the generic method path, reusing the v1alpha
    messages (the v1 messages are identical on the wire)."""
    from grpc_reflection.v1alpha import reflection_pb2 as r
    call = ch.stream_stream("/grpc.reflection.v1.ServerReflection/ServerReflectionInfo",
                            request_serializer=r.ServerReflectionRequest.SerializeToString,
                            response_deserializer=r.ServerReflectionResponse.FromString)
    return list(call(iter([r.ServerReflectionRequest(list_services="")]), timeout=10))


def test_train_and_reproduce_the_paper_sweep(client, example_dir):
    name = _name("py-sweep")
    skill = client.create(name, dimension=2, description="paper sweep from the Python client")
    assert skill.name == f"skills/{name}"
    assert skill.dimension == 2
    up = client.upload_csv(name, *sorted(str(p) for p in example_dir.glob("demo-*.csv")))
    assert up.demonstrations_received == 3
    events = []
    trained = client.train(name, components=6, on_progress=events.append)
    assert events, "training streamed no progress"
    assert trained.state == pb.SKILL_STATE_TRAINED
    assert len(trained.model.components) == 6
    assert trained.training_report.components == 6
    obstacles = json.loads((example_dir / "obstacles.json").read_text())["obstacles"]
    r = client.reproduce(name, obstacles=obstacles, steps=200)
    assert len(r.trajectory) == 200
    assert len(r.reference) == 200
    v = r.verification
    assert v.success, v.reason
    assert v.min_clearance >= 0.001 - 1e-9
    assert v.goal_error < 1e-3
    assert len(v.adjusted_components) >= 1
    # The unadjusted reproduction with no obstacles follows the reference.
    free = client.reproduce(name, steps=50)
    assert len(free.trajectory) == 50 and free.verification.success
    client.delete(name)


def test_unknown_skill_is_not_found(client):
    with pytest.raises(grpc.RpcError) as e:
        client.get(_name("missing"))
    assert e.value.code() == grpc.StatusCode.NOT_FOUND
    with pytest.raises(grpc.RpcError) as e:
        client.reproduce(_name("missing"))
    assert e.value.code() == grpc.StatusCode.NOT_FOUND


def test_invalid_arguments(client):
    with pytest.raises(grpc.RpcError) as e:
        client.create("Not A Valid Name!", dimension=2)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    with pytest.raises(grpc.RpcError) as e:
        client.create(_name("dim"), dimension=5)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    name = _name("bad-demo")
    client.create(name, dimension=2)
    # Time not increasing.
    with pytest.raises(grpc.RpcError) as e:
        client.upload(name, {"d": [(0.0, [0, 0]), (0.0, [1, 1]), (0.1, [2, 2]), (0.2, [3, 3])]})
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    client.delete(name)


def test_duplicate_create_already_exists_and_untrained_reproduce_fails(client):
    name = _name("dup")
    client.create(name)
    with pytest.raises(grpc.RpcError) as e:
        client.create(name)
    assert e.value.code() == grpc.StatusCode.ALREADY_EXISTS
    with pytest.raises(grpc.RpcError) as e:
        client.reproduce(name)
    assert e.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    assert any(s.name == f"skills/{name}" for s in client.list())
    client.delete(name)


def test_point_tool_and_zero_margin_are_honoured(client, example_dir):
    name = _name("py-point")
    client.create(name, dimension=2)
    client.upload_csv(name, *sorted(str(p) for p in example_dir.glob("demo-*.csv")))
    client.train(name, components=6)
    obstacles = json.loads((example_dir / "obstacles.json").read_text())["obstacles"]
    default = client.reproduce(name, obstacles=obstacles)
    point = client.reproduce(name, obstacles=obstacles, tool_radius=0.0)
    assert point.verification.success, point.verification.reason
    assert default.verification.success, default.verification.reason
    for c in point.verification.clearances:
        assert c.clearance >= 0.001 - 1e-9, (c.obstacle_id, c.clearance)
    # The planner is deterministic: had the server read 0 as "default" the two
    # answers would be the same.
    assert ([list(w.position) for w in point.trajectory]
            != [list(w.position) for w in default.trajectory]), "tool_radius=0 was planned as the default tool"
    # Unset fields keep the documented defaults; NaN is refused by name.
    with pytest.raises(grpc.RpcError) as e:
        client.reproduce(name, tool_radius=float("nan"))
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "tool_radius" in e.value.details()
    client.delete(name)


def test_the_example_script_runs_against_the_server(server):
    import pathlib
    import subprocess
    import sys
    example = pathlib.Path(__file__).resolve().parent.parent / "examples" / "sweep.py"
    out = subprocess.run([sys.executable, str(example), "--server", server],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "success=True" in out.stdout, out.stdout
