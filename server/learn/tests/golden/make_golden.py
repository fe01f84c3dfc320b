#!/usr/bin/env python3
"""Generates the golden fixtures for lfd-learn from independent references.

References: scikit-learn's GaussianMixture (EM path, log-likelihood, BIC/AIC)
and the `gmr` package (Gaussian mixture regression). CI does not run this
script; it only reads the committed `fixtures.json`.

Run from the repository root:

    python3 -m venv /tmp/golden-venv
    /tmp/golden-venv/bin/pip install scikit-learn gmr numpy
    /tmp/golden-venv/bin/python server/learn/tests/golden/make_golden.py

Dataset: the CONTRACTS §4 benchmark rows [t/T, x, y] of
`server/learn/tests/data/paper-sweep.json` (a copy of
shared/scenarios/paper-sweep.json), every 10th sample of each demonstration.

EM path: sklearn is given fixed initial weights, means and precisions
(`weights_init`, `means_init`, `precisions_init`) computed here from K equal
phase bins, so no random initialisation is involved; for n = 1, 2, 5, 10 EM
iterations (tol=0, so exactly n M-steps) the resulting parameters are stored.
The Rust side runs `GmmParams::fit_from` from the same initial model.
(The ridge makes EM not exactly monotone: on this data sklearn's mean
log-likelihood peaks at iteration 9 and then slowly falls; our EM stops at the
first non-positive gain, i.e. after iteration 10, so n stops at 10.)
"""
import json
import os
import sys
import warnings

import numpy as np
import sklearn
import gmr
import scipy
from sklearn.mixture import GaussianMixture
from sklearn.exceptions import ConvergenceWarning

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "data", "paper-sweep.json")
K = 4
REG = 1e-6


def rows():
    sc = json.load(open(DATA))
    out = []
    for d in sc["demonstrations"]:
        s = np.array(d["samples"], dtype=float)
        t = s[:, 0]
        ph = (t - t[0]) / (t[-1] - t[0])
        r = np.column_stack([ph, s[:, 1:]])
        out.append(r[::10])
    return np.vstack(out)


def initial(X):
    order = np.argsort(X[:, 0], kind="stable")
    bins = np.array_split(order, K)
    w = np.array([len(b) for b in bins], dtype=float) / len(X)
    mu = np.array([X[b].mean(axis=0) for b in bins])
    cov = np.array([np.cov(X[b].T, bias=True) + REG * np.eye(X.shape[1]) for b in bins])
    return w, mu, cov


def model_dict(w, mu, cov):
    return {"weights": w.tolist(), "means": mu.tolist(), "covariances": cov.tolist()}


def mixture_moments(g):
    """Mean and covariance of a gmr.GMM (sum_k h_k (S_k + m_k m_k^T) - m m^T)."""
    m = (g.priors[:, None] * g.means).sum(axis=0)
    s = sum(p * (c + np.outer(mk, mk)) for p, mk, c in zip(g.priors, g.means, g.covariances))
    return m, s - np.outer(m, m)


def main():
    X = rows()
    n, d = X.shape
    w0, mu0, cov0 = initial(X)
    prec0 = np.array([np.linalg.inv(c) for c in cov0])
    em = []
    final = None
    for iters in [1, 2, 5, 10]:
        g = GaussianMixture(
            n_components=K, covariance_type="full", reg_covar=REG, tol=0.0, max_iter=iters,
            weights_init=w0, means_init=mu0, precisions_init=prec0, init_params="kmeans", random_state=0,
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            g.fit(X)
        assert g.n_iter_ == iters
        em.append({
            "iterations": iters,
            "model": model_dict(g.weights_, g.means_, g.covariances_),
            "mean_log_likelihood": float(g.score(X)),
        })
        final = g
    # Criteria of a GIVEN model (the 20-iteration one) on the same data.
    given = final
    ll = float(given.score_samples(X).sum())
    p = K - 1 + K * d + K * d * (d + 1) // 2
    criteria = {
        "log_likelihood": ll,
        "bic": float(given.bic(X)),
        "aic": float(given.aic(X)),
        "n_parameters": p,
        "samples": n,
    }
    # GMR of the given model with the `gmr` package.
    gg = gmr.GMM(n_components=K, priors=given.weights_, means=given.means_, covariances=given.covariances_)
    splits = []
    for inputs in ([0], [0, 2], [1]):
        inputs_a = np.array(inputs)
        outputs = [i for i in range(d) if i not in inputs]
        if inputs == [0]:
            queries = np.linspace(-0.05, 1.05, 23)[:, None]
        elif inputs == [0, 2]:
            queries = np.column_stack([np.linspace(0.0, 1.0, 11), np.linspace(0.0, 0.1, 11)])
        else:
            queries = np.linspace(0.0, 0.12, 9)[:, None]
        means, covs = [], []
        pred = gg.predict(inputs_a, queries)
        for q, pm in zip(queries, pred):
            c = gg.condition(inputs_a, q)
            m, s = mixture_moments(c)
            assert np.allclose(m, pm, rtol=1e-9, atol=1e-12)
            means.append(m.tolist())
            covs.append(s.tolist())
        splits.append({"inputs": inputs, "outputs": outputs, "queries": queries.tolist(), "means": means, "covariances": covs})
    out = {
        "generator": "server/learn/tests/golden/make_golden.py",
        "versions": {
            "python": sys.version.split()[0], "numpy": np.__version__, "scipy": scipy.__version__,
            "scikit-learn": sklearn.__version__, "gmr": gmr.__version__,
        },
        "reg_covar": REG,
        "data": X.tolist(),
        "initial": model_dict(w0, mu0, cov0),
        "em": em,
        "criteria": criteria,
        "given": model_dict(given.weights_, given.means_, given.covariances_),
        "gmr": splits,
    }
    path = os.path.join(HERE, "fixtures.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print("wrote", path, "rows", n, "versions", out["versions"])


if __name__ == "__main__":
    main()
