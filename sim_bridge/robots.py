"""Several robots in one simulator or one learner, ROS-free: their names, seeds and the
lockstep barrier.

A simulator process hosts robots ``robot_offset .. robot_offset + robots - 1``; a learner
drives the same kind of range. Each robot's topics and services are under its own prefix,
``robot_<k>/`` (``robot_0/scan``, ``robot_0/cmd_vel``, ``robot_0/reset_robot``, ...), except
that a lone robot with offset 0 keeps the bare names (``scan``, ``cmd_vel``, ...), so a
single-robot setup reads as it always has (``bare_names:=false`` gives it ``robot_0/`` too,
for the first of several processes).
"""

from __future__ import annotations


def robot_prefixes(robots, offset=0, bare=True):
    """The topic prefixes of robots ``offset .. offset + robots - 1``: ``['']`` for one robot
    at offset 0 when ``bare`` (the single-robot names), else ``['robot_<k>/', ...]`` (for
    one of several processes: the robot ``robot_0`` of a simulator that hosts only it).

    :raises ValueError: for fewer than one robot or a negative offset.
    """
    if isinstance(robots, bool) or int(robots) != robots or robots < 1:
        raise ValueError(f'robots must be an integer >= 1, got {robots!r}')
    if isinstance(offset, bool) or int(offset) != offset or offset < 0:
        raise ValueError(f'robot_offset must be an integer >= 0, got {offset!r}')
    if robots == 1 and offset == 0 and bare:
        return ['']
    return [f'robot_{offset + i}/' for i in range(int(robots))]


def robot_seed(seed, index):
    """The seed of robot ``index``'s world: ``seed`` itself for robot 0 (a single robot is
    seeded as it always was), ``[seed, index]`` (a NumPy seed sequence, independent of every
    other robot's and of seed ``seed + index``) for the others; ``None`` stays ``None``."""
    if seed is None or index == 0:
        return seed
    return [int(seed), int(index)]


class LockstepBarrier:
    """When a lockstep control period is due for robots commanded independently.

    Every robot's command for the period is held until each live robot has commanded; then
    the period advances all of them at once (:meth:`advance`). A robot that has not
    commanded for ``stall_timeout`` wall seconds is stalled: it no longer holds the others
    (its simulator's watchdog stops it), and it takes part again from its next command. A
    robot being reset counts as having commanded (:meth:`ready`): it stands still at its new
    pose for the period.

    :param robots: number of robots. :param stall_timeout: wall seconds, > 0.
    :param now: the wall time at start; a robot that never commands stalls a timeout later.
    """

    def __init__(self, robots, stall_timeout, now):
        if not stall_timeout > 0:
            raise ValueError(f'stall_timeout must be > 0, got {stall_timeout!r}')
        self.robots = int(robots)
        self.stall_timeout = float(stall_timeout)
        self.waiting = [False] * self.robots  # False: no command yet this period
        self.last = [float(now)] * self.robots  # wall time of each robot's latest command

    def command(self, robot, now):
        """Robot ``robot`` commanded at wall time ``now``; return whether the period is due."""
        self.ready(robot, now)
        return self.due(now)

    def ready(self, robot, now):
        """Count robot ``robot`` as having commanded this period (a command, or a reset)."""
        self.waiting[robot] = True
        self.last[robot] = float(now)

    def stalled(self, now):
        """The robots that have not commanded for the stall timeout (sorted)."""
        return [i for i in range(self.robots)
                if not self.waiting[i] and now - self.last[i] > self.stall_timeout]

    def due(self, now):
        """Whether the period is due: some robot has commanded, and every other one has too
        or is stalled."""
        if not any(self.waiting):
            return False
        return all(w or now - t > self.stall_timeout for w, t in zip(self.waiting, self.last))

    def advance(self):
        """Start the next period; return the robots that had commanded for this one."""
        done = [i for i, w in enumerate(self.waiting) if w]
        self.waiting = [False] * self.robots
        return done
