"""Demonstration management through the Python client against a real lfd-server:
list with outlier flags, remove the outlier, retrain (cold, warm-started, and
with outliers excluded)."""
import uuid

import grpc
import pytest

from lfd_client import pb, read_csv


def _name(prefix: str) -> str:
    return f"{prefix}-{uuid.uuid4().hex[:8]}"


def _demos(example_dir):
    """The paper sweep's three demonstrations, plus a copy of the first shifted 5 cm in y."""
    demos = {}
    for p in sorted(example_dir.glob("demo-*.csv")):
        _, _, samples = read_csv(str(p))
        demos[p.stem] = samples
    _, _, first = read_csv(str(sorted(example_dir.glob("demo-*.csv"))[0]))
    demos["shifted"] = [(t, [v[0], v[1] + 0.05]) for t, v in first]
    return demos


def test_list_flags_the_shifted_demonstration_then_delete_and_retrain(client, example_dir):
    name = _name("py-demos")
    client.create(name, dimension=2)
    demos = _demos(example_dir)
    client.upload(name, demos)

    listing = client.list_demonstrations(name)
    assert listing.name == f"skills/{name}"
    assert listing.outlier_threshold == pytest.approx(3.5)
    by_id = {d.id: d for d in listing.demonstrations}
    assert list(by_id) == ["demo-1", "demo-2", "demo-3", "shifted"]
    assert [i for i, d in by_id.items() if d.outlier] == ["shifted"], listing
    off = by_id["shifted"]
    assert off.outlier_score > 3.5
    # The mean moves by a quarter of the shift towards it (3.75 cm left), and DTW
    # slides along the sloped path to come closer still (28.7 mm with these files).
    assert 0.025 < off.dtw_distance < 0.05, off.dtw_distance
    for i in ("demo-1", "demo-2", "demo-3"):
        d = by_id[i]
        assert not d.outlier and d.outlier_score < 3.5
        assert d.dtw_distance < off.dtw_distance / 2
        assert d.samples == len(demos[i])
        assert d.duration_s == pytest.approx(demos[i][-1][0] - demos[i][0][0])
        assert d.path_length > 0.1
        assert d.space == pb.SAMPLE_SPACE_TASK
    # A shift does not change the length of the path.
    assert off.path_length == pytest.approx(by_id["demo-1"].path_length, rel=1e-9)

    # Training with outliers excluded leaves it out and says so.
    trained = client.train(name, components=6, exclude_outliers=True)
    assert list(trained.training_report.excluded_demonstration_ids) == ["shifted"]
    assert list(trained.training_report.demonstration_ids) == ["demo-1", "demo-2", "demo-3"]
    assert trained.state == pb.SKILL_STATE_TRAINED

    # Errors change nothing: an unknown id names it, a stale etag is ABORTED.
    before = client.get(name)
    with pytest.raises(grpc.RpcError) as e:
        client.delete_demonstrations(name, "shifted", "no-such-demo")
    assert e.value.code() == grpc.StatusCode.NOT_FOUND
    assert "no-such-demo" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        client.delete_demonstrations(name, "shifted", etag="1-stale")
    assert e.value.code() == grpc.StatusCode.ABORTED
    with pytest.raises(grpc.RpcError) as e:
        client.delete_demonstrations(name, "demo-1", "demo-2", "demo-3", "shifted")
    assert e.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    after = client.get(name)
    assert (after.revision, after.etag, len(after.demonstrations)) == (before.revision, before.etag, 4)

    # Delete the outlier: a new revision, untrained.
    r = client.delete_demonstrations(name, "shifted", etag=before.etag)
    assert list(r.deleted_ids) == ["shifted"]
    assert r.skill.revision == before.revision + 1
    assert r.skill.state == pb.SKILL_STATE_UNTRAINED
    assert [d.id for d in r.skill.demonstrations] == ["demo-1", "demo-2", "demo-3"]
    assert not any(d.outlier for d in client.list_demonstrations(name).demonstrations)
    # The older revision still holds it.
    old = client.list_demonstrations(name, revision=before.revision)
    assert [d.id for d in old.demonstrations if d.outlier] == ["shifted"]

    # Warm start continues from the model trained before the deletion (K = 6).
    warm = client.train(name, warm_start=True)
    rep = warm.training_report
    assert rep.warm_started and rep.warm_start_revision == before.revision
    assert rep.components == 6
    assert list(rep.demonstration_ids) == ["demo-1", "demo-2", "demo-3"]
    assert warm.state == pb.SKILL_STATE_TRAINED
    free = client.reproduce(name, steps=50)
    assert free.verification.success, free.verification.reason

    # A cold retrain is not warm-started.
    cold = client.train(name, components=6)
    assert not cold.training_report.warm_started
    assert list(cold.training_report.excluded_demonstration_ids) == []
    client.delete(name)


def test_warm_start_needs_a_model(client, example_dir):
    name = _name("py-warm")
    client.create(name, dimension=2)
    client.upload_csv(name, *sorted(str(p) for p in example_dir.glob("demo-*.csv")))
    with pytest.raises(grpc.RpcError) as e:
        client.train(name, warm_start=True)
    assert e.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    assert "warm" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        client.train(name, components=4, warm_start=True)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    client.delete(name)
