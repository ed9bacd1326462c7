"""``rvmtd-experiment`` with the robot tasks too: ``--env nav-s1`` and ``--env nav-s2``.

The navigation task runs headless on the simulator core (no ROS), with the paper's
settings for it (Sec. 4.2): Gaussian state kernel of variance 1 over ``(x, y)``, the
compass action kernel, gamma 0.99; the environment's action mask (headings the sensors
show blocked) is on, as in the learner node.
"""

from __future__ import annotations

import sys

from rvmtd_core import experiment as core
from rvmtd_core.kernels import compass_action_kernel
from rvmtd_ros.nav_env import NavigationEnv


def _nav(world):
    return core.TaskPreset(
        make_env=lambda: NavigationEnv(world),
        state_variances=(1.0, 1.0),
        action_kernel=lambda env: compass_action_kernel(),
        nu=0.1,
        optimistic_value=0.0,
        note=f'robot navigation in world {world}',
        # a compass step is slow and a repeated collision costly: refit after every step.
        # Joint targets: bootstrapped lambda-returns left the values shapeless here
        # (docs/DESIGN.md, "Target kinds"; docs/RESULTS.md section 9)
        learner_opts={'refit_every': 1, 'targets': 'joint'},
    )


def register():
    core.register_preset('nav-s1', _nav('s1'))
    core.register_preset('nav-s2', _nav('s2'))


def main(argv=None):
    register()
    return core.main(argv)


if __name__ == '__main__':
    sys.exit(main())
