"""``rvmtd-experiment``: train on a benchmark task over several seeds.

``rvmtd-experiment --env mountain-car --method rvmtd --episodes 100 --seeds 10 --out DIR``
writes ``DIR/results.csv`` (one row per episode, :mod:`rvmtd_core.results`),
``DIR/summary.json`` and the plots ``DIR/steps.png`` and ``DIR/return.png`` (the paper's
Figs. 1 and 2: mean and spread over seeds, :mod:`rvmtd_core.plots`). Running another
method into the same folder adds its rows and overlays it. Tasks come from
:mod:`rvmtd_core.presets`; ``rvmtd_ros.experiment`` adds the robot worlds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from rvmtd_core.control import EpsilonSchedule, run_episode
from rvmtd_core.gptd import GPTDConfig
from rvmtd_core.kernels import GaussianKernel
from rvmtd_core.persistence import atomic_write_bytes
from rvmtd_core.plots import plot_results
from rvmtd_core.presets import (
    METHODS,
    PRESETS,
    default_epsilon,
    get_preset,
    make_learner,
    preset_learner_opts,
)
from rvmtd_core.results import merge_rows, read_results, summarise, write_results
from rvmtd_core.rvmtd import RVMTDConfig
from rvmtd_core.threads import limit_blas_threads


def default_schedule(method):
    """The exploration ``rvmtd-experiment`` gives ``method`` without ``--epsilon*`` flags:
    :class:`~rvmtd_core.control.EpsilonSchedule`'s decay and floor from the method's
    initial rate (:func:`~rvmtd_core.presets.default_epsilon`)."""
    return EpsilonSchedule(default_epsilon(method))


def outcome_of(result):
    return 'goal' if result.terminated else ('timeout' if result.truncated else 'stopped')


def _env_guard(env, method):
    make = getattr(env, method, None)
    return make() if callable(make) else None


def training_guard(env):
    """The loop guard ``env`` has training episodes act through (its
    ``training_loop_guard()``, when it has one), or ``None``."""
    return _env_guard(env, 'training_loop_guard')


def greedy_guard(env):
    """The loop guard ``env``'s training episodes act through while the learner asks for
    one (its ``greedy_loop_guard()``, when it has one), or ``None``."""
    return _env_guard(env, 'greedy_loop_guard')


def run_seed(preset, env_name, method, seed, episodes, *, gamma=None, nu=None,
             state_variances=None, schedule=None, eval_every=0, learner_opts=None,
             progress=None, on_episode=None):
    """Train one seed; return ``(rows, learner)``, one result row per episode.

    Every setting left ``None`` takes the task's (``nu``, ``state_variances``, the learner
    options of :func:`~rvmtd_core.presets.preset_learner_opts`) or the learner's and the
    exploration's defaults (``gamma``; ``schedule``: :func:`default_schedule`), as
    ``rvmtd-experiment`` does when no flag is given.

    :param on_episode: optional ``on_episode(episode, learner, result)``, called after each
        episode (numbered from 1) with its :class:`~rvmtd_core.control.EpisodeResult`.

    An environment with a ``training_loop_guard()`` method (the navigation environment)
    has each training episode act through the :class:`~rvmtd_core.control.LoopGuard` it
    returns (``None``: none).
    """
    nu = preset.nu if nu is None else nu
    state_variances = preset.state_variances if state_variances is None else state_variances
    schedule = default_schedule(method) if schedule is None else schedule
    learner_opts = (preset_learner_opts(preset, method) if learner_opts is None
                    else learner_opts)
    env = preset.make_env()
    eval_env = preset.make_env()
    kernel = preset.kernel(env, state_variances)
    learner = make_learner(method, kernel, nu, gamma, **learner_opts)
    rng = np.random.default_rng(seed)
    rows = []
    for ep in range(episodes):
        eps = schedule(ep)
        res = run_episode(env, learner, rng, eps, learn=True, seed=seed * 100003 + ep,
                          loop_guard=training_guard(env), greedy_guard=greedy_guard(env))
        row = {
            'method': method, 'env': env_name, 'seed': seed, 'episode': ep + 1,
            'steps': res.steps, 'return': round(res.ret, 6),
            'dictionary_size': learner.dictionary_size,
            'relevance_vectors': '' if learner.relevance_vectors is None
            else learner.relevance_vectors,
            'wall_s': round(res.wall_s, 6), 'epsilon': round(eps, 6),
            'outcome': outcome_of(res), 'greedy_steps': '', 'greedy_return': '',
        }
        if eval_every and (ep + 1) % eval_every == 0:
            g = run_episode(eval_env, learner, np.random.default_rng(seed), 0.0, learn=False,
                            seed=seed)
            row['greedy_steps'], row['greedy_return'] = g.steps, round(g.ret, 6)
        rows.append(row)
        if on_episode is not None:
            on_episode(ep + 1, learner, res)
        if progress is not None:
            progress.update(1)
            progress.set_postfix(seed=seed, steps=res.steps, dict=learner.dictionary_size)
    return rows, learner


def add_figures(entry, figures):
    """Put the per-seed ``figures`` (``{seed: {name: value}}``) into a summary ``entry``:
    under each seed of ``per_seed`` and, as the mean over seeds, at the top."""
    for p in entry.get('per_seed', []):
        p.update(figures.get(p['seed'], {}))
    names = sorted({k for f in figures.values() for k in f})
    for name in names:
        vals = [f[name] for f in figures.values() if f.get(name) is not None]
        entry[name] = float(np.mean(vals)) if vals else None


def build_parser():
    p = argparse.ArgumentParser(
        prog='rvmtd-experiment',
        description='Train RVMTD or GPTD on a benchmark task over several seeds and write '
                    'results.csv, summary.json and plots.')
    p.add_argument('--env', default='mountain-car',
                   help="'mountain-car', 'cart-pole', a registered task ('nav-s1', 'nav-s2' "
                        "with rvmtd_ros) or gym:<Gymnasium id> (default %(default)s)")
    p.add_argument('--method', default='rvmtd', choices=METHODS)
    p.add_argument('--episodes', type=int, default=100)
    p.add_argument('--seeds', type=int, default=5, help='number of seeds, 0..K-1')
    p.add_argument('--seed-offset', type=int, default=0, help='first seed')
    p.add_argument('--out', default='runs/experiment', help='output folder')
    p.add_argument('--state-var', type=float, nargs='+', default=None,
                   help="Gaussian state-kernel variances (default: the paper's for the task)")
    p.add_argument('--nu', type=float, default=None, help='ALD threshold (default: paper)')
    p.add_argument('--gamma', type=float, default=RVMTDConfig.gamma)
    p.add_argument('--epsilon', type=float, default=None,
                   help='initial exploration rate (default 0 for rvmtd, whose optimism '
                        'explores, and 0.1 for the others)')
    p.add_argument('--epsilon-decay', type=float, default=EpsilonSchedule.decay)
    p.add_argument('--epsilon-min', type=float, default=EpsilonSchedule.minimum)
    p.add_argument('--lam', type=float, default=RVMTDConfig.lam,
                   help='rvmtd: lambda of the targets')
    p.add_argument('--forget', type=float, default=None,
                   help='rvmtd: weight kept per step by older observations (default '
                        f"{RVMTDConfig.forget}, or the task's)")
    p.add_argument('--refit-every', type=int, default=None,
                   help=f'rvmtd: steps between refits (default {RVMTDConfig.refit_every}, '
                        "or the task's)")
    p.add_argument('--targets', choices=('lambda', 'joint'), default=None,
                   help="rvmtd: 'lambda' (bootstrapped lambda-returns) or 'joint' (partial "
                        "returns to the episode's last pair, fitted jointly); default the "
                        "task's (joint for the robot tasks, lambda otherwise)")
    p.add_argument('--sigma', type=float, default=GPTDConfig.sigma, help='gptd: noise std')
    p.add_argument('--optimistic-value', type=float, default=None,
                   help='rvmtd: value of pairs the dictionary cannot represent, an upper '
                        'bound on the return (default: 0 for mountain car, none otherwise)')
    p.add_argument('--eval-every', type=int, default=1,
                   help='greedy evaluation every N episodes (0: never)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--no-plots', action='store_true')
    return p


def _check_args(args):
    for name in ('episodes', 'seeds'):
        if getattr(args, name) < 1:
            raise ValueError(f'--{name} must be >= 1, got {getattr(args, name)}')
    if args.eval_every < 0:
        raise ValueError(f'--eval-every must be >= 0, got {args.eval_every}')


def run_experiment(args, presets=PRESETS):
    """Run the experiment an argparse namespace describes; return ``(rows, summary)``.

    :param presets: the tasks ``--env`` may name (besides ``gym:<id>``)."""
    _check_args(args)
    preset = get_preset(args.env, presets)
    state_var = tuple(args.state_var) if args.state_var else preset.state_variances
    GaussianKernel(state_var)  # validates
    nu = preset.nu if args.nu is None else args.nu
    eps0 = args.epsilon if args.epsilon is not None else default_epsilon(args.method)
    schedule = EpsilonSchedule(eps0, args.epsilon_decay, args.epsilon_min)
    optimistic = (preset.optimistic_value if args.optimistic_value is None
                  else args.optimistic_value)
    task_opts = preset_learner_opts(preset, args.method)
    # the task's own options (the navigation preset's exploration, say), the flags over them
    opts = dict(task_opts, optimistic_value=optimistic, lam=args.lam,
                forget=task_opts['forget'] if args.forget is None else args.forget,
                sigma=args.sigma,
                refit_every=task_opts['refit_every'] if args.refit_every is None
                else args.refit_every,
                targets=task_opts['targets'] if args.targets is None else args.targets)
    os.makedirs(args.out, exist_ok=True)
    results_path = os.path.join(args.out, 'results.csv')
    old = read_results(results_path)
    progress = None
    if not args.no_progress:
        from tqdm import tqdm
        progress = tqdm(total=args.episodes * args.seeds, desc=f'{args.method} {args.env}',
                        unit='ep', file=sys.stderr)
    new = []
    figures = {}
    t0 = time.perf_counter()
    try:
        for seed in range(args.seed_offset, args.seed_offset + args.seeds):
            rows, learner = run_seed(preset, args.env, args.method, seed, args.episodes,
                                     gamma=args.gamma, nu=nu, state_variances=state_var,
                                     schedule=schedule, eval_every=args.eval_every,
                                     learner_opts=opts, progress=progress)
            new.extend(rows)
            if preset.evaluate is not None:
                figures[seed] = preset.evaluate(learner)
            # Keep what is done: a crash or Ctrl-C later loses at most the seed in progress.
            write_results(results_path, merge_rows(old, new))
    finally:
        if progress is not None:
            progress.close()
    rows = merge_rows(old, new)
    summary = summarise(rows, lambda env: get_preset(env, presets))
    if figures:
        add_figures(summary[f'{args.env}/{args.method}'], figures)
    summary['_last_run'] = {'env': args.env, 'method': args.method, 'seeds': args.seeds,
                            'episodes': args.episodes, 'wall_s': time.perf_counter() - t0,
                            'nu': nu, 'state_variances': list(state_var), 'epsilon': eps0}
    atomic_write_bytes(os.path.join(args.out, 'summary.json'),
                       lambda f: f.write(json.dumps(summary, indent=2).encode()))
    if not args.no_plots:
        summary['_plots'] = plot_results(rows, args.out)
    return rows, summary


def main(argv=None, presets=PRESETS):
    """The ``rvmtd-experiment`` command over the tasks ``presets``."""
    args = build_parser().parse_args(argv)
    limit_blas_threads()
    try:
        _, summary = run_experiment(args, presets)
    except (ValueError, FileNotFoundError) as exc:
        print(f'rvmtd-experiment: error: {exc}', file=sys.stderr)
        return 2
    key = f'{args.env}/{args.method}'
    s = summary[key]
    print(f'{key}: {s["seeds"]} seeds, mean steps over the last 10 episodes '
          f'{s["mean_steps_last10"]:.1f}, dictionary {s["dictionary_size"]:.0f}, '
          f'relevance vectors {s["relevance_vectors"]}, '
          f'{s["wall_s_per_episode"] * 1000:.0f} ms per episode')
    print(f'results: {os.path.join(args.out, "results.csv")}')
    print(f'summary: {os.path.join(args.out, "summary.json")}')
    for p in summary.get('_plots', []):
        print(f'plot:    {p}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
