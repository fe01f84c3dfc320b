"""Python client of the ``lfd.v1`` skill service.

The protobuf/gRPC modules are generated from the repository's ``proto/`` when
the package is built (``pip install ./clients/python``); they are importable as
``lfd_client.pb`` (messages, with typed ``.pyi`` stubs) and
``lfd_client.pb_grpc`` (the generated ``SkillServiceStub``).

>>> from lfd_client import Client
>>> c = Client("127.0.0.1:50051")
>>> c.create("sweep", dimension=2)
>>> c.upload_csv("sweep", "demo-1.csv", "demo-2.csv", "demo-3.csv")
>>> c.train("sweep", components=6)
>>> r = c.reproduce("sweep", obstacles=[{"id": "o1", "sphere": {"center": [0.07, 0.08], "radius": 0.01}}])
>>> r.verification.success

Units: metres, seconds, radians. Errors are ``grpc.RpcError`` with the
server's status code (``NOT_FOUND``, ``INVALID_ARGUMENT``, ...).
"""
from __future__ import annotations

import csv
import os
from typing import Callable, Iterable, Iterator, List, Mapping, Optional, Sequence, Tuple

import grpc

try:
    from lfd_client.lfd.v1 import skill_service_pb2 as pb
    from lfd_client.lfd.v1 import skill_service_pb2_grpc as pb_grpc
except ImportError as e:  # pragma: no cover - only in a source tree never built
    raise ImportError(
        "lfd_client: the generated lfd.v1 modules are missing; install the package "
        "(`pip install ./clients/python`) or, to work on it in place, run "
        "`python3 clients/python/generate.py`"
    ) from e

__all__ = ["Client", "pb", "pb_grpc", "read_csv", "obstacle_from_dict"]

SAWYER_JOINTS = [f"right_j{i}" for i in range(7)]
CHUNK_SAMPLES = 2000

_METHODS = {
    "adaptive": pb.PLANNING_METHOD_ADAPTIVE,
    "paper-eq27": pb.PLANNING_METHOD_PAPER_EQ27,
    "classic-apf": pb.PLANNING_METHOD_CLASSIC_APF,
    "none": pb.PLANNING_METHOD_NONE,
}
_CRITERIA = {"bic": pb.CRITERION_BIC, "aic": pb.CRITERION_AIC}


def _resource(name: str) -> str:
    return name if name.startswith("skills/") else f"skills/{name}"


def read_csv(path: str) -> Tuple[int, List[str], List[Tuple[float, List[float]]]]:
    """Reads one demonstration CSV (``t,x,y`` | ``t,x,y,z`` | ``t,right_j0..right_j6``,
    columns matched by name). Returns ``(space, joint_names, samples)`` with
    ``samples`` a list of ``(t, [values])``. Errors name the file and line."""
    with open(path, newline="") as f:
        rows = csv.reader(f)
        try:
            header = [h.strip().lower() for h in next(rows)]
        except StopIteration:
            raise ValueError(f"{path}:1: empty file; expected a header row") from None
        if "t" not in header:
            raise ValueError(f"{path}:1: no 't' column in header {','.join(header)}")
        if any(h.startswith("right_j") for h in header):
            cols, space = SAWYER_JOINTS, pb.SAMPLE_SPACE_JOINT
        else:
            cols = ["x", "y", "z"] if "z" in header else ["x", "y"]
            space = pb.SAMPLE_SPACE_TASK
        for c in cols:
            if c not in header:
                raise ValueError(f"{path}:1: missing column '{c}'")
        idx = [header.index(c) for c in cols]
        ti = header.index("t")
        samples = []
        for line, row in enumerate(rows, start=2):
            if not row or row[0].startswith("#"):
                continue
            if len(row) != len(header):
                raise ValueError(f"{path}:{line}: {len(row)} fields, the header has {len(header)}")
            try:
                samples.append((float(row[ti]), [float(row[i]) for i in idx]))
            except ValueError:
                raise ValueError(f"{path}:{line}: not a number in {row}") from None
    return space, (cols if space == pb.SAMPLE_SPACE_JOINT else []), samples


