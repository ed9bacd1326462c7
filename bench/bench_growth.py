"""How a learner's cost per compass step grows with its dictionary, and a step's with the
world's area.

Learner: feeds RVMTD (the navigation preset: joint targets, a refit every step) and GPTD
the transitions of compass random walks (0.5 m steps, 100 per episode, reward -1) over an
open square big enough for the dictionary to reach ``--max-dict`` entries, and times each
update. It prints the mean milliseconds per step in dictionary-size bins and the growth
exponent between bins (the slope of log time against log size: 1 for linear, 2 for
``M^2``), and with ``--plot`` draws both. World: times headless GPTD compass steps (the
learner's share small) on each ``--worlds`` task, so the simulator's share shows.

    .venv/bin/python bench/bench_growth.py --max-dict 2000 --plot growth.png
    .venv/bin/python bench/bench_growth.py --learner-only --max-dict 800
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
from rvmtd_core.presets import make_learner
from rvmtd_core.threads import limit_blas_threads

BINS = (100, 200, 400, 700, 1000, 1500, 2000, 3000)


def _learner(method):
    from rvmtd_ros.experiment import (
        NAV_LEARNER_OPTS,
        NAV_NU,
        NAV_OPTIMISTIC_VALUE,
        NAV_STATE_VARIANCE,
    )

    kernel = StateActionKernel(GaussianKernel([NAV_STATE_VARIANCE] * 2),
                               compass_action_kernel())
    return make_learner(method, kernel, NAV_NU, optimistic_value=NAV_OPTIMISTIC_VALUE,
                        **NAV_LEARNER_OPTS)


def learner_growth(method, max_dict, seed=0, time_budget=600.0):
    """``[(dictionary size, seconds)]`` per update until the dictionary reaches
    ``max_dict`` entries or ``time_budget`` seconds pass."""
    rng = np.random.default_rng(seed)
    learner = _learner(method)
    side = 2.2 * np.sqrt(max_dict)  # the walk's square: room for max_dict entries
    out = []
    t_start = time.perf_counter()
    while learner.dictionary_size < max_dict and time.perf_counter() - t_start < time_budget:
        s = rng.uniform(0, side, 2)
        learner.begin_episode()
        for t in range(100):
            a = int(rng.integers(8))
            th = a * np.pi / 4
            s_next = np.clip(s + 0.5 * np.array([np.cos(th), np.sin(th)]), 0, side)
            a_next = None if t == 99 else int(rng.integers(8))
            t0 = time.perf_counter()
            learner.update(s, a, -1.0, s_next, a_next, False)
            out.append((learner.dictionary_size, time.perf_counter() - t0))
            s = s_next
        t0 = time.perf_counter()
        learner.end_episode()
        out[-1] = (out[-1][0], out[-1][1] + time.perf_counter() - t0)
    return out


def _binned(samples):
    sizes = np.array([m for m, _ in samples])
    secs = np.array([s for _, s in samples])
    rows = []
    for lo, hi in zip((0,) + BINS, BINS):
        sel = (sizes > lo) & (sizes <= hi)
        if sel.sum() >= 20:
            rows.append((float(np.median(sizes[sel])), float(secs[sel].mean())))
    return rows


def world_growth(worlds, episodes=3, seed=0):
    from rvmtd_core import experiment as core
    from rvmtd_ros import experiment as nav

    out = []
    for world in worlds:
        env_name = world if world.startswith('nav') else f'nav:{world}'
        if world in ('s1', 's2'):
            env_name = f'nav-{world}'
        preset = nav.get_preset(env_name)
        env = preset.make_env()
        area = float(np.prod(np.subtract(env.occ_map.extent[2:], env.occ_map.extent[:2])))
        t0 = time.perf_counter()
        rows, _ = core.run_seed(preset, env_name, 'gptd', seed, episodes)
        wall = time.perf_counter() - t0
        steps = sum(int(r['steps']) for r in rows)
        out.append((world, area, env.occ_map.width * env.occ_map.height, 1000 * wall / steps))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--max-dict', type=int, default=1000)
    ap.add_argument('--methods', nargs='+', default=['rvmtd', 'gptd'])
    ap.add_argument('--worlds', nargs='+', default=['s1'])
    ap.add_argument('--learner-only', action='store_true')
    ap.add_argument('--budget', type=float, default=600.0, help='seconds per learner')
    ap.add_argument('--plot', default=None, help='PNG file for the learner curves')
    a = ap.parse_args()
    curves = {}
    for method in a.methods:
        rows = _binned(learner_growth(method, a.max_dict, time_budget=a.budget))
        curves[method] = rows
        print(f'{method}: ms per compass step (learner only) by dictionary size')
        prev = None
        for m, sec in rows:
            slope = '' if prev is None else (
                f'  growth exponent {np.log(sec / prev[1]) / np.log(m / prev[0]):.2f}')
            print(f'  M ~ {m:6.0f}: {1000 * sec:8.2f} ms{slope}')
            prev = (m, sec)
    if not a.learner_only:
        print('a compass step, headless GPTD (simulator + learner), by world')
        for world, area, cells, ms in world_growth(a.worlds):
            print(f'  {world}: {area:7.1f} m^2, {cells} cells: {ms:.2f} ms per compass step')
    if a.plot:
        import matplotlib

        matplotlib.use('Agg')
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for method, rows in curves.items():
            if rows:
                m, s = zip(*rows)
                ax.loglog(m, np.array(s) * 1000, 'o-', label=method)
        ax.set_xlabel('dictionary size M')
        ax.set_ylabel('ms per compass step (learner)')
        ax.grid(alpha=0.3, which='both')
        ax.legend()
        fig.tight_layout()
        fig.savefig(a.plot, dpi=100)
        print(f'plot: {a.plot}')


if __name__ == '__main__':
    limit_blas_threads()
    main()
