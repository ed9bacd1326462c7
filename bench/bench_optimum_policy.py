"""The ceiling of every learning figure: the optimum's own greedy policy in the environment.

The optimum (:mod:`rvmtd_ros.optimum`) counts the fewest compass steps in the task's step
model, on a 5 cm pose lattice. Its greedy policy, followed in the headless environment
from the 30 evaluation starts through the loop guard (as a learner's is), does not always
take that many: the environment's robot stands off the lattice, its sonar fires while it
brakes, and at a doorway a few centimetres decide whether a heading passes or stops short.
This prints, per world, what that policy gets in the figures the learning benches report
(greedy reach, mean steps / optimum over the starts reached, share within 10%): a learner
is measured against the same optimum, so where the optimum's own policy is within 10%
from 70% of the starts, no learner is held to 80%.

    cd bench && python bench_optimum_policy.py --worlds s1 s2 gen1 gen2 gen3
"""

from __future__ import annotations

import argparse
import json

from bench_nav import ALL_WORLDS, world_path
from bench_targets import greedy_row
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.optimum import OptimumPolicy, optimum_for


def optimum_row(world, starts=30):
    """The greedy figures of the optimum's own policy in ``world`` (:func:`greedy_row`)."""
    env = NavigationEnv(world_path(world))
    opt = optimum_for(env)
    ev = evaluate_greedy(OptimumPolicy(opt, env), starts=starts, env=env, optimum=opt)
    return greedy_row(ev)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--worlds', nargs='+', default=list(ALL_WORLDS))
    ap.add_argument('--starts', type=int, default=30)
    a = ap.parse_args(argv)
    limit_blas_threads()
    for world in a.worlds:
        print(json.dumps({'world': world, 'method': 'optimum', **optimum_row(world, a.starts)}),
              flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
