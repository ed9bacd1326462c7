"""Experiments on the paper's tasks: presets, the episode loop over seeds, results files.

``rvmtd-experiment --env mountain-car --method rvmtd --episodes 100 --seeds 10 --out DIR``
writes ``DIR/results.csv`` (one row per episode), ``DIR/summary.json`` and the plots
``DIR/steps.png`` and ``DIR/return.png`` (the paper's Figs. 1 and 2: mean and spread over
seeds). Running another method into the same folder adds its rows and overlays it.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from rvmtd_core.config import as_dict
from rvmtd_core.control import EpsilonSchedule, run_episode
from rvmtd_core.envs import CartPoleEnv, MountainCarEnv
from rvmtd_core.gptd import GPTD, GPTDConfig
from rvmtd_core.kernels import (
    GaussianKernel,
    StateActionKernel,
    discrete_action_kernel,
    gaussian_action_kernel,
)
from rvmtd_core.persistence import atomic_write_bytes
from rvmtd_core.rvmtd import RVMTD, RVMTDConfig
from rvmtd_core.threads import limit_blas_threads

METHODS = ('rvmtd', 'rvmtd-paper', 'gptd')
RESULT_COLUMNS = ('method', 'env', 'seed', 'episode', 'steps', 'return', 'dictionary_size',
                  'relevance_vectors', 'wall_s', 'epsilon', 'outcome', 'greedy_steps',
                  'greedy_return')


@dataclass(frozen=True)
class TaskPreset:
    """A task with the paper's settings for it (Sec. 4.1).

    :param make_env: builds a fresh environment.
    :param state_variances: Gaussian state-kernel variances.
    :param action_kernel: builds the action kernel for the environment.
    :param nu: ALD threshold.
    :param optimistic_value: bound on the return, for RVMTD's optimism; ``None`` for none.
    :param solved: ``solved(greedy_steps, greedy_return)`` says whether a greedy episode is
        within the benchmark's reach of the optimum.
    :param learner_opts: learner options this task needs other than the defaults.
    """

    make_env: object
    state_variances: tuple
    action_kernel: object
    nu: float
    optimistic_value: float | None
    solved: object = field(default=None)
    note: str = ''
    learner_opts: dict = field(default_factory=dict)  # e.g. refit_every, forget


def _mountain_car_solved(steps, ret):
    return steps <= 1.1 * MountainCarEnv.OPTIMAL_STEPS[0.999]


def _cart_pole_solved(steps, ret):
    return steps >= 1000


PRESETS = {
    'mountain-car': TaskPreset(
        make_env=MountainCarEnv,
        state_variances=(5e-2, 5e-4),
        action_kernel=lambda env: discrete_action_kernel(env.action_space.n),
        nu=0.001,
        optimistic_value=0.0,
        solved=_mountain_car_solved,
        note='optimum 104 steps from (-0.5, 0) with the 0.999 velocity factor',
    ),
    'cart-pole': TaskPreset(
        make_env=CartPoleEnv,
        state_variances=(2.0, 0.5, 0.008, 0.1),
        action_kernel=lambda env: gaussian_action_kernel(env.FORCES, 1.0),
        nu=0.1,
        optimistic_value=None,
        solved=_cart_pole_solved,
        note='solved = 1000 steps balanced',
    ),
}


def register_preset(name, preset):
    """Make a task available to :func:`get_preset` and ``--env`` under ``name``."""
    PRESETS[name] = preset


def gym_preset(env_id):
    """Preset for any Gymnasium environment with a Box observation and Discrete actions.

    State variances default to ``((high - low) / 10)^2`` per bounded dimension (1 where
    unbounded); the action kernel is the discrete 1 / 0.5 / 0 kernel over action indices.
    """
    import gymnasium as gym

    probe = gym.make(env_id)
    space = probe.observation_space
    if not isinstance(space, gym.spaces.Box) or not isinstance(probe.action_space,
                                                               gym.spaces.Discrete):
        raise ValueError(f'environment {env_id!r} needs a Box observation space and Discrete '
                         f'actions, it has {space} and {probe.action_space}')
    span = np.where(np.isfinite(space.high - space.low), space.high - space.low, 10.0)
    span = np.where(span > 1e6, 10.0, span)
    probe.close()
    return TaskPreset(
        make_env=lambda: gym.make(env_id),
        state_variances=tuple(float(v) for v in (span / 10.0) ** 2),
        action_kernel=lambda env: discrete_action_kernel(env.action_space.n),
        nu=0.01,
        optimistic_value=None,
        note=f'Gymnasium {env_id}',
    )


def get_preset(env_name):
    if env_name in PRESETS:
        return PRESETS[env_name]
    if env_name.startswith('gym:'):
        return gym_preset(env_name[4:])
    raise ValueError(f'unknown env {env_name!r}: use one of {sorted(PRESETS)} or gym:<id>')


def default_epsilon(method):
    """Initial exploration rate when none is given: 0 for ``rvmtd``, whose optimism
    explores, 0.1 for the others."""
    return 0.0 if method == 'rvmtd' else 0.1


def make_learner(method, kernel, nu, gamma=None, **options):
    """Build a learner by name: ``rvmtd``, ``rvmtd-paper`` or ``gptd``.

    :param gamma: the discount factor; ``None``: the learner's default.
    :param options: fields of :class:`~rvmtd_core.rvmtd.RVMTDConfig` or
        :class:`~rvmtd_core.gptd.GPTDConfig`; those of the other learner are ignored, so one
        set serves every method. ``rvmtd-paper`` is RVMTD with ``targets='paper'``.
    """
    options = dict(options, nu=nu, **({} if gamma is None else {'gamma': gamma}))
    rvmtd_names, gptd_names = set(as_dict(RVMTDConfig())), set(as_dict(GPTDConfig()))
    unknown = sorted(set(options) - rvmtd_names - gptd_names)
    if unknown:
        raise ValueError(f'unknown learner options {", ".join(unknown)}')
    if method == 'gptd':
        return GPTD(kernel, **{k: v for k, v in options.items() if k in gptd_names})
    if method not in METHODS:
        raise ValueError(f'method must be one of {METHODS}, got {method!r}')
    options = {k: v for k, v in options.items() if k in rvmtd_names}
    if method == 'rvmtd-paper':
        options['targets'] = 'paper'
    elif options.get('targets') == 'paper':
        raise ValueError("method 'rvmtd' has targets 'lambda' or 'joint'; 'paper' is the "
                         "method 'rvmtd-paper'")
    return RVMTD(kernel, **options)


def outcome_of(result):
    return 'goal' if result.terminated else ('timeout' if result.truncated else 'stopped')


def preset_learner_opts(preset):
    """The learner options ``rvmtd-experiment`` gives ``preset``'s task when none is given
    on the command line: its optimistic value and its options over RVMTD's defaults."""
    d = RVMTDConfig()
    return {'optimistic_value': preset.optimistic_value, 'forget': d.forget,
            'refit_every': d.refit_every, 'targets': d.targets, **preset.learner_opts}


