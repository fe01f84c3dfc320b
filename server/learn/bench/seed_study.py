#!/usr/bin/env python3
"""A single EM start is a draw among local optima: lfd against scikit-learn
over many seeds, on the same rows.

For each data set (the paper-sweep fit rows [t/T, x, y] of
`clients/cli/bench/sklearn_fit.py`, and the 3000 synthetic S rows of
`sklearn_compare.py`), scikit-learn's GaussianMixture (K = 6, full
covariances, reg_covar 1e-6, tol 1e-3, k-means++ start, one init) is fitted
for random_state 0..SEEDS-1, and lfd-learn's fit for seed 0..SEEDS-1 (the
`seed_ll` example). Printed: the median and worst mean log-likelihood of
each, the share of each side's fits within 0.01 of scikit-learn's median,
and the probability that a random lfd fit is at least a random
scikit-learn fit − 0.01.

    python3 -m venv /tmp/skl && /tmp/skl/bin/pip install scikit-learn numpy
    cargo build --release -p lfd-learn --example seed_ll
    /tmp/skl/bin/python server/learn/bench/seed_study.py --seeds 200
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import numpy as np
from sklearn.mixture import GaussianMixture

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "clients", "cli", "bench"))
sys.path.insert(0, HERE)
from sklearn_compare import demo  # noqa: E402
from sklearn_fit import rows  # noqa: E402


def data_sets() -> dict:
    with open(os.path.join(ROOT, "examples", "paper-sweep", "scenario.json")) as f:
        sweep = rows(json.load(f))
    demos = [demo(j, 1000) for j in range(3)]
    synthetic = np.asarray([[r[0] / 2.0, r[1], r[2]] for d in demos for r in d])
    return {"paper-sweep": np.asarray(sweep, dtype=np.float64), "synthetic S": synthetic}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--example", default=os.path.join(ROOT, "target", "release", "examples", "seed_ll"))
    a = ap.parse_args()
    for name, x in data_sets().items():
        sk = [float(GaussianMixture(n_components=6, covariance_type="full", reg_covar=1e-6, tol=1e-3,
                                    max_iter=100, init_params="k-means++", random_state=s).fit(x).score(x))
              for s in range(a.seeds)]
        with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as f:
            np.savetxt(f, x, delimiter=",", fmt="%.17g")
            path = f.name
        out = subprocess.run([a.example, path, str(a.seeds)], check=True, capture_output=True, text=True).stdout
        os.unlink(path)
        ours = [json.loads(l)["ll"] for l in out.splitlines() if l.strip()]
        med = statistics.median(sk)
        within = lambda v: sum(1 for l in v if l >= med - 0.01) / len(v)  # noqa: E731
        pairs = sum(1 for o in ours for s in sk if o >= s - 0.01) / (len(ours) * len(sk))
        print(f"{name} ({x.shape[0]} rows, {a.seeds} seeds each)")
        print(f"  scikit-learn: median {med:.4f}, worst {min(sk):.4f}, seed 0 {sk[0]:.4f}, "
              f"within 0.01 of its median {within(sk):.2f}")
        print(f"  lfd:          median {statistics.median(ours):.4f}, worst {min(ours):.4f}, seed 0 {ours[0]:.4f}, "
              f"within 0.01 of scikit-learn's median {within(ours):.2f}")
        print(f"  P(random lfd fit >= random scikit-learn fit - 0.01) = {pairs:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
