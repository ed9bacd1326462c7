"""Learning per episode with several robots on one learner, headless.

The same total episodes, run by 1 robot and by N robots sharing one learner (each robot its
own episodes on an :class:`~rvmtd_core.learner.EpisodeView`), over the headless navigation
task. The robots take their compass steps in the order of their sim time, about as
lockstep over ROS orders them, so the learner sees the transitions in about the order the
ROS run would give it, without the ROS run's wall time (in a shared world every robot
advances one control period per period; in worlds of their own each robot advances on its
own round trips, which the one learner answers in turn, so their sim times stay close but
not equal).
With one robot it is ``rvmtd-experiment --env nav-<world>``'s training, episode for
episode. Prints, per robot count and seed, the mean return of the last 100 episodes (all of
them, if fewer), that of the last half, the goals reached, and the greedy
policy's reach from the 30 evaluation starts:

    .venv/bin/python bench/bench_robots_learning.py --robots 1 4 --episodes 150 --seeds 0 1 2
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np
from rvmtd_core.control import Episode
from rvmtd_core.experiment import default_schedule
from rvmtd_core.learner import SharedLearner
from rvmtd_core.presets import make_learner, preset_learner_opts
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy
from rvmtd_ros.experiment import get_preset, greedy_figures


def train(world, method, robots, episodes, seed, eval_last=1):
    """Train ``episodes`` episodes in all over ``robots`` robots; return the returns in the
    order the episodes ended, the goals reached and the greedy figures (with
    ``eval_last`` > 1, ``greedy_reach_mean_last``: the mean greedy reach of the models after
    each of the last ``eval_last`` episodes to end)."""
    limit_blas_threads()
    preset = get_preset(f'nav-{world}')
    envs = [preset.make_env() for _ in range(robots)]
    kernel = preset.kernel(envs[0])
    learner = make_learner(method, kernel, preset.nu, **preset_learner_opts(preset))
    shared = SharedLearner(learner)
    views = [learner] if robots == 1 else [shared.view() for _ in range(robots)]
    schedule = default_schedule(method)
    rng = np.random.default_rng(seed)
    started = done = 0
    running = [None] * robots  # (Episode, action) per robot
    returns, goals, reaches = [], 0, []

    def begin(i):
        nonlocal started
        ep = Episode(views[i], rng, schedule(done), learn=True,
                     greedy_guard=envs[i].greedy_loop_guard())
        s, info = envs[i].reset(seed=seed * 100003 + started)
        started += 1
        running[i] = (ep, ep.begin(s, info.get('action_mask')))

    for i in range(robots):
        begin(i)
    clock = [e.world.time for e in envs]
    while done < episodes:
        i = min((k for k in range(robots) if running[k]), key=lambda k: (clock[k], k))
        ep, a = running[i]
        s, r, terminated, truncated, info = envs[i].step(a)
        clock[i] = envs[i].world.time
        a = ep.step(r, s, terminated, truncated, info.get('action_mask'))
        ep.learn()
        if a is not None:
            running[i] = (ep, a)
            continue
        done += 1
        returns.append(ep.ret)
        goals += bool(ep.terminated)
        running[i] = None
        if episodes - eval_last < done < episodes:
            reaches.append(evaluate_greedy(learner, world).reached_fraction)
        if started < episodes:
            begin(i)
    figures = greedy_figures(evaluate_greedy(learner, world))
    if eval_last > 1:
        figures['greedy_reach_mean_last'] = float(np.mean(reaches + [figures['greedy_reach']]))
    return returns, goals, figures


def _ratio(x):
    """A steps / optimum figure, ``-`` where no start was reached."""
    return '-' if x is None else f'{x:.3f}'


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--world', default='s1')
    ap.add_argument('--method', default='rvmtd')
    ap.add_argument('--robots', type=int, nargs='+', default=[1, 4])
    ap.add_argument('--episodes', type=int, default=150)
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--eval-last', type=int, default=1, metavar='K',
                    help='also the mean greedy reach of the models after each of the last K '
                    'episodes (one model swings by 5-11 points from one episode to the next)')
    a = ap.parse_args()
    runs = [(n, s) for n in a.robots for s in a.seeds]
    last, half = min(100, a.episodes), max(1, a.episodes // 2)
    got = {}
    with ProcessPoolExecutor(a.jobs) as pool:
        futs = {pool.submit(train, a.world, a.method, r[0], a.episodes, r[1],
                            max(1, a.eval_last)): r for r in runs}
        for f in as_completed(futs):  # each run as it ends, so a cut-short bench keeps them
            r = got[futs[f]] = f.result()
            print(f'  robots {futs[f][0]} seed {futs[f][1]}: last-{last} mean '
                  f'{np.mean(r[0][-last:]):.1f}, last-{half} mean {np.mean(r[0][-half:]):.1f}, '
                  f'goals {r[1]}, greedy reach '
                  f'{r[2]["greedy_reach"]:.0%}, within 10% of the optimum '
                  f'{r[2]["greedy_within_10pct"]:.0%}, steps / optimum '
                  f'{_ratio(r[2]["greedy_steps_over_optimal"])}' + (
                      f' (mean of the last {a.eval_last} models '
                      f'{r[2]["greedy_reach_mean_last"]:.0%})' if a.eval_last > 1 else ''),
                  flush=True)
    print(f'{a.method} on {a.world}, {a.episodes} episodes in all, headless; mean return of '
          f'the last {last} and the last {half}, goals in training, greedy reach from 30 '
          f'starts')
    for n in a.robots:
        means, halves, reach, goals, last_k, within, ratio = [], [], [], [], [], [], []
        for s in a.seeds:
            returns, g, fig = got[(n, s)]
            means.append(float(np.mean(returns[-last:])))
            halves.append(float(np.mean(returns[-half:])))
            reach.append(fig['greedy_reach'])
            within.append(fig['greedy_within_10pct'])
            ratio.append(fig['greedy_steps_over_optimal'])
            last_k.append(fig.get('greedy_reach_mean_last', fig['greedy_reach']))
            goals.append(g / a.episodes)
        print(f'robots {n}: last-{last} mean {np.mean(means):7.1f} (seeds '
              f'{", ".join(f"{m:.0f}" for m in means)}); last-{half} {np.mean(halves):.1f} '
              f'(seeds {", ".join(f"{m:.0f}" for m in halves)}); goals {np.mean(goals):.0%}; '
              f'greedy '
              f'reach {np.mean(reach):.0%} (seeds {", ".join(f"{x:.0%}" for x in reach)}); '
              f'within 10% {np.mean(within):.0%} (seeds '
              f'{", ".join(f"{x:.0%}" for x in within)}); steps / optimum (seeds '
              f'{", ".join(_ratio(x) for x in ratio)})'
              + (f'; mean of the last {a.eval_last} models {np.mean(last_k):.0%} (seeds '
                 f'{", ".join(f"{x:.0%}" for x in last_k)})' if a.eval_last > 1 else ''))


if __name__ == '__main__':
    main()