def obstacle_from_dict(o: Mapping) -> "pb.Obstacle":
    """An obstacle in the scenario-file format (see ``docs/scenario.md``) as a proto message."""
    oid = o.get("id", "")
    shapes = [k for k in o if k != "id"]
    if len(shapes) != 1:
        raise ValueError(f"obstacle {oid!r}: exactly one shape key expected, got {shapes}")
    kind = shapes[0]
    s = o[kind]
    if kind == "sphere":
        return pb.Obstacle(id=oid, sphere=pb.Sphere(center=s["center"], radius=s["radius"]))
    if kind == "box":
        return pb.Obstacle(id=oid, box=pb.Box(center=s["center"], half_extents=s["half_extents"],
                                              yaw=s.get("yaw", 0.0), orientation=s.get("orientation", [])))
    if kind == "capsule":
        return pb.Obstacle(id=oid, capsule=pb.Capsule(a=s["a"], b=s["b"], radius=s["radius"]))
    if kind == "convex_hull":
        return pb.Obstacle(id=oid, convex_hull=pb.ConvexHull(points=[v for p in s["points"] for v in p]))
    raise ValueError(f"obstacle {oid!r}: unknown shape {kind!r}")


class Client:
    """A thin wrapper over the generated ``SkillServiceStub``.

    ``addr`` is ``host:port`` (``http://`` prefixes are accepted). Every call
    takes ``timeout`` seconds (default: the one given here)."""

    def __init__(self, addr: str = "127.0.0.1:50051", timeout: float = 60.0):
        for prefix in ("http://", "grpc://"):
            if addr.startswith(prefix):
                addr = addr[len(prefix):]
        self.addr = addr
        self.timeout = timeout
        self.channel = grpc.insecure_channel(addr, options=[
            ("grpc.max_receive_message_length", 64 << 20),
            ("grpc.max_send_message_length", 64 << 20),
        ])
        self.stub = pb_grpc.SkillServiceStub(self.channel)

    def close(self) -> None:
        self.channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- skills -----------------------------------------------------------
    def create(self, name: str, dimension: int = 2, description: str = "") -> "pb.Skill":
        """Creates an empty skill (ALREADY_EXISTS if the name is taken)."""
        req = pb.CreateSkillRequest(skill_id=name, skill=pb.Skill(dimension=dimension, description=description))
        return self.stub.CreateSkill(req, timeout=self.timeout).skill

    def get(self, name: str, revision: int = 0) -> "pb.Skill":
        """One skill with its model (``revision`` 0 = latest; ``name@alias`` follows an alias)."""
        return self.stub.GetSkill(pb.GetSkillRequest(name=_resource(name), revision=revision), timeout=self.timeout).skill

    def list(self, page_size: int = 100) -> List["pb.Skill"]:
        """Every skill, in name order (follows the pages)."""
        out, token = [], ""
        while True:
            r = self.stub.ListSkills(pb.ListSkillsRequest(page_size=page_size, page_token=token), timeout=self.timeout)
            out.extend(r.skills)
            if not r.next_page_token:
                return out
            token = r.next_page_token

    def delete(self, name: str) -> None:
        """Deletes a skill and all its revisions."""
        self.stub.DeleteSkill(pb.DeleteSkillRequest(name=_resource(name)), timeout=self.timeout)

    # --- demonstrations ---------------------------------------------------
    def upload(self, name: str, demos: Mapping[str, Sequence], space: int = pb.SAMPLE_SPACE_TASK,
               joint_names: Sequence[str] = (), replace: bool = False) -> "pb.UploadDemonstrationsResponse":
        """Uploads ``{demo_id: [(t, [values...]), ...]}`` as one atomic client stream."""
        items = [(i, space, list(joint_names), s) for i, s in demos.items()]
        return self.stub.UploadDemonstrations(self._chunks(name, items, replace), timeout=self.timeout)

    def upload_csv(self, name: str, *paths: str, replace: bool = False) -> "pb.UploadDemonstrationsResponse":
        """Uploads CSV files, one demonstration each (id = file stem)."""
        items = []
        for p in paths:
            space, joints, samples = read_csv(p)
            items.append((os.path.splitext(os.path.basename(p))[0], space, joints, samples))
        return self.stub.UploadDemonstrations(self._chunks(name, items, replace), timeout=self.timeout)

    def list_demonstrations(self, name: str, revision: int = 0) -> "pb.ListDemonstrationsResponse":
        """The demonstrations of a skill revision (0 = latest), each with its samples,
        ``duration_s``, ``path_length`` and ``dtw_distance`` (metres, to the time-aligned
        mean of the set), ``outlier`` flag and ``outlier_score`` (modified z-score; an
        outlier scores above ``outlier_threshold``, 3.5, among at least 3 demonstrations)."""
        req = pb.ListDemonstrationsRequest(name=_resource(name), revision=revision)
        return self.stub.ListDemonstrations(req, timeout=self.timeout)

    def delete_demonstrations(self, name: str, *ids: str, etag: str = "") -> "pb.DeleteDemonstrationsResponse":
        """Removes demonstrations by id as one new revision (untrained; train again).
        NOT_FOUND names an unknown id; a stale ``etag`` is ABORTED; removing every
        demonstration is FAILED_PRECONDITION. Nothing changes on an error."""
        req = pb.DeleteDemonstrationsRequest(name=_resource(name), ids=list(ids), etag=etag)
        return self.stub.DeleteDemonstrations(req, timeout=self.timeout)

    @staticmethod
    def _chunks(name: str, items, replace: bool) -> Iterator["pb.UploadDemonstrationsRequest"]:
        first = True
        for demo_id, space, joints, samples in items:
            for k in range(0, max(len(samples), 1), CHUNK_SAMPLES):
                part = samples[k:k + CHUNK_SAMPLES]
                yield pb.UploadDemonstrationsRequest(
                    skill=_resource(name) if first else "",
                    replace=replace if first else False,
                    chunk=pb.DemonstrationChunk(
                        demonstration_id=demo_id, space=space,
                        joint_names=joints if k == 0 else [],
                        samples=[pb.Sample(t=t, values=v) for t, v in part]),
                )
                first = False

    # --- training ---------------------------------------------------------
    def train(self, name: str, components: Optional[int] = None, criterion: Optional[str] = None,
              max_components: int = 0, seed: int = 0,
              on_progress: Optional[Callable[["pb.TrainingProgress"], None]] = None,
              warm_start: bool = False, exclude_outliers: bool = False) -> "pb.Skill":
        """Trains (fixed ``components``, or ``criterion`` 'bic'/'aic' over 1..``max_components``),
        calling ``on_progress`` for each streamed progress event; returns the trained skill.
        ``warm_start`` continues EM from the skill's newest model (its K; give no
        ``components``/``criterion``); ``exclude_outliers`` leaves out the demonstrations
        ``list_demonstrations`` flags (named in ``training_report.excluded_demonstration_ids``)."""
        cfg = pb.TrainingConfig(seed=seed, warm_start=warm_start, exclude_outliers=exclude_outliers)
        if components is not None:
            cfg.fixed_components = components
        elif criterion is not None or max_components:
            cfg.selection.CopyFrom(pb.ModelSelection(criterion=_CRITERIA[(criterion or "bic").lower()],
                                                     min_components=1, max_components=max_components))
        skill = None
        call = self.stub.TrainSkill(pb.TrainSkillRequest(name=_resource(name), config=cfg), timeout=self.timeout)
        for msg in call:
            if msg.HasField("progress"):
                if on_progress:
                    on_progress(msg.progress)
            elif msg.HasField("skill"):
                # The trained skill is the last message.
                skill = msg.skill
                call.cancel()
                break
        if skill is None:
            raise RuntimeError("training stream ended without the trained skill")
        return skill

    # --- reproduction -----------------------------------------------------
    def reproduce(self, name: str, start: Optional[Sequence[float]] = None, goal: Optional[Sequence[float]] = None,
                  obstacles: Iterable = (), steps: int = 200, tool_radius: Optional[float] = None,
                  margin: Optional[float] = None, method: str = "adaptive",
                  confidence: float = 0.0) -> "pb.ReproduceResponse":
        """Plans a verified collision-free reproduction. ``obstacles`` are proto
        ``Obstacle`` messages or dicts in the scenario format. ``tool_radius``
        and ``margin`` (metres) left at ``None`` take the server's defaults
        (0.004 and 0.001); ``tool_radius=0`` is a point tool, ``margin=0``
        allows touching. The answer's ``verification.success`` says whether the
        plan kept the margin and reached the goal (``reason`` says why not)."""
        obs = [o if isinstance(o, pb.Obstacle) else obstacle_from_dict(o) for o in obstacles]
        if method not in _METHODS:
            raise ValueError(f"method {method!r}: use one of {', '.join(_METHODS)}")
        req = pb.ReproduceRequest(name=_resource(name), start=start or [], goal=goal or [], obstacles=obs,
                                  steps=steps, method=_METHODS[method], confidence=confidence)
        if tool_radius is not None:
            req.tool_radius = tool_radius
        if margin is not None:
            req.margin = margin
        return self.stub.Reproduce(req, timeout=self.timeout)

    def health(self, service: str = "") -> int:
        """gRPC health status (1 = SERVING); needs grpcio-health-checking."""
        from grpc_health.v1 import health_pb2, health_pb2_grpc
        stub = health_pb2_grpc.HealthStub(self.channel)
        return stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=self.timeout).status
