"""Starts the real lfd-server binary on a free port with a temporary store."""
import os
import pathlib
import socket
import subprocess
import time

import grpc
import pytest

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent.parent.parent

# The package under test is the installed one (test.sh installs it into a
# fresh virtual environment); the source tree is not on sys.path.
from lfd_client import Client  # noqa: E402


def _server_binary() -> pathlib.Path:
    if os.environ.get("LFD_SERVER_BIN"):
        return pathlib.Path(os.environ["LFD_SERVER_BIN"])
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "debug" / "lfd-server"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    binary = _server_binary()
    if not binary.exists():
        pytest.fail(f"{binary} not found; build it with `cargo build -p lfd-service --bin lfd-server`")
    store = tmp_path_factory.mktemp("store") / "skills.redb"
    port = _free_port()
    addr = f"127.0.0.1:{port}"
    log = open(tmp_path_factory.mktemp("log") / "server.log", "w+")
    proc = subprocess.Popen([str(binary), "--listen", addr, "--store", str(store)],
                            stdout=log, stderr=subprocess.STDOUT)
    from grpc_health.v1 import health_pb2, health_pb2_grpc
    channel = grpc.insecure_channel(addr)
    stub = health_pb2_grpc.HealthStub(channel)
    deadline = time.time() + 60
    while True:
        if proc.poll() is not None:
            log.seek(0)
            pytest.fail(f"lfd-server exited with {proc.returncode}:\n{log.read()}")
        try:
            if stub.Check(health_pb2.HealthCheckRequest(), timeout=1).status == health_pb2.HealthCheckResponse.SERVING:
                break
        except grpc.RpcError:
            pass
        if time.time() > deadline:
            proc.kill()
            pytest.fail("lfd-server did not become healthy within 60 s")
        time.sleep(0.1)
    channel.close()
    yield addr
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


@pytest.fixture()
def client(server):
    with Client(server) as c:
        yield c


@pytest.fixture(scope="session")
def example_dir() -> pathlib.Path:
    return REPO / "examples" / "paper-sweep"
