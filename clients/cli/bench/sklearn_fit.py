#!/usr/bin/env python3
"""The CONTRACTS §4 `fit` benchmark workload on scikit-learn, for comparison
with `lfd bench --scenario FILE --json`.

Workload: X = one row [t/T, x, y(, z)] per demonstration sample (t from the
demo's first sample, T that demo's duration), no alignment; GaussianMixture
with K = train.components (6 when absent), covariance_type='full',
reg_covar=1e-6, tol=1e-3 (sklearn stops when the per-sample lower-bound gain
is below tol, the same rule), max_iter=100, init_params='k-means++',
random_state=0. Prints the median wall time of `fit` over --repeats runs.

    pip install scikit-learn==1.9.1 numpy==2.4.6
    python3 clients/cli/bench/sklearn_fit.py examples/paper-sweep/scenario.json
"""
import argparse
import json
import os
import statistics
import sys
import time

# One BLAS thread, like the single-threaded Rust fit (override by exporting
# OMP_NUM_THREADS); multi-threaded BLAS on a small shared machine only thrashes.
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
import sklearn  # noqa: E402
from sklearn.mixture import GaussianMixture  # noqa: E402


def rows(scenario: dict) -> np.ndarray:
    out = []
    for d in scenario["demonstrations"]:
        s = d["samples"]
        t0, t1 = s[0][0], s[-1][0]
        for r in s:
            out.append([(r[0] - t0) / (t1 - t0), *r[1:]])
    return np.asarray(out, dtype=np.float64)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario")
    ap.add_argument("--repeats", type=int, default=11)
    a = ap.parse_args()
    sc = json.load(open(a.scenario))
    X = rows(sc)
    k = sc.get("train", {}).get("components", 6)
    times, gm = [], None
    for _ in range(a.repeats):
        gm = GaussianMixture(n_components=k, covariance_type="full", reg_covar=1e-6, tol=1e-3,
                             max_iter=100, init_params="k-means++", random_state=0)
        t0 = time.perf_counter()
        gm.fit(X)
        times.append(time.perf_counter() - t0)
    print(json.dumps({"fit": {
        "median_s": statistics.median(times),
        "iterations": int(gm.n_iter_),
        "mean_log_likelihood": float(gm.score(X)),
        "samples": int(X.shape[0]),
        "components": k,
        "converged": bool(gm.converged_),
    }, "versions": {"python": sys.version.split()[0], "scikit-learn": sklearn.__version__, "numpy": np.__version__}}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
