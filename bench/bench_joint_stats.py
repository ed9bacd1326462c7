"""The joint targets' episode statistics, kept as running sums against rebuilt at every
refit: compass steps per second headless, the learner's time per step and the statistics'
share of it, and how far the two agree.

Both paths run in one process, on the same seeds, headless (``rvmtd-experiment --env
nav-<world>``'s settings: ``targets='joint'``, ``refit_every=1``): ``JointTargets.incremental``
off (the rows rebuilt, ``O(T M^2)`` a step) and on (the running sums, ``O(M^2)``).

1. Training: per seed and path, compass steps per CPU second of this process (the machine
   may be shared; per wall second too); per seed, the episodes both runs agree on (steps
   and return) and the largest difference of their ``Q`` on a fixed grid of states after
   each of those episodes, relative to the largest ``|Q|``.
2. The learner alone: the transitions of the running-sums run replayed into a fresh
   learner per path, alternately ``--repeats`` times (the fastest counted), without the
   simulator's noise; then once per path under cProfile, for the statistics' and the RVM
   fit's milliseconds per step and share of the learner's time.

    .venv/bin/python bench/bench_joint_stats.py --world s1 --seeds 2 --episodes 10

``--commit M ...``: a commit's aging of the statistics alone, in place against the
out-of-place formula, over ``M`` entries.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numpy as np
from rvmtd_core import experiment as core
from rvmtd_core import presets
from rvmtd_core.control import EpsilonSchedule
from rvmtd_core.dictionary import ALDDictionary
from rvmtd_core.rvmtd import RVMTD, EpisodeSums, JointTargets, RowStatistics
from rvmtd_core.sparse_bayes import FastRVM
from rvmtd_core.threads import limit_blas_threads

# the statistics' functions, by cumulative time (none calls another of them) ...
STAT_FUNCS = (JointTargets.rows, RowStatistics.from_rows.__func__, RowStatistics.grow,
              EpisodeSums.push, EpisodeSums.statistics, EpisodeSums.fit_terms)
# ... and by own time (committed plus episode statistics added before the RVM fit)
STAT_OWN = (RowStatistics.fit,)
OTHER = {'RVM fit': FastRVM.fit_gram, 'ALD': ALDDictionary.observe}


def _key(func):
    code = func.__code__
    return code.co_filename, code.co_firstlineno, code.co_name


def _parts(prof):
    """Seconds per statistics function (cumulative or own time, as above), and the RVM
    fit's and ALD test's cumulative seconds."""
    stats = pstats.Stats(prof).stats
    parts = {f.__qualname__: stats[_key(f)][3] for f in STAT_FUNCS if _key(f) in stats}
    parts.update({f.__qualname__ + ' (own)': stats[_key(f)][2] for f in STAT_OWN
                  if _key(f) in stats})
    other = {k: stats[_key(f)][3] if _key(f) in stats else 0.0 for k, f in OTHER.items()}
    return parts, other


class Recorder:
    """Records the calls of every RVMTD's episode methods while active."""

    def __init__(self):
        self.events = []
        self._orig = {}

    def __enter__(self):
        for name in ('begin_episode', 'update', 'end_episode'):
            orig = self._orig[name] = getattr(RVMTD, name)

            def wrapper(learner, *args, _orig=orig, _name=name, **kw):
                self.events.append((_name, [np.array(x, copy=True) if isinstance(x, np.ndarray)
                                            else x for x in args], kw))
                return _orig(learner, *args, **kw)
            setattr(RVMTD, name, wrapper)
        return self

    def __exit__(self, *exc):
        for name, orig in self._orig.items():
            setattr(RVMTD, name, orig)


def train(world, seed, episodes, incremental, recorder=None):
    """Train one seed with the chosen path; return (steps, wall and CPU seconds,
    per-episode (steps, return), per-episode Q on the grid, the learner)."""
    from rvmtd_ros import experiment as nav

    env_name = f'nav-{world}'
    preset = nav.get_preset(env_name)
    env = preset.make_env()
    low, high = env.observation_space.low, env.observation_space.high
    low = np.where(np.isfinite(low), low, -1.0)
    high = np.where(np.isfinite(high), high, 1.0)
    grid = low + (high - low) * np.random.default_rng(12345).random((64, low.size))
    qs = []

    def on_episode(_, learner, res):
        qs.append(learner.q_values_batch(grid, explore=False))

    JointTargets.incremental = incremental
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        if recorder is not None:
            recorder.__enter__()
        rows, learner = core.run_seed(
            preset, env_name, 'rvmtd', seed, episodes, gamma=0.99, nu=preset.nu,
            state_variances=preset.state_variances,
            schedule=EpsilonSchedule(presets.default_epsilon('rvmtd'), 0.9, 0.0),
            eval_every=0, learner_opts=presets.preset_learner_opts(preset),
            on_episode=on_episode)
    finally:
        if recorder is not None:
            recorder.__exit__()
        JointTargets.incremental = True
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = sum(int(r['steps']) for r in rows)
    outcomes = [(int(r['steps']), float(r['return'])) for r in rows]
    return steps, wall, cpu, outcomes, qs, learner


