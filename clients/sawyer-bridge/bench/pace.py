#!/usr/bin/env python3
"""Executed vs demonstrated duration of the Sawyer bridge's dry run.

For each scenario file: starts nothing but what it needs (an lfd-server on a
free loopback port with a temporary store), creates a skill from the
scenario's demonstrations, trains it as the scenario says, and runs
`sawyer-bridge --dry-run --json` with the scenario's obstacles, start, goal
and tool radius on a table in front of the robot. Prints, per scene, the
executed duration (last time_from_start), the demonstrated duration (the
skill's mean demonstration duration) and their ratio, plus the peak joint
velocity / acceleration / jerk as fractions of the bridge's default limits
(finite differences of the trajectory sampled every 2 ms).

    python3 clients/sawyer-bridge/bench/pace.py --bin target/debug \
        [--bridge PATH] [--table 0.6,-0.05,0.05,0] SCENARIO.json...
"""
import argparse
import csv
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

VLIM = [1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545]


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def hermite(p0, p1, v0, v1, h, t):
    d = p1 - p0
    a2 = (3 * d / h - 2 * v0 - v1) / h
    a3 = (-2 * d / h + v0 + v1) / (h * h)
    return p0 + v0 * t + a2 * t * t + a3 * t ** 3


def peaks(points, speed_ratio=0.3, accel_ratio=2.0, jerk_ratio=10.0):
    """Largest |v|/vmax, |a|/amax, |j|/jmax over joints (finite differences)."""
    dt = 0.002
    end = points[-1]["time_from_start"]
    n = int(end / dt) + 1
    k = 0
    samples = []
    for i in range(n):
        t = i * dt
        while k + 2 < len(points) and points[k + 1]["time_from_start"] <= t:
            k += 1
        a, b = points[k], points[k + 1]
        h = b["time_from_start"] - a["time_from_start"]
        s = min(max(t - a["time_from_start"], 0.0), h)
        samples.append([hermite(a["positions"][j], b["positions"][j], a["velocities"][j],
                                b["velocities"][j], h, s) for j in range(7)])
    out = [0.0, 0.0, 0.0]
    for i in range(3, len(samples)):
        for j in range(7):
            vm = VLIM[j] * speed_ratio
            am = vm * accel_ratio
            jm = am * jerk_ratio
            p = [samples[i - m][j] for m in range(4)]
            v = (p[0] - p[1]) / dt
            acc = (p[0] - 2 * p[1] + p[2]) / dt ** 2
            jk = (p[0] - 3 * p[1] + 3 * p[2] - p[3]) / dt ** 3
            out[0] = max(out[0], abs(v) / vm)
            out[1] = max(out[1], abs(acc) / am)
            out[2] = max(out[2], abs(jk) / jm)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True, help="directory with lfd-server, lfd, sawyer-bridge")
    ap.add_argument("--bridge", help="another sawyer-bridge binary to compare")
    ap.add_argument("--table", default="0.6,-0.05,0.05,0")
    ap.add_argument("--save", help="directory for each scene's dry-run JSON")
    ap.add_argument("scenarios", nargs="+")
    a = ap.parse_args()
    bridge = a.bridge or os.path.join(a.bin, "sawyer-bridge")
    tmp = tempfile.mkdtemp()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    server = subprocess.Popen([os.path.join(a.bin, "lfd-server"), "--listen", f"127.0.0.1:{port}",
                               "--store", os.path.join(tmp, "s.redb")],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(300):
            try:
                socket.create_connection(("127.0.0.1", port), 0.1).close()
                break
            except OSError:
                time.sleep(0.1)
        lfd = [os.path.join(a.bin, "lfd"), "--server", url]
        print(f"{'scene':<16} {'executed s':>10} {'demonstrated s':>14} {'ratio':>6} "
              f"{'v/vmax':>7} {'a/amax':>7} {'j/jmax':>7}")
        for i, path in enumerate(a.scenarios):
            sc = json.load(open(path))
            name = f"pace-{i}"
            subprocess.run(lfd + ["skill", "create", name, "--dimension", str(sc.get("dimension", 2))],
                           check=True, capture_output=True)
            files = []
            for k, d in enumerate(sc["demonstrations"]):
                f = os.path.join(tmp, f"{name}-{k}.csv")
                with open(f, "w", newline="") as fh:
                    w = csv.writer(fh)
                    w.writerow(["t", "x", "y", "z"][: 1 + len(d["samples"][0]) - 1])
                    w.writerows(d["samples"])
                files.append(f)
            subprocess.run(lfd + ["demo", "upload", name] + files, check=True, capture_output=True)
            tr = sc.get("train", {})
            targs = (["--components", str(tr["components"])] if "components" in tr else
                     ["--criterion", tr.get("criterion", "bic"),
                      "--max-components", str(tr.get("max_components", 10))])
            subprocess.run(lfd + ["train", name] + targs, check=True, capture_output=True)
            obs = os.path.join(tmp, f"{name}-obstacles.json")
            json.dump({"obstacles": sc.get("obstacles", [])}, open(obs, "w"))
            cmd = [bridge, "--server", url, "--skill", name, "--obstacles", obs,
                   "--table", a.table, "--dry-run", "--json"]
            if "start" in sc:
                cmd += ["--start", ",".join(map(str, sc["start"]))]
            if "goal" in sc:
                cmd += ["--goal", ",".join(map(str, sc["goal"]))]
            if "tool_radius" in sc:
                cmd += ["--tool-radius", str(sc["tool_radius"])]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                print(f"{sc.get('name', path):<16} bridge failed: {r.stderr.strip()[:200]}")
                continue
            out = json.loads(r.stdout)
            if a.save:
                os.makedirs(a.save, exist_ok=True)
                with open(os.path.join(a.save, os.path.basename(path)), "w") as fh:
                    fh.write(r.stdout)
            ex = out["points"][-1]["time_from_start"]
            demo = out.get("demonstrated_duration")
            if demo is None:
                ds = [d["samples"][-1][0] - d["samples"][0][0] for d in sc["demonstrations"]]
                demo = sum(ds) / len(ds)
            pv, pa, pj = peaks(out["points"])
            print(f"{sc.get('name', path):<16} {ex:>10.2f} {demo:>14.2f} {ex / demo:>6.2f} "
                  f"{pv:>7.2f} {pa:>7.2f} {pj:>7.2f}")
            sys.stdout.flush()
    finally:
        server.terminate()
        server.wait()


if __name__ == "__main__":
    main()
