"""Fit time of our FastRVM against fastrvm's C++ SparseBayes on the same noisy-sinc data.

Both get the same precomputed design matrix (kernel time excluded), one thread each;
prints the median over repeats and the ratio ours / fastrvm. Run from the repo root:

    .venv/bin/python bench/bench_rvm.py
"""

from __future__ import annotations

import os

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import time  # noqa: E402

import numpy as np  # noqa: E402
from rvmtd_core.sparse_bayes import FastRVM  # noqa: E402


def _data(n, seed=0):
    rng = np.random.default_rng(seed)
    x = np.linspace(-10, 10, n)
    t = np.sinc(x / np.pi) + rng.normal(0, 0.1, n)
    return np.exp(-((x[:, None] - x[None, :]) ** 2) / 2.0), t


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def main():
    from fastrvm import _sparsebayes_bindings as sb

    print(f'{"n":>6s} {"ours ms":>9s} {"fastrvm ms":>11s} {"ratio":>7s} {"same RVs":>9s}')
    for n, repeats in ((150, 30), (1000, 7)):
        Phi, t = _data(n)
        ours_t, ours = _median_time(
            lambda Phi=Phi, t=t: FastRVM(max_iter=10000).fit(Phi, t), repeats)

        def ref_fit(Phi=Phi, t=t):
            eng = sb.SparseBayes(sb.Likelihood.Gaussian, 10000, False, False, False, True,
                                 False, None)
            return eng.inference(Phi, t)

        ref_t, ref = _median_time(ref_fit, repeats)
        same = np.array_equal(ours.relevant_, np.sort(np.asarray(ref['relevant_idx']).ravel()))
        print(f'{n:6d} {ours_t * 1e3:9.2f} {ref_t * 1e3:11.2f} {ours_t / ref_t:7.2f} '
              f'{str(same):>9s}')


if __name__ == '__main__':
    main()