def replay(events, template, incremental, profile=False):
    """Feed recorded episode calls to a fresh learner configured as ``template``; return
    its CPU seconds and, when ``profile``, the profile's parts."""
    learner = RVMTD(template.kernel, template.config)
    learner.strategy.incremental = incremental
    prof = cProfile.Profile(time.process_time) if profile else None
    c0 = time.process_time()
    if prof:
        prof.enable()
    for name, args, kw in events:
        getattr(learner, name)(*args, **kw)
    if prof:
        prof.disable()
    cpu = time.process_time() - c0
    return cpu, _parts(prof) if prof else None


def synthetic(sizes, T=100, gamma=0.99):
    """Per-step seconds of the statistics alone over a dictionary of ``M`` entries (random
    ALD coefficients and Gram matrix, no growth): the rows rebuilt at the ``T``-th step of
    an episode and the fit terms formed (half that on average over the episode), against a
    push into the running sums and their fit terms (the same at every step; averaged)."""
    from rvmtd_core.rvmtd import RowEpisode

    rng = np.random.default_rng(0)
    out = []
    for M in sizes:
        X = rng.normal(size=(M, M))
        K = X @ X.T / M + np.eye(M)
        base = RowStatistics.from_rows(rng.normal(size=(10, M)), rng.normal(size=10), K)
        strategy = JointTargets(gamma, 0.999, 1)
        ep = RowEpisode()
        sums = EpisodeSums(gamma)
        t_sums = 0.0
        for _ in range(T):
            c = rng.normal(size=M)
            ep.coefs.append(c)
            ep.rewards.append(-1.0)
            t0 = time.process_time()
            sums.push(c, -1.0, K)
            sums.fit_terms(False, base)
            t_sums += (time.process_time() - t0) / T
        reps = 3
        t0 = time.process_time()
        for _ in range(reps):
            rows = RowStatistics.from_rows(*strategy.rows(ep, M), K)
            base.G + rows.G, base.b + rows.b
        t_rows = (time.process_time() - t0) / reps
        out.append((M, t_rows, t_sums))
    return out