def run_seed(preset, env_name, method, seed, episodes, *, gamma, nu, state_variances,
             schedule, eval_every, learner_opts, progress=None, on_episode=None):
    """Train one seed; return one result row per episode.

    :param on_episode: optional ``on_episode(episode, learner, result)``, called after each
        episode (numbered from 1) with its :class:`~rvmtd_core.control.EpisodeResult`.
    """
    env = preset.make_env()
    eval_env = preset.make_env()
    kernel = StateActionKernel(GaussianKernel(state_variances), preset.action_kernel(env))
    learner = make_learner(method, kernel, nu, gamma, **learner_opts)
    rng = np.random.default_rng(seed)
    rows = []
    for ep in range(episodes):
        eps = schedule(ep)
        res = run_episode(env, learner, rng, eps, learn=True, seed=seed * 100003 + ep)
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


def read_results(path):
    if not os.path.exists(path):
        return []
    with open(path, newline='') as f:
        reader = csv.DictReader(f)
        missing = set(RESULT_COLUMNS[:9]) - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f'{path}: not a results file, missing columns {sorted(missing)}')
        return list(reader)


def write_results(path, rows):
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=RESULT_COLUMNS, extrasaction='ignore')
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, lambda f: f.write(buf.getvalue().encode()))


def merge_rows(old, new):
    """Replace the old rows of every (method, env, seed) present in ``new``."""
    keys = {(r['method'], r['env'], str(r['seed'])) for r in new}
    kept = [r for r in old if (r['method'], r['env'], str(r['seed'])) not in keys]
    return kept + new


def _first_solved(episodes_rows, solved):
    for r in episodes_rows:
        if r['greedy_steps'] not in ('', None):
            if solved(int(r['greedy_steps']), float(r['greedy_return'])):
                return int(r['episode'])
    return None


