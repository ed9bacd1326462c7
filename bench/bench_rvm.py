"""Fit time of FastRVM against its previous implementation and fastrvm's C++ SparseBayes.

Three cases, each timed in this one command with the candidates interleaved repeat by
repeat, as the median CPU time of this process per fit (the machine is shared: wall time
would count the waits for a core; ratios are what count):

- noisy sinc, n = 150 and n = 1000, fitted on the precomputed design matrix (kernel time
  excluded) by the previous ``FastRVM`` (``test/unit/reference_rvm.py``, the "before"),
  the current one and fastrvm, one thread each;
- a chain of warm-started ``fit_gram`` calls as RVMTD makes them (statistics of a growing
  set of rows over a dictionary of M = 100 and 400 entries, at most 50 iterations each,
  noise re-estimated), previous against current; fastrvm has no such entry point.

Every case also reports whether the relevance vectors agree. Run from the repo root:

    .venv/bin/python bench/bench_rvm.py [--repeats-150 60] [--repeats-1000 11]
"""

from __future__ import annotations

import os

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from rvmtd_core.sparse_bayes import FastRVM  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test',
                                'unit'))
import reference_rvm  # noqa: E402


def _sinc(n, seed=0):
    rng = np.random.default_rng(seed)
    x = np.linspace(-10, 10, n)
    t = np.sinc(x / np.pi) + rng.normal(0, 0.1, n)
    return np.exp(-((x[:, None] - x[None, :]) ** 2) / 2.0), t


def rvmtd_like_chain(M, seed=0, batches=10, rows=300, width=0.08):
    """An RVMTD-like chain of growing statistics (:func:`reference_rvm.gram_chain`)."""
    return list(reference_rvm.gram_chain(M, seed, batches, rows, width, bumps=40))


def _interleaved(fns, repeats):
    """Median CPU seconds of each of ``fns`` over ``repeats`` rounds, and their last outputs."""
    times = {name: [] for name in fns}
    outs = {}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.process_time()
            outs[name] = fn()
            times[name].append(time.process_time() - t0)
    return {name: float(np.median(v)) for name, v in times.items()}, outs


def _fastrvm_fit(Phi, t):
    from fastrvm import _sparsebayes_bindings as sb

    eng = sb.SparseBayes(sb.Likelihood.Gaussian, 10000, False, False, False, True, False, None)
    out = eng.inference(Phi, t)
    return np.sort(np.asarray(out['relevant_idx']).ravel())


def _chain_fit(cls, stats):
    m = cls(max_iter=50)
    rel = []
    for s in stats:
        m.fit_gram(*s, warm_start=True)
        rel.append(m.relevant_.copy())
    return rel


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--repeats-150', type=int, default=60)
    ap.add_argument('--repeats-1000', type=int, default=11)
    ap.add_argument('--repeats-chain', type=int, default=5)
    a = ap.parse_args()

    print('fit on noisy sinc (CPU ms per fit, median)')
    print(f'{"n":>6s} {"before":>8s} {"now":>8s} {"fastrvm":>8s} {"now/fastrvm":>12s} '
          f'{"now/before":>11s} {"same RVs":>9s}')
    for n, repeats in ((150, a.repeats_150), (1000, a.repeats_1000)):
        Phi, t = _sinc(n)
        med, out = _interleaved({
            'before': lambda Phi=Phi, t=t: reference_rvm.FastRVM(max_iter=10000).fit(Phi, t),
            'now': lambda Phi=Phi, t=t: FastRVM(max_iter=10000).fit(Phi, t),
            'fastrvm': lambda Phi=Phi, t=t: _fastrvm_fit(Phi, t),
        }, repeats)
        same = (np.array_equal(out['now'].relevant_, out['fastrvm'])
                and np.array_equal(out['now'].relevant_, out['before'].relevant_))
        print(f'{n:6d} {med["before"] * 1e3:8.2f} {med["now"] * 1e3:8.2f} '
              f'{med["fastrvm"] * 1e3:8.2f} {med["now"] / med["fastrvm"]:12.2f} '
              f'{med["now"] / med["before"]:11.2f} {str(same):>9s}')

    print('RVMTD-like chain of 10 warm-started fit_gram calls, max_iter 50 '
          '(CPU ms per call, median)')
    print(f'{"M":>6s} {"before":>8s} {"now":>8s} {"now/before":>11s} {"RVs":>5s} '
          f'{"same RVs":>9s}')
    for M in (100, 400):
        stats = rvmtd_like_chain(M)
        med, out = _interleaved({
            'before': lambda stats=stats: _chain_fit(reference_rvm.FastRVM, stats),
            'now': lambda stats=stats: _chain_fit(FastRVM, stats),
        }, a.repeats_chain)
        same = all(np.array_equal(x, y) for x, y in zip(out['now'], out['before']))
        per = {k: v / len(stats) for k, v in med.items()}
        print(f'{M:6d} {per["before"] * 1e3:8.2f} {per["now"] * 1e3:8.2f} '
              f'{per["now"] / per["before"]:11.2f} {out["now"][-1].size:5d} {str(same):>9s}')


if __name__ == '__main__':
    main()
