#!/usr/bin/env python3
"""EM fit and BIC sweep: lfd against scikit-learn, single-threaded, in one run.

Data: three smooth synthetic S-shaped demonstrations of --samples samples
each, generated here (the formulas of the `em_profile` example of lfd-learn):
rows [t/T, x, y]. Workload: K = 6 (fit) and K = 1..10 (BIC sweep), full
covariances, reg_covar 1e-6, tolerance 1e-3 on the mean log-likelihood gain,
at most 100 iterations, k-means++ initialisation, random_state / seed 0.

scikit-learn is timed in this process (one BLAS/OpenMP thread), then the
`em_profile` example of lfd-learn, which builds the same rows, is run and the
ratios printed. Timings are wall-clock medians; on a shared machine compare the
ratios of one run, not absolute figures across runs.

    python3 -m venv /tmp/skl && /tmp/skl/bin/pip install scikit-learn numpy
    cargo build --release -p lfd-learn --example em_profile
    /tmp/skl/bin/python server/learn/bench/sklearn_compare.py
"""
import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
           "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_v] = "1"

import numpy as np  # noqa: E402
import sklearn  # noqa: E402
from sklearn.mixture import GaussianMixture  # noqa: E402


def demo(j: int, n: int) -> list:
    """Demonstration j: an S traced in 2 s, per-demo offset, amplitude, time warp."""
    out = []
    for i in range(n):
        s = i / (n - 1)
        w = s + 0.05 * j * s * (1.0 - s)
        x = 0.05 * (1.0 + 0.08 * j) * math.sin(math.tau * w) + 0.004 * j * math.sin(0.5 * math.tau * s)
        y = 0.2 * w + 0.003 * j
        out.append([2.0 * s, x, y])
    return out


def gm(k: int) -> GaussianMixture:
    return GaussianMixture(n_components=k, covariance_type="full", reg_covar=1e-6, tol=1e-3,
                           max_iter=100, init_params="k-means++", random_state=0)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="target/release/examples/em_profile",
                    help="the em_profile example of lfd-learn (release build)")
    ap.add_argument("--samples", type=int, default=1000, help="samples per demonstration")
    ap.add_argument("--repeats", type=int, default=11)
    a = ap.parse_args()

    demos = [demo(j, a.samples) for j in range(3)]
    X = np.asarray([[r[0] / 2.0, r[1], r[2]] for d in demos for r in d], dtype=np.float64)

    fit_t, m = [], None
    for _ in range(a.repeats):
        m = gm(6)
        t0 = time.perf_counter()
        m.fit(X)
        fit_t.append(time.perf_counter() - t0)
    sk_fit = {"median_s": statistics.median(fit_t), "iterations": int(m.n_iter_),
              "mean_log_likelihood": float(m.score(X))}
    sweep_t, bics = [], []
    for _ in range(max(1, a.repeats // 2)):
        bics = []
        t0 = time.perf_counter()
        for k in range(1, 11):
            bics.append(gm(k).fit(X).bic(X))
        sweep_t.append(time.perf_counter() - t0)
    sk_sweep = {"median_s": statistics.median(sweep_t), "best_k": 1 + int(np.argmin(bics))}

    env = dict(os.environ, EM_PROFILE_SAMPLES=str(a.samples))
    out = subprocess.run([a.profile, str(a.repeats), "--json"], env=env,
                         check=True, capture_output=True, text=True).stdout
    ours = json.loads(out)
    of, osw = ours["fit"], ours["sweep"]

    print(f"python {sys.version.split()[0]}, scikit-learn {sklearn.__version__}, numpy {np.__version__}; "
          f"{X.shape[0]} rows x {X.shape[1]}, {a.repeats} repeats, 1 thread")
    print("| workload | lfd | scikit-learn | ratio |")
    print("|---|---|---|---|")
    print(f"| fit K=6 (iterations, mean LL) | {of['median_s'] * 1e3:.2f} ms ({of['iterations']}, "
          f"{of['mean_log_likelihood']:.4f}) | {sk_fit['median_s'] * 1e3:.2f} ms ({sk_fit['iterations']}, "
          f"{sk_fit['mean_log_likelihood']:.4f}) | {sk_fit['median_s'] / of['median_s']:.1f}x |")
    print(f"| BIC sweep K=1..10 (chosen K) | {osw['median_s'] * 1e3:.2f} ms ({osw['best_k']}) | "
          f"{sk_sweep['median_s'] * 1e3:.2f} ms ({sk_sweep['best_k']}) | "
          f"{sk_sweep['median_s'] / osw['median_s']:.1f}x |")
    print(f"| EM iteration, ns per sample-component | {of['em_ns_per_sample_component']:.2f} | - | - |")
    g = ours["gmr"]
    print(f"| GMR {g['points']} points, K={g['components']}, flat / nalgebra | "
          f"{g['flat_median_s'] * 1e6:.1f} us / {g['median_s'] * 1e6:.1f} us | - | - |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
