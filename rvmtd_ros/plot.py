"""``rvmtd-plot``: the paper's Fig. 4 (mean return over the last 100 episodes) and Fig. 5
(greedy trajectories on the map), from results files, a saved model or a bag.

    rvmtd-plot fig4 runs/a/results.csv runs/b/results.csv --out fig4.png
    rvmtd-plot fig5 --model runs/a/model.npz --world s1 --out fig5.png
    rvmtd-plot fig5 --bag runs/a/bag --world s1 --out fig5_bag.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from rvmtd_core.results import read_results


def running_mean(x, window=100):
    """Mean of the last ``window`` values at each index (fewer at the start)."""
    x = np.asarray(x, dtype=float)
    c = np.cumsum(np.r_[0.0, x])
    idx = np.arange(1, x.size + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def fig4(results_paths, out, window=100):
    """Mean return over the last ``window`` episodes against episode, one line per
    (method, env), averaged over seeds."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    rows = [r for p in results_paths for r in read_results(p)]
    if not rows:
        raise ValueError(f'no episodes in {results_paths}')
    fig, ax = plt.subplots(figsize=(7, 4))
    groups = {}
    for r in rows:
        groups.setdefault((r['method'], r['env']), {}).setdefault(r['seed'], []).append(r)
    for (method, env), seeds in sorted(groups.items()):
        curves = []
        for rs in seeds.values():
            rs = sorted(rs, key=lambda r: int(r['episode']))
            curves.append(running_mean([float(r['return']) for r in rs], window))
        n = min(len(c) for c in curves)
        Y = np.array([c[:n] for c in curves])
        ax.plot(np.arange(1, n + 1), Y.mean(0), label=f'{method} {env} ({len(curves)} seeds)')
    ax.set_xlabel('episode')
    ax.set_ylabel(f'mean return over the last {window} episodes')
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def _draw_map(ax, occ, task):
    x0, y0, x1, y1 = occ.extent
    ax.imshow(np.where(occ.occupied, 0.0, 1.0), cmap='gray', origin='lower',
              extent=(x0, x1, y0, y1), vmin=0, vmax=1)
    if task is not None:
        import matplotlib.patches as patches

        ax.add_patch(patches.Circle(task.goal, task.goal_radius, fill=False, color='tab:red',
                                    linestyle='--'))
        ax.plot(*task.landmark, 's', color='tab:red')


def greedy_evaluation(model_path, world, starts=6):
    """Roll the saved model's greedy policy out headless from the first ``starts``
    evaluation starts (:func:`rvmtd_ros.evaluate.evaluation_starts`), keeping the paths.

    :return: a :class:`~rvmtd_ros.evaluate.GreedyEvaluation`.
    """
    from rvmtd_core.persistence import load_model
    from rvmtd_ros.evaluate import evaluate_greedy

    learner, _ = load_model(model_path)
    return evaluate_greedy(learner, world, starts, keep_paths=True)


#: How fig5 draws a greedy path, by how it did against the optimum.
_CLASSES = (('within 10% of the fewest steps', 'tab:green'),
            ('reached, more steps', 'tab:orange'), ('goal not reached', 'tab:red'))


def _path_class(ev, k):
    if not ev.reached[k]:
        return 2
    return 0 if ev.steps[k] <= 1.1 * ev.optimal[k] else 1


def bag_trajectories(bag_path):
    """Ground-truth paths per episode from a recorded bag (split at episode_stats).

    :param bag_path: the bag's folder (a str or a path).
    :return: list of ``(xy array (n, 2), outcome)``.
    """
    from rosbags.highlevel import AnyReader, AnyReaderError

    bag = Path(bag_path)
    if not bag.exists():
        raise ValueError(f'bag {bag}: does not exist')
    paths, current = [], []
    try:
        with AnyReader([bag]) as reader:
            conns = [c for c in reader.connections
                     if c.topic in ('/ground_truth', '/episode_stats')]
            for c, _, raw in reader.messages(conns):
                msg = reader.deserialize(raw, c.msgtype)
                if c.topic == '/episode_stats':
                    stats = json.loads(msg.data)
                    if current:
                        paths.append((np.array(current), stats.get('outcome', '')))
                    current = []
                else:
                    current.append((msg.pose.pose.position.x, msg.pose.pose.position.y))
    except AnyReaderError as exc:
        raise ValueError(f'bag {bag}: not a readable bag ({exc})') from None
    if not paths:
        raise ValueError(f'bag {bag}: no finished episode (no /ground_truth before an '
                         f'/episode_stats message)')
    return paths


def fig5(world, out, model=None, bag=None, starts=6, last=6, evaluation=None):
    """Trajectories on the map: a model's greedy rollouts from the evaluation starts,
    coloured by how they did against the optimum (or those of ``evaluation``, a
    :class:`~rvmtd_ros.evaluate.GreedyEvaluation` with paths), or a bag's last episodes."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from sim_bridge.worlds import load_world

    occ, task = load_world(world)
    fig, ax = plt.subplots(figsize=(8, 6))
    _draw_map(ax, occ, task)
    if model or evaluation is not None:
        ev = evaluation if evaluation is not None else greedy_evaluation(model, world, starts)
        drawn = set()
        for k, xy in enumerate(ev.paths):
            c = _path_class(ev, k)
            label, colour = _CLASSES[c]
            ax.plot(xy[:, 0], xy[:, 1], '-', lw=1.2, color=colour,
                    label=None if c in drawn else label)
            ax.plot(xy[0, 0], xy[0, 1], 'o', ms=3, color=colour)
            drawn.add(c)
        f = ev.figures()
        title = (f'greedy policy{" of " + str(model) if model else ""}: goal from '
                 f'{f["greedy_reach"]:.0%} of {len(ev.paths)} starts, within 10% of the '
                 f'fewest steps from {f["greedy_within_10pct"]:.0%}')
        ax.legend(loc='best', fontsize=8)
    elif bag:
        for xy, outcome in bag_trajectories(bag)[-last:]:
            ax.plot(xy[:, 0], xy[:, 1], '-', lw=1.5, label=outcome)
            ax.plot(xy[0, 0], xy[0, 1], 'o', color='tab:green')
        title = f'last episodes in {bag}'
        ax.legend(loc='best', fontsize=8)
    else:
        raise ValueError('fig5 needs --model or --bag')
    ax.set_title(title, fontsize=9)
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(prog='rvmtd-plot', description=__doc__.split('\n')[0])
    sub = p.add_subparsers(dest='figure', required=True)
    a = sub.add_parser('fig4', help='mean return over the last 100 episodes, methods overlaid')
    a.add_argument('results', nargs='+', help='results.csv files')
    a.add_argument('--window', type=int, default=100)
    a.add_argument('--out', default='fig4.png')
    b = sub.add_parser('fig5', help='trajectories on the map')
    b.add_argument('--world', default='s1')
    b.add_argument('--model', help='a saved model: greedy rollouts from random starts')
    b.add_argument('--bag', help='a recorded bag: its last episodes')
    b.add_argument('--starts', type=int, default=6)
    b.add_argument('--out', default='fig5.png')
    args = p.parse_args(argv)
    try:
        if args.figure == 'fig4':
            path = fig4(args.results, args.out, args.window)
        else:
            path = fig5(args.world, args.out, args.model, args.bag, args.starts)
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f'rvmtd-plot: error: {exc}', file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
