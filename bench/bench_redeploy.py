"""Greedy figures of saved models (``bench_targets.py --save-models DIR``) deployed as they
were trained and with other ``greedy_values``, the same transitions behind each.

Prints one JSON line per model file: per deployment, greedy reach, the share of starts
within 10% of the optimum and the mean steps / optimum, from the bench's 30 evaluation
starts through the task's loop guard. A deployment needs its store in the file:
``'cells'`` the cell model (``explore_values`` or ``greedy_values='cells'``), ``'kbrl'``
the transitions (``greedy_values='kbrl'``); one the file lacks is left out.

    cd bench && python bench_redeploy.py DIR --greedy-values kbrl cells
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import os

from bench_nav import world_path
from bench_targets import greedy_row
from rvmtd_core.persistence import load_model
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy


def deployable(learner, greedy_values):
    """Whether ``learner`` holds what ``greedy_values`` deploys."""
    need = {'cells': 'cell_model_', 'kbrl': 'greedy_kbrl_'}.get(greedy_values)
    return need is None or getattr(learner, need, None) is not None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('folder', help='model files WORLD_METHOD_sSEED.npz')
    ap.add_argument('--greedy-values', nargs='+', default=['kbrl', 'cells'])
    ap.add_argument('--starts', type=int, default=30)
    a = ap.parse_args()
    limit_blas_threads()
    for path in sorted(glob.glob(os.path.join(a.folder, '*.npz'))):
        learner, _ = load_model(path)
        world = os.path.basename(path).split('_')[0]
        out = {'model': os.path.basename(path), 'trained': learner.config.greedy_values}
        for gv in a.greedy_values:
            if not deployable(learner, gv):
                continue
            learner.config = dataclasses.replace(learner.config, greedy_values=gv)
            out[gv] = greedy_row(evaluate_greedy(learner, world_path(world), a.starts))
        print(json.dumps(out), flush=True)


if __name__ == '__main__':
    main()
