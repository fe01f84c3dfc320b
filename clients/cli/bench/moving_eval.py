#!/usr/bin/env python3
"""Moving-obstacle evaluation: random crossing scenes run through `lfd scenario run`.

For every static scenario in a directory, this makes N moving scenes: 1-4 discs (balls in 3-D)
of radius 5-12 mm cross the skill's obstacle-free path at 1-5 cm/s, each one passing through
the point where the GMR mean is at a random instant between 25 % and 85 % of the demonstrated
duration, from a direction 60-120 degrees off the path's tangent, then stopping 8 cm beyond
the crossing. A scene is redrawn when a disc would start on the robot or end on the path. The
scenario's static obstacles stay. Each scene runs the product's closed loop (`lfd scenario run
FILE --json`: a simulated robot at 100 Hz, current poses only) and the script tallies what
happened: arrived with the margin kept, ended by a safe stop, or collided (never allowed).

Only the Python standard library is used; every random choice comes from `--seed`.

    python3 clients/cli/bench/moving_eval.py --lfd target/release/lfd \\
        --scenarios DIR --scenes 4 --seed 1 --keep /tmp/moving-scenes
"""
import argparse
import json
import math
import os
import random
import subprocess
import sys
import tempfile
import time


def run_lfd(lfd, path):
    out = subprocess.run(
        [lfd, "scenario", "run", path, "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    if out.returncode != 0:
        raise RuntimeError(f"{path}: lfd exited {out.returncode}: {out.stderr.strip()[-400:]}")
    return json.loads(out.stdout)


def sub(a, b):
    return [x - y for x, y in zip(a, b)]


def add(a, b):
    return [x + y for x, y in zip(a, b)]


def scale(a, s):
    return [x * s for x in a]


def norm(a):
    return math.sqrt(sum(x * x for x in a))


def unit(a):
    n = norm(a)
    return scale(a, 1.0 / n) if n > 0 else a


def crossing_direction(rng, tangent):
    """A unit vector 60-120 degrees off `tangent` (2-D: a rotation; 3-D: a random tilt)."""
    if len(tangent) == 2:
        ang = math.radians(rng.uniform(60, 120)) * rng.choice([-1, 1])
        c, s = math.cos(ang), math.sin(ang)
        return [c * tangent[0] - s * tangent[1], s * tangent[0] + c * tangent[1]]
    while True:
        r = unit([rng.gauss(0, 1) for _ in range(3)])
        cos = sum(x * y for x, y in zip(r, tangent))
        if abs(cos) <= 0.5:
            return r


def at(ref, t):
    """The reference position at time t (linear between waypoints)."""
    for a, b in zip(ref, ref[1:]):
        if a["t"] <= t <= b["t"]:
            u = (t - a["t"]) / max(b["t"] - a["t"], 1e-12)
            return add(a["position"], scale(sub(b["position"], a["position"]), u))
    return ref[-1]["position"]


def make_scene(rng, base, ref, duration):
    """A moving scene from a static scenario `base` and its GMR mean `ref`; None after 200 tries."""
    tool, margin = base.get("tool_radius", 0.004), base.get("margin", 0.001)
    start, goal = ref[0]["position"], ref[-1]["position"]
    path = [w["position"] for w in ref]
    obstacles = list(base.get("obstacles", []))
    n = rng.randint(1, 4)
    for i in range(n):
        for _ in range(200):
            r = rng.uniform(0.005, 0.012)
            v = rng.uniform(0.01, 0.05)
            tc = rng.uniform(0.25, 0.85) * duration
            pc = at(ref, tc)
            tangent = unit(sub(at(ref, tc + 0.05), at(ref, tc - 0.05)))
            d = crossing_direction(rng, tangent)
            c0 = sub(pc, scale(d, v * tc))
            t_end = tc + 0.08 / v
            c_end = add(c0, scale(d, v * t_end))
            keep_off = r + tool + margin + 0.005
            if norm(sub(c0, start)) < keep_off or norm(sub(c0, goal)) < keep_off:
                continue
            if min(norm(sub(c_end, p)) for p in path) < keep_off:
                continue
            shape = "sphere"
            obstacles.append({
                "id": f"mover{i}",
                shape: {"center": [round(x, 6) for x in c0], "radius": round(r, 6)},
                "motion": [[0.0] + [0.0] * len(c0),
                           [round(t_end, 6)] + [round(x, 6) for x in scale(d, v * t_end)]],
            })
            break
        else:
            return None
    scene = dict(base)
    scene["obstacles"] = obstacles
    return scene


def percentile(v, q):
    if not v:
        return float("nan")
    s = sorted(v)
    return s[max(1, min(len(s), math.ceil(q * len(s)))) - 1]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lfd", default="target/release/lfd")
    ap.add_argument("--scenarios", required=True, help="directory of static scenario files")
    ap.add_argument("--scenes", type=int, default=4, help="moving scenes per scenario")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--keep", help="directory to write the scenes and results to")
    ap.add_argument("--json", action="store_true", help="print the per-scene rows as JSON")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    keep = a.keep or tempfile.mkdtemp(prefix="moving-eval-")
    os.makedirs(keep, exist_ok=True)
    files = sorted(f for f in os.listdir(a.scenarios) if f.endswith(".json"))
    rows = []
    t0 = time.time()
    for f in files:
        base = json.load(open(os.path.join(a.scenarios, f)))
        if any("motion" in o for o in base.get("obstacles", [])):
            continue
        free = dict(base)
        free["obstacles"] = []
        free_path = os.path.join(keep, f"free-{f}")
        json.dump(free, open(free_path, "w"))
        ref = run_lfd(a.lfd, free_path)["trajectory"]
        duration = ref[-1]["t"]
        for k in range(a.scenes):
            scene = make_scene(rng, base, ref, duration)
            if scene is None:
                print(f"{f}: no scene {k} after 200 draws", file=sys.stderr)
                continue
            name = f"{f[:-5]}-moving-{k}"
            scene["name"] = name
            p = os.path.join(keep, name + ".json")
            json.dump(scene, open(p, "w"))
            res = run_lfd(a.lfd, p)
            json.dump(res, open(os.path.join(keep, name + ".result.json"), "w"))
            v = res["verification"]
            collided = v["min_clearance"] < 0.0
            margin_kept = v["min_clearance"] >= scene.get("margin", 0.001) - 1e-9
            executed = res["executed"]
            speed = max(
                (norm(sub(b["position"], a_["position"])) / (b["t"] - a_["t"])
                 for a_, b in zip(executed, executed[1:])),
                default=0.0,
            )
            rows.append({
                "scene": name,
                "movers": sum("motion" in o for o in scene["obstacles"]),
                "static": sum("motion" not in o for o in scene["obstacles"]),
                "success": v["success"],
                "stopped": res["stopped"],
                "collided": collided,
                "margin_kept": margin_kept,
                "min_clearance_mm": v["min_clearance"] * 1e3,
                "mover_clearance_mm": min(
                    (c["clearance"] * 1e3 for c in v.get("clearances", [])
                     if c["obstacle_id"].startswith("mover")),
                    default=float("nan"),
                ),
                "executed_s": executed[-1]["t"],
                "duration_ratio": executed[-1]["t"] / duration,
                "peak_speed": speed,
                "p50_ms": res["replan_latency"]["p50_s"] * 1e3,
                "p99_ms": res["replan_latency"]["p99_s"] * 1e3,
                "replans": res["replans"],
                "reason": v["reason"],
            })
            r = rows[-1]
            print(
                f"{name:34s} movers {r['movers']} static {r['static']} "
                f"{'ok     ' if r['success'] else ('STOPPED' if r['stopped'] else 'FAILED ')} "
                f"clearance {r['min_clearance_mm']:7.3f} mm (movers {r['mover_clearance_mm']:7.3f})  "
                f"x{r['duration_ratio']:.2f}  "
                f"p99 {r['p99_ms']:.2f} ms",
                file=sys.stderr,
            )
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    n = len(rows)
    ok = sum(r["success"] for r in rows)
    stopped = sum(r["stopped"] and not r["collided"] for r in rows)
    collided = sum(r["collided"] for r in rows)
    false_claims = sum(r["success"] and not r["margin_kept"] for r in rows)
    p99 = [r["p99_ms"] for r in rows]
    p50 = [r["p50_ms"] for r in rows]
    ratio = [r["duration_ratio"] for r in rows if r["success"]]
    summary = (
        f"scenes {n}; arrived with the margin {ok} ({100.0 * ok / max(n, 1):.1f} %); "
        f"safe stops {stopped}; collisions {collided}; success claimed without the margin {false_claims}; "
        f"replan latency per scene: median p50 {percentile(p50, 0.5):.2f} ms, "
        f"median p99 {percentile(p99, 0.5):.2f} ms, worst p99 {max(p99, default=float('nan')):.2f} ms; "
        f"executed / demonstrated duration median {percentile(ratio, 0.5):.2f}, "
        f"p95 {percentile(ratio, 0.95):.2f}; {time.time() - t0:.0f} s; scenes in {keep}"
    )
    print(summary)


if __name__ == "__main__":
    main()
