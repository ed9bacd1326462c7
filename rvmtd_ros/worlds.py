"""Generated worlds the learner's compass steps can solve: ``rvmtd-worldgen``.

:mod:`sim_bridge.worldgen` accepts a world when the robot's disc can reach the goal from
every start. The task's compass steps need more room than the disc: a step stops short
0.25 m before an obstacle, and the action mask leaves out the headings the sensors show
blocked, so a doorway the disc passes may still be closed to them. This command draws
again until the exact optimum of the step model (:mod:`rvmtd_ros.optimum`) reaches the goal
within the step limit from ``--min-starts`` evaluation starts::

    rvmtd-worldgen --seed 5 --out maps/mine            # maps/mine/gen5_task.yaml
    rvmtd-worldgen --seed 4 5 6 --min-starts 20 --out /tmp/worlds

Each check builds the world's optimum (some 10-20 s for a 15 x 10 m floor on a 2-core
machine) and caches it where :func:`rvmtd_ros.optimum.optimum_for` does, so the training
and evaluation that follow find it built.
"""

from __future__ import annotations

import tempfile
import warnings

from rvmtd_ros.evaluate import EVALUATION_STARTS, evaluation_starts
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.optimum import optimum_for
from sim_bridge import worldgen

#: evaluation starts a generated world must give by default (those of the benches)
MIN_STARTS = EVALUATION_STARTS


def step_model_check(min_starts=MIN_STARTS, cache_dir=None, log=None):
    """An ``accept`` for :func:`sim_bridge.worldgen.generate`: a draw passes when at least
    ``min_starts`` of its start cells reach the goal within the task's step limit in its
    step model (:func:`rvmtd_ros.evaluate.evaluation_starts` finds that many).

    :param cache_dir: the optimum's cache (see :func:`rvmtd_ros.optimum.optimum_for`).
    :param log: ``None`` or a callable given a line per draw checked.
    """
    if isinstance(min_starts, bool) or not isinstance(min_starts, int) or min_starts < 1:
        raise ValueError(f'min_starts must be a whole number of at least 1, got '
                         f'{min_starts!r}')

    def accept(spec, occ_map, task):
        with tempfile.TemporaryDirectory() as folder:
            env = NavigationEnv(world=worldgen.write(spec, folder))
            optimum = optimum_for(env, cache_dir=cache_dir)
            with warnings.catch_warnings():  # the count is this check's answer
                warnings.simplefilter('ignore', RuntimeWarning)
                found = len(evaluation_starts(env, min_starts, optimum=optimum).optimal)
        if log is not None:
            log(f'{spec.name}: {found} of {min_starts} starts reach the goal in the step '
                'model')
        if found >= min_starts:
            return None
        return (f'{found} start cells reach the goal within {env.task.max_steps} compass '
                f'steps in the step model, {min_starts} needed (--min-starts)')

    return accept


def main(argv=None):
    ap = worldgen.parser("Generated worlds the learner's compass steps can solve")
    ap.add_argument('--min-starts', type=int, default=MIN_STARTS,
                    help='evaluation starts from which the step model must reach the goal '
                    f'(default {MIN_STARTS})')

    def accept_for(a):
        if a.min_starts < 1:
            ap.error(f'--min-starts must be at least 1, got {a.min_starts}')
        return step_model_check(a.min_starts, log=lambda line: print(line, flush=True))

    return worldgen.run(ap, argv, accept_for=accept_for)


if __name__ == '__main__':
    raise SystemExit(main())
