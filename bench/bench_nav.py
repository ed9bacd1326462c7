"""Navigation learning curves on S1, S2 and the generated worlds, RVMTD against GPTD,
headless and over ROS.

For every (world, method, seed) it trains for ``--episodes`` episodes with the task's preset
(``rvmtd-experiment --env nav-<world>``'s settings), then rolls the greedy policy out from
``--starts`` fixed starts and compares its steps with the fewest compass steps of the task's
own step model (:mod:`rvmtd_ros.optimum`), the disc-lattice count of ``sim_bridge.planning``
beside it as a lower bound. It prints, per world and method: the mean return of the last
100 episodes (the paper's Fig. 4 figure), goals reached in training, the greedy policy's
reach, its mean steps / optimal over the starts reached (and / the lattice count), the
share of starts reached within 10% of the optimal steps, and episodes per second. With
``--ros`` each seed also trains over ROS in lockstep (``rvmtd-train``: simulator, learner
and recorder processes) and its saved model is evaluated the same way. Every row goes to
``DIR/<world>_<method>_<mode>/results.csv`` so that ``rvmtd-plot fig4`` can draw the curves.

    .venv/bin/python bench/bench_nav.py --worlds s1 s2 --seeds 5 --episodes 300 --jobs 2
    .venv/bin/python bench/bench_nav.py --worlds s1 --seeds 1 --episodes 20 --ros
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from rvmtd_core import experiment as core
from rvmtd_core import presets, results
from rvmtd_core.control import run_episode
from rvmtd_core.persistence import load_model, save_model
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros import experiment as nav
from rvmtd_ros.evaluate import evaluate_greedy
from rvmtd_ros.nav_env import NavigationEnv
from sim_bridge.worlds import maps_dir
from tabular_q import TabularQ

#: The worlds every learning figure is measured on: the paper's two and three generated
#: ones nobody tuned for (``maps/generated``).
ALL_WORLDS = ('s1', 's2', 'gen1', 'gen2', 'gen3')


def world_path(world):
    """``'s1'`` and ``'s2'`` as they are, ``'genN'`` the installed generated world's task
    file, anything else a task file path."""
    if world in ('s1', 's2'):
        return world
    generated = os.path.join(maps_dir(), 'generated', f'{world}_task.yaml')
    return generated if os.path.exists(generated) else world


def env_name_of(world):
    """``rvmtd-experiment --env`` name of ``world`` (see :func:`world_path`)."""
    w = world_path(world)
    return f'nav-{w}' if w in ('s1', 's2') else f'nav:{w}'


#: The tabular baseline's method name (:mod:`tabular_q`).
TABULAR = 'tabular-q'


def _train_tabular(preset, env_name, seed, episodes, schedule=None):
    """Q-learning with replay on 0.25 m cells, with GPTD's exploration schedule, on the
    same episodes (seeds and starts) as the learners of :func:`train_headless`."""
    env = preset.make_env()
    learner = TabularQ(env.action_space.n)
    schedule = schedule or core.default_schedule('gptd')
    rng = np.random.default_rng(seed)
    rows = []
    for ep in range(episodes):
        res = run_episode(env, learner, rng, schedule(ep), learn=True,
                          seed=seed * 100003 + ep, loop_guard=core.training_guard(env))
        rows.append({'method': TABULAR, 'env': env_name, 'seed': seed, 'episode': ep + 1,
                     'steps': res.steps, 'return': round(res.ret, 6),
                     'dictionary_size': learner.dictionary_size, 'relevance_vectors': '',
                     'wall_s': round(res.wall_s, 6), 'epsilon': round(schedule(ep), 6),
                     'outcome': core.outcome_of(res), 'greedy_steps': '',
                     'greedy_return': ''})
    return rows, learner


def parse_set(items):
    """Learner options from ``--set NAME=VALUE ...``, each VALUE as JSON or a plain string."""
    options = {}
    for item in items:
        name, _, value = item.partition('=')
        try:
            options[name] = json.loads(value)
        except json.JSONDecodeError:
            options[name] = value
    return options


def train_headless(world, method, seed, episodes, overrides=None, on_episode=None,
                   schedule=None, kernel=None, env_options=None):
    """Train one seed headless with ``rvmtd-experiment --env nav-<world>``'s settings
    (``overrides``: learner options to change; ``schedule``: exploration, default the
    method's; ``kernel``: :func:`~rvmtd_ros.experiment.nav_preset`'s action kernel
    settings; ``env_options``: navigation options of the training environment, e.g.
    ``{'train_loop_guard': True}``); return ``(rows, learner, wall seconds)``."""
    env_name = env_name_of(world)
    preset = nav.get_preset(env_name)
    if env_options:
        preset = dataclasses.replace(preset, make_env=functools.partial(
            NavigationEnv, world_path(world), **env_options))
    if kernel:
        preset = dataclasses.replace(preset, **_kernel_fields(kernel))
    t0 = time.perf_counter()
    if method == TABULAR:
        rows, learner = _train_tabular(preset, env_name, seed, episodes, schedule)
        return rows, learner, time.perf_counter() - t0
    rows, learner = core.run_seed(
        preset, env_name, method, seed, episodes, schedule=schedule,
        learner_opts={**presets.preset_learner_opts(preset), **(overrides or {})},
        on_episode=on_episode)
    return rows, learner, time.perf_counter() - t0


def _kernel_fields(kernel):
    """The :class:`~rvmtd_core.presets.TaskPreset` fields of the kernel settings
    ``kernel`` (``action_similarities``, ``action_shift``, ``state_variance``,
    ``shift_weight``)."""
    headings, shifts = nav.nav_kernel_parts(kernel.get('action_similarities'),
                                            kernel.get('action_shift'))
    out = {'action_kernel': lambda env: headings,
           'action_shifts': None if shifts is None else (lambda env: shifts)}
    if kernel.get('state_variance') is not None:
        out['state_variances'] = (float(kernel['state_variance']),) * 2
    if kernel.get('shift_weight') is not None:
        out['shift_weight'] = float(kernel['shift_weight'])
    return out


def save_trained(save_dir, world, method, seed, learner):
    """Save a trained learner as ``save_dir/<world>_<method>_s<seed>.npz`` (the names
    ``bench_redeploy.py`` reads)."""
    os.makedirs(save_dir, exist_ok=True)
    name = f'{os.path.splitext(os.path.basename(world))[0]}_{method}_s{seed}.npz'
    save_model(os.path.join(save_dir, name), learner)


def _headless(world, method, seed, episodes, starts, save_dir=None):
    rows, learner, wall = train_headless(world, method, seed, episodes)
    if save_dir and method != TABULAR:
        save_trained(save_dir, world, method, seed, learner)
    ev = evaluate_greedy(learner, world_path(world), starts)
    return rows, wall, ev


def _ros(world, method, seed, episodes, starts, out):
    d = os.path.join(out, f'{world}_{method}_ros', f'seed{seed}')
    bindir = os.path.dirname(sys.executable)
    t0 = time.perf_counter()
    subprocess.run([os.path.join(bindir, 'rvmtd-train'), '--world', world_path(world), '--method',
                    method, '--episodes', str(episodes), '--seed', str(seed), '--out', d],
                   check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    rows = results.read_results(os.path.join(d, 'results.csv'))
    learner, _ = load_model(os.path.join(d, 'model.npz'))
    return rows, wall, evaluate_greedy(learner, world_path(world), starts)


def _spread(values):
    """``(mean, median, min, max)`` of the finite ``values`` (NaNs when none is)."""
    v = np.asarray([x for x in values if not np.isnan(x)], dtype=float)
    if not v.size:
        return (float('nan'),) * 4
    return float(v.mean()), float(np.median(v)), float(v.min()), float(v.max())


def _fmt(spread, pattern):
    """``mean (median; min .. max)`` of a :func:`_spread`, each by ``pattern``."""
    mean, median, lo, hi = spread
    if np.isnan(mean):
        return '-'
    return (f'{format(mean, pattern)} ({format(median, pattern)}; {format(lo, pattern)} .. '
            f'{format(hi, pattern)})')


def _report(label, runs):
    """Print ``label``'s figures over the seeds of ``runs``, each as mean (median; range),
    and return them with the per-seed values."""
    rows = [r for rs, _, _ in runs for r in rs]
    per_seed = []
    for rs, wall, ev in runs:  # one seed each
        f = ev.figures()
        per_seed.append({'seed': int(rs[0]['seed']),
                         'last100_return': float(np.mean([float(r['return'])
                                                          for r in rs[-100:]])),
                         'goal_rate': float(np.mean([r['outcome'] == 'goal' for r in rs])),
                         **{k: f[k] for k in ('greedy_reach', 'greedy_steps_over_optimal',
                                              'greedy_within_10pct',
                                              'greedy_steps_over_lattice')},
                         'steps_per_s': sum(int(r['steps']) for r in rs) / wall})
    spread = {k: _spread([p[k] for p in per_seed]) for k in per_seed[0] if k != 'seed'}
    eps_per_s = sum(len(rs) for rs, _, _ in runs) / sum(w for _, w, _ in runs)
    steps_per_s = sum(int(r['steps']) for r in rows) / sum(w for _, w, _ in runs)
    print(f'{label}, mean (median; range) over {len(per_seed)} seeds: last-100 return '
          f'{_fmt(spread["last100_return"], ".1f")}; goals in training '
          f'{_fmt(spread["goal_rate"], ".0%")}; greedy reach '
          f'{_fmt(spread["greedy_reach"], ".0%")}; steps/optimal '
          f'{_fmt(spread["greedy_steps_over_optimal"], ".3f")} (/lattice count '
          f'{_fmt(spread["greedy_steps_over_lattice"], ".3f")}); within 10% of optimal '
          f'{_fmt(spread["greedy_within_10pct"], ".0%")}; {eps_per_s:.2f} episodes/s, '
          f'{steps_per_s:.1f} compass steps/s', flush=True)
    return {**{k: v[0] for k, v in spread.items()},
            **{f'{k}_median': v[1] for k, v in spread.items()},
            **{f'{k}_range': [v[2], v[3]] for k, v in spread.items()},
            'episodes_per_s': eps_per_s, 'steps_per_s': steps_per_s, 'per_seed': per_seed}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--worlds', nargs='+', default=list(ALL_WORLDS),
                    help='s1, s2, gen1..gen3 or task files')
    ap.add_argument('--methods', nargs='+', default=['rvmtd', 'rvmtd-paper', 'gptd', TABULAR])
    ap.add_argument('--seeds', type=int, default=5)
    ap.add_argument('--episodes', type=int, default=300)
    ap.add_argument('--starts', type=int, default=30)
    ap.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    ap.add_argument('--ros', action='store_true', help='also train over ROS in lockstep')
    ap.add_argument('--ros-seeds', type=int, default=None, help='seeds over ROS (default all)')
    ap.add_argument('--out', default=None)
    ap.add_argument('--save-models', default=None, metavar='DIR',
                    help="save each seed's trained learner (not the tabular baseline's) "
                         'as DIR/<world>_<method>_s<seed>.npz')
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix='bench_nav_')
    os.makedirs(out, exist_ok=True)
    summary = {}
    cells = [(world, method) for world in a.worlds for method in a.methods]
    # one pool over every run, so that no core idles between a world's seeds; the figures
    # are printed (and the summary written) per world and method, in order, as they finish
    with ProcessPoolExecutor(a.jobs) as pool:
        futures = {cell: [pool.submit(_headless, *cell, s, a.episodes, a.starts,
                                      a.save_models) for s in range(a.seeds)]
                   for cell in cells}
        for world, method in cells:
            runs = [f.result() for f in futures[(world, method)]]
            d = os.path.join(out, f'{world}_{method}_headless')
            os.makedirs(d, exist_ok=True)
            results.write_results(os.path.join(d, 'results.csv'), [r for rs, _, _ in runs
                                                                 for r in rs])
            summary[f'{world}/{method}/headless'] = _report(f'{world} {method} headless', runs)
            _write_summary(out, summary)
    if a.ros:
        for world, method in cells:
            n = a.seeds if a.ros_seeds is None else a.ros_seeds
            runs = [_ros(world, method, s, a.episodes, a.starts, out) for s in range(n)]
            summary[f'{world}/{method}/ros'] = _report(f'{world} {method} ROS', runs)
            _write_summary(out, summary)
    print(f'files in {out}')


def _write_summary(out, summary):
    with open(os.path.join(out, 'summary.json'), 'w') as f:
        json.dump(summary, f, indent=1)


if __name__ == '__main__':
    limit_blas_threads()
    main()