def commit_cost(sizes, seconds=0.5):
    """Seconds per ``RowStatistics.scaled_add`` over ``M`` entries, in place (today's)
    against the out-of-place formula it replaced (new arrays for ``C``, ``G`` and the
    vectors), at the weights a commit uses: 1 (the rows added) and 0 (a share that only
    ages)."""

    def out_of_place(stats, scale, other, weight):
        for name in ('C', 'd', 'G', 'b', 'e'):
            setattr(stats, name, scale * getattr(stats, name) + weight * getattr(other, name))

    rng = np.random.default_rng(0)
    out = []
    for M in sizes:
        K = np.eye(M)
        stats, rows = (RowStatistics.from_rows(rng.normal(size=(20, M)), rng.normal(size=20), K)
                       for _ in range(2))
        times = {}
        adds = (('out of place', lambda w, s=stats, r=rows: out_of_place(s, 0.999, r, w)),
                ('in place', lambda w, s=stats, r=rows: s.scaled_add(0.999, r, w)))
        for name, add in adds:
            for weight in (1.0, 0.0):
                n, t0 = 0, time.perf_counter()
                while time.perf_counter() - t0 < seconds:
                    add(weight)
                    n += 1
                times[name, weight] = (time.perf_counter() - t0) / n
        out.append((M, times))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--world', default='s1')
    ap.add_argument('--seeds', type=int, default=2, help='how many seeds')
    ap.add_argument('--first-seed', type=int, default=1)
    ap.add_argument('--episodes', type=int, default=10)
    ap.add_argument('--repeats', type=int, default=2,
                    help='replays per path and seed; 0: no replays')
    ap.add_argument('--synthetic', type=int, nargs='*', default=None, metavar='M',
                    help='only the statistics alone at step 100 of an episode over M entries '
                         '(e.g. 250 1000 2000)')
    ap.add_argument('--commit', type=int, nargs='*', default=None, metavar='M',
                    help="only a commit's aging of the statistics over M entries, in place "
                         "against out of place (e.g. 300 600 1000)")
    a = ap.parse_args()
    if a.commit is not None:
        for M, t in commit_cost(a.commit or (300, 600, 1000)):
            print(f'M = {M}: ' + ', '.join(
                f'weight {w:g}: out of place {1000 * t["out of place", w]:.3f} ms, in place '
                f'{1000 * t["in place", w]:.3f} ms, ratio '
                f'{t["out of place", w] / t["in place", w]:.1f}' for w in (1.0, 0.0)),
                flush=True)
        return
    if a.synthetic is not None:
        for M, t_rows, t_sums in synthetic(a.synthetic or (250, 1000, 2000)):
            print(f'M = {M}, step 100: rebuilt rows {1000 * t_rows:.2f} ms, running sums '
                  f'{1000 * t_sums:.2f} ms, ratio {t_rows / t_sums:.1f}', flush=True)
        return
    from rvmtd_ros import experiment as nav

    preset_opts = presets.preset_learner_opts(nav.get_preset(f'nav-{a.world}'))
    if preset_opts.get('targets') != 'joint':
        raise SystemExit(f'nav-{a.world} does not use the joint targets: {preset_opts}')
    names = {False: 'rebuilt rows', True: 'running sums'}
    total = {False: [0, 0.0, 0.0], True: [0, 0.0, 0.0]}
    learner_cpu = {False: 0.0, True: 0.0}
    learner_steps = 0
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        res = {}
        recorder = Recorder()
        for incremental in (False, True):
            steps, wall, cpu, outcomes, qs, learner = train(
                a.world, seed, a.episodes, incremental, recorder if incremental else None)
            res[incremental] = outcomes, qs
            for i, v in enumerate((steps, wall, cpu)):
                total[incremental][i] += v
            print(f'seed {seed} train {names[incremental]}: {steps} compass steps, '
                  f'{steps / cpu:.2f} per CPU s ({steps / wall:.2f} per wall s)', flush=True)
        (o_old, q_old), (o_new, q_new) = res[False], res[True]
        agree = 0
        while agree < len(o_old) and o_old[agree] == o_new[agree]:
            agree += 1
        dq = max((np.abs(qn - qo).max() / max(1.0, np.abs(qo).max())
                  for qn, qo in zip(q_new[:agree], q_old[:agree])), default=float('nan'))
        print(f'seed {seed}: the paths agree on {agree} of {len(o_old)} episodes (steps and '
              f'return); over those, max |dQ| / max |Q| = {dq:.2e}', flush=True)

        if not a.repeats:
            continue
        events = recorder.events
        n = sum(1 for e in events if e[0] == 'update')
        learner_steps += n
        best = {False: np.inf, True: np.inf}
        for _ in range(a.repeats):
            for incremental in (False, True):
                best[incremental] = min(best[incremental],
                                        replay(events, learner, incremental)[0])
        for incremental in (False, True):
            learner_cpu[incremental] += best[incremental]
            cpu, (parts, other) = replay(events, learner, incremental, profile=True)
            stat = sum(parts.values())
            detail = ', '.join(f'{k} {1000 * v / n:.2f}' for k, v in parts.items())
            print(f'seed {seed} learner {names[incremental]}: {1000 * best[incremental] / n:.2f}'
                  f' ms/step (fastest of {a.repeats}); under cProfile {1000 * cpu / n:.2f} '
                  f'ms/step: statistics {1000 * stat / n:.2f} ({stat / cpu:.1%}: {detail}), RVM '
                  f'fit {1000 * other["RVM fit"] / n:.2f} ({other["RVM fit"] / cpu:.1%}), ALD '
                  f'{1000 * other["ALD"] / n:.2f}', flush=True)
    (s0, w0, c0), (s1, w1, c1) = total[False], total[True]
    print(f'all seeds, training, compass steps per CPU s: rebuilt {s0 / c0:.2f}, running sums '
          f'{s1 / c1:.2f}, ratio {(s1 / c1) / (s0 / c0):.3f}; per wall s: rebuilt '
          f'{s0 / w0:.2f}, running sums {s1 / w1:.2f}, ratio {(s1 / w1) / (s0 / w0):.3f}')
    if not a.repeats:
        return
    print(f'all seeds, the learner alone: rebuilt {1000 * learner_cpu[False] / learner_steps:.2f}'
          f' ms/step, running sums {1000 * learner_cpu[True] / learner_steps:.2f} ms/step, '
          f'speed ratio {learner_cpu[False] / learner_cpu[True]:.3f}')


if __name__ == '__main__':
    limit_blas_threads()
    main()
