#!/usr/bin/env python3
"""Trains the paper's sweeping skill (examples/paper-sweep) on an lfd-server and
reproduces it around the three obstacles.

    pip install ./clients/python                 # once
    lfd-server &                                 # or: cargo run -p lfd-service --bin lfd-server
    python3 clients/python/examples/sweep.py [--server 127.0.0.1:50051]
"""
import argparse
import json
import pathlib
import sys
import uuid

from lfd_client import Client

HERE = pathlib.Path(__file__).resolve().parent

EXAMPLE = HERE.parent.parent.parent / "examples" / "paper-sweep"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--server", default="127.0.0.1:50051")
    ap.add_argument("--skill", default=f"paper-sweep-{uuid.uuid4().hex[:6]}")
    a = ap.parse_args()
    with Client(a.server) as c:
        c.create(a.skill, dimension=2, description="the paper's sweeping task (sec. 5)")
        up = c.upload_csv(a.skill, *sorted(str(p) for p in EXAMPLE.glob("demo-*.csv")))
        print(f"uploaded {up.demonstrations_received} demonstrations, {up.samples_received} samples")
        skill = c.train(a.skill, components=6,
                        on_progress=lambda p: p.message and print("  ", p.message, file=sys.stderr))
        rep = skill.training_report
        print(f"trained K={rep.components}, mean log-likelihood {rep.mean_log_likelihood:.3f}, "
              f"{rep.iterations} EM iterations")
        obstacles = json.loads((EXAMPLE / "obstacles.json").read_text())["obstacles"]
        r = c.reproduce(a.skill, obstacles=obstacles, steps=200)
        v = r.verification
        print(f"success={v.success} min_clearance={v.min_clearance * 1e3:.3f} mm "
              f"goal_error={v.goal_error * 1e3:.4f} mm rms_deviation={v.rms_deviation * 1e3:.3f} mm "
              f"adjusted_components={list(v.adjusted_components)}")
        if v.reason:
            print("reason:", v.reason)
        print(f"first waypoint {list(r.trajectory[0].position)}, last {list(r.trajectory[-1].position)}")
        return 0 if v.success else 1


if __name__ == "__main__":
    sys.exit(main())
