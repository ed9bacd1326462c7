"""Learning-curve plots of results files (the paper's Figs. 1 and 2)."""

from __future__ import annotations

import os

import numpy as np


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
