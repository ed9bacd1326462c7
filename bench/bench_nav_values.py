"""How close the learned action values come to the optimal ones while a learner trains.

It trains a method headless on a world with ``rvmtd-experiment --env nav-<world>``'s
settings and, every ``--every`` episodes, compares the greedy value
``V(s) = max_a Q(s, a)`` (over the headings the map leaves clear) on sampled free states
with the exact ``V*`` of ``bench_nav_ceiling.py`` (fewest compass steps on the geodesic
step field). It prints the correlation of ``V`` with ``V*`` (1: the value landscape has
the right shape, whatever its offset), the mean of ``V - V*``, and the share of states
where the greedy heading is optimal (its ``Q*`` within 0.5 of ``V*``; a policy that picks
any clear heading at random scores about a third). These say whether a greedy policy that
fails is let down by the shape of its values or by their detail. Run from the repo root:

    .venv/bin/python bench/bench_nav_values.py --world s1 --methods rvmtd gptd --episodes 40
"""

from __future__ import annotations

import argparse

import numpy as np
from bench_nav import train_headless
from bench_nav_ceiling import optimal_q, sample_states, step_field
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.nav_env import NavigationEnv


def value_report(learner, P, qstar, clear):
    """Correlation of ``V`` with ``V*``, mean ``V - V*``, share of optimal greedy headings."""
    vstar = np.where(clear, qstar, -np.inf).max(1)
    Q = np.where(clear, learner.q_values_batch(P, explore=False), -np.inf)
    v, a = Q.max(1), Q.argmax(1)
    best = qstar[np.arange(len(P)), a] >= vstar - 0.5
    corr = float(np.corrcoef(v, vstar)[0, 1]) if np.std(v) > 0 else float('nan')
    return corr, float(np.mean(v - vstar)), float(best.mean())


def train(world, method, seed, episodes, every, P, qstar, clear, overrides):
    goals, out = [], []

    def checkpoint(ep, learner, res):
        goals.append(res.terminated)
        if ep % every == 0:
            corr, bias, best = value_report(learner, P, qstar, clear)
            out.append((ep, corr, bias, best, float(np.mean(goals[-every:])),
                        learner.relevance_vectors))

    _, _, wall = train_headless(world, method, seed, episodes,
                                overrides=None if method == 'gptd' else overrides,
                                on_episode=checkpoint)
    return out, wall


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--world', default='s1')
    ap.add_argument('--methods', nargs='+', default=['rvmtd', 'gptd'])
    ap.add_argument('--episodes', type=int, default=40)
    ap.add_argument('--every', type=int, default=10)
    ap.add_argument('--seeds', type=int, default=1)
    ap.add_argument('--states', type=int, default=1500)
    ap.add_argument('--refit-every', type=int, default=None,
                    help='rvmtd: refit period in steps (preset: 1; 0: at episode ends)')
    ap.add_argument('--lam', type=float, default=None, help='rvmtd: lambda (default 0.9)')
    ap.add_argument('--targets', choices=('lambda', 'joint'), default=None,
                    help='rvmtd: the targets (preset: joint)')
    args = ap.parse_args(argv)
    probe = NavigationEnv(args.world, action_mask=False)
    field, free = step_field(probe)
    P = sample_states(probe, field, free, args.states, np.random.default_rng(0),
                      oversample=40)
    _, _, q, clear = optimal_q(probe, field, P, 0.99)
    qstar, clear = q.reshape(-1, 8), clear.reshape(-1, 8)
    print(f'world {args.world}: {len(P)} states; per checkpoint, means over {args.seeds} '
          f'seed(s): corr(V, V*), mean V - V*, greedy heading optimal, training goals')
    overrides = {k: v for k, v in (('refit_every', args.refit_every), ('lam', args.lam),
                                   ('targets', args.targets)) if v is not None}
    for method in args.methods:
        runs, wall = [], 0.0
        for seed in range(args.seeds):
            rows, w = train(args.world, method, seed, args.episodes, args.every, P, qstar,
                            clear, overrides)
            runs.append(rows)
            wall += w
        for k, (ep, *_) in enumerate(runs[0]):
            m = np.nanmean([[r[k][1], r[k][2], r[k][3], r[k][4]] for r in runs], axis=0)
            rv = runs[0][k][5]
            print(f'  {method:6s} episode {ep:4d}: corr {m[0]:+.2f}, V - V* {m[1]:+6.1f}, '
                  f'optimal heading {m[2]:.0%}, goals {m[3]:.0%}'
                  + ('' if rv is None else f', relevance vectors {rv} (seed 0)'), flush=True)
        print(f'  {method}: {wall:.0f} s', flush=True)
    return 0


if __name__ == '__main__':
    limit_blas_threads()
    raise SystemExit(main())