def summarise(rows, presets=None):
    """Per (env, method): final figures and episodes until the greedy policy is solved."""
    out = {}
    groups = {}
    for r in rows:
        groups.setdefault((r['env'], r['method']), {}).setdefault(str(r['seed']), []).append(r)
    for (env, method), seeds in sorted(groups.items()):
        try:
            preset = (presets or {}).get(env) or get_preset(env)
        except Exception:  # an env name from an older file that no longer resolves
            preset = None
        per_seed = []
        for seed, rs in sorted(seeds.items()):
            rs = sorted(rs, key=lambda r: int(r['episode']))
            last = rs[-min(10, len(rs)):]
            solved_at = _first_solved(rs, preset.solved) if preset and preset.solved else None
            evals = [r for r in rs if r['greedy_steps'] not in ('', None)][-10:]
            stable = (float(np.mean([preset.solved(int(r['greedy_steps']),
                                                   float(r['greedy_return'])) for r in evals]))
                      if evals and preset and preset.solved else None)
            per_seed.append({
                'seed': int(seed), 'episodes': len(rs),
                'mean_steps_last10': float(np.mean([float(r['steps']) for r in last])),
                'mean_return_last10': float(np.mean([float(r['return']) for r in last])),
                'dictionary_size': int(rs[-1]['dictionary_size']),
                'relevance_vectors': None if rs[-1]['relevance_vectors'] in ('', None)
                else int(rs[-1]['relevance_vectors']),
                'wall_s_per_episode': float(np.mean([float(r['wall_s']) for r in rs])),
                'episodes_to_solved': solved_at,
                'greedy_solved_last10': stable,
            })
        solved = [p['episodes_to_solved'] for p in per_seed if p['episodes_to_solved']]
        rv = [p['relevance_vectors'] for p in per_seed if p['relevance_vectors'] is not None]
        stable = [p['greedy_solved_last10'] for p in per_seed
                  if p['greedy_solved_last10'] is not None]
        out[f'{env}/{method}'] = {
            'env': env, 'method': method, 'seeds': len(per_seed),
            'mean_steps_last10': float(np.mean([p['mean_steps_last10'] for p in per_seed])),
            'mean_return_last10': float(np.mean([p['mean_return_last10'] for p in per_seed])),
            'dictionary_size': float(np.mean([p['dictionary_size'] for p in per_seed])),
            'relevance_vectors': float(np.mean(rv)) if rv else None,
            'wall_s_per_episode': float(np.mean([p['wall_s_per_episode'] for p in per_seed])),
            'seeds_solved': len(solved),
            'median_episodes_to_solved': float(np.median(solved)) if solved else None,
            'greedy_solved_last10': float(np.mean(stable)) if stable else None,
            'per_seed': per_seed,
        }
    return out


def plot_results(rows, out_dir):
    """Draw mean (line) and spread (band: +-1 std over seeds) per episode, per method.

    :return: the paths of the PNG files written.
    """
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    envs = sorted({r['env'] for r in rows})
    for column, label, name in (('steps', 'steps per episode', 'steps'),
                                ('return', 'return per episode', 'return')):
        fig, axes = plt.subplots(1, len(envs), figsize=(6 * len(envs), 4), squeeze=False)
        for ax, env in zip(axes[0], envs):
            methods = sorted({r['method'] for r in rows if r['env'] == env})
            for method in methods:
                by_seed = {}
                for r in rows:
                    if r['env'] == env and r['method'] == method:
                        by_seed.setdefault(r['seed'], {})[int(r['episode'])] = float(r[column])
                n = min(max(v) for v in by_seed.values())
                Y = np.array([[v[e] for e in range(1, n + 1)] for v in by_seed.values()])
                x = np.arange(1, n + 1)
                m, sd = Y.mean(0), Y.std(0)
                ax.plot(x, m, label=f'{method} ({Y.shape[0]} seeds)')
                ax.fill_between(x, m - sd, m + sd, alpha=0.2)
            ax.set_title(env)
            ax.set_xlabel('episode')
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.legend()
        fig.tight_layout()
        path = os.path.join(out_dir, f'{name}.png')
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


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
    p.add_argument('--epsilon-decay', type=float, default=0.9)
    p.add_argument('--epsilon-min', type=float, default=0.0)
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


def run_experiment(args):
    """Run the experiment an argparse namespace describes; return ``(rows, summary)``."""
    _check_args(args)
    preset = get_preset(args.env)
    state_var = tuple(args.state_var) if args.state_var else preset.state_variances
    GaussianKernel(state_var)  # validates
    nu = preset.nu if args.nu is None else args.nu
    eps0 = args.epsilon if args.epsilon is not None else default_epsilon(args.method)
    schedule = EpsilonSchedule(eps0, args.epsilon_decay, args.epsilon_min)
    optimistic = (preset.optimistic_value if args.optimistic_value is None
                  else args.optimistic_value)
    task_opts = preset_learner_opts(preset)
    opts = dict(optimistic_value=optimistic, lam=args.lam,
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
    t0 = time.perf_counter()
    try:
        for seed in range(args.seed_offset, args.seed_offset + args.seeds):
            rows, _ = run_seed(preset, args.env, args.method, seed, args.episodes,
                               gamma=args.gamma, nu=nu, state_variances=state_var,
                               schedule=schedule, eval_every=args.eval_every,
                               learner_opts=opts, progress=progress)
            new.extend(rows)
            # Keep what is done: a crash or Ctrl-C later loses at most the seed in progress.
            write_results(results_path, merge_rows(old, new))
    finally:
        if progress is not None:
            progress.close()
    rows = merge_rows(old, new)
    summary = summarise(rows)
    summary['_last_run'] = {'env': args.env, 'method': args.method, 'seeds': args.seeds,
                            'episodes': args.episodes, 'wall_s': time.perf_counter() - t0,
                            'nu': nu, 'state_variances': list(state_var), 'epsilon': eps0}
    atomic_write_bytes(os.path.join(args.out, 'summary.json'),
                       lambda f: f.write(json.dumps(summary, indent=2).encode()))
    if not args.no_plots:
        summary['_plots'] = plot_results(rows, args.out)
    return rows, summary


def main(argv=None):
    args = build_parser().parse_args(argv)
    limit_blas_threads()
    try:
        _, summary = run_experiment(args)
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
