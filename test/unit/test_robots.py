"""Several robots: names, seeds and the lockstep barrier (ROS-free)."""

import numpy as np
import pytest
from sim_bridge.robots import LockstepBarrier, robot_prefixes, robot_seed


def test_one_robot_at_offset_0_keeps_the_bare_names_others_are_prefixed():
    assert robot_prefixes(1) == ['']
    assert robot_prefixes(3) == ['robot_0/', 'robot_1/', 'robot_2/']
    assert robot_prefixes(1, 2) == ['robot_2/']
    assert robot_prefixes(1, 0, bare=False) == ['robot_0/']
    assert robot_prefixes(2, 4) == ['robot_4/', 'robot_5/']


@pytest.mark.parametrize('robots, offset, name', [(0, 0, 'robots'), (1.5, 0, 'robots'),
                                                  (2, -1, 'robot_offset'),
                                                  (True, 0, 'robots')])
def test_bad_robot_counts_are_refused_by_name(robots, offset, name):
    with pytest.raises(ValueError, match=name):
        robot_prefixes(robots, offset)


def test_robot_0_keeps_the_seed_the_others_get_streams_of_their_own():
    assert robot_seed(7, 0) == 7 and robot_seed(None, 3) is None
    draws = [np.random.default_rng(robot_seed(7, k)).random() for k in range(4)]
    assert draws[0] == np.random.default_rng(7).random()
    assert len(set(draws)) == 4
    # not the stream of the next seed either (a restarted simulator takes seed + 1)
    assert np.random.default_rng(robot_seed(7, 1)).random() != np.random.default_rng(8).random()


def test_a_period_is_due_once_every_robot_has_commanded():
    b = LockstepBarrier(3, stall_timeout=1.0, now=0.0)
    assert not b.due(0.1)
    assert not b.command(0, 0.1)
    assert not b.command(2, 0.2)
    assert not b.command(0, 0.25)  # a second command of the same period counts once
    assert b.command(1, 0.3)
    assert b.advance() == [0, 1, 2]
    assert not b.due(0.31)  # a new period waits for everyone again


def test_a_robot_without_commands_stops_holding_the_others_after_the_timeout():
    b = LockstepBarrier(2, stall_timeout=1.0, now=0.0)
    b.command(0, 0.2)
    b.command(1, 0.2)
    b.advance()
    assert not b.command(0, 0.5)
    assert not b.due(1.1)  # robot 1 commanded 0.9 s ago
    assert b.stalled(1.1) == []
    assert b.due(1.3) and b.stalled(1.3) == [1]
    assert b.advance() == [0]
    assert b.command(0, 1.4)  # robot 1 stays left out ...
    b.advance()
    assert not b.command(1, 1.5)  # ... until it commands again: then it is waited for
    assert b.stalled(1.5) == [] and not b.due(1.5)
    assert b.command(0, 1.6)


def test_nothing_is_due_while_nobody_commands_and_a_reset_counts_as_a_command():
    b = LockstepBarrier(2, stall_timeout=0.5, now=0.0)
    assert not b.due(100.0)  # every robot stalled, none waiting: nothing to step
    b.ready(1, 100.0)  # robot 1 was reset
    assert b.due(100.0)  # robot 0 has been silent for longer than the timeout
    with pytest.raises(ValueError, match='stall_timeout'):
        LockstepBarrier(2, stall_timeout=0.0, now=0.0)
