import math

import numpy as np
import pytest
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.task import HeadingController, NavigationTask, heading_angle


def test_compass_headings():
    assert [round(math.degrees(heading_angle(a))) for a in range(8)] == \
        [0, 45, 90, 135, 180, 225, 270, 315]


def test_controller_turns_in_place_then_drives_half_a_metre():
    env = NavigationEnv('s1')
    env.reset(options={'pose': (3.0, 4.6, 0.0)})  # 1.8 m or more from every obstacle
    for a in range(8):
        before = env.world.pose.copy()
        s, r, term, trunc, info = env.step(a)
        moved = s - before[:2]
        assert np.hypot(*moved) == pytest.approx(0.5, abs=0.02)
        assert math.atan2(moved[1], moved[0]) == pytest.approx(
            math.atan2(math.sin(heading_angle(a)), math.cos(heading_angle(a))), abs=0.05)
        assert (r, info['outcome']) == (-1.0, 'step')


def test_an_obstacle_ahead_stops_the_step_short_as_a_collision():
    env = NavigationEnv('s1')
    env.reset(options={'pose': (7.6, 2.0, 0.0)})  # the interior wall's face is at x = 8.95
    outcomes = [env.step(0)[1:] for _ in range(6)]
    rewards = [o[0] for o in outcomes]
    assert rewards[0] == -1.0 and rewards[-1] == -100.0
    front = env.world.pose[0] + env.world.robot.length / 2
    assert front < 8.95 - 0.1  # stopped short, never touching
    assert not env.world.space.shape_query(env.world.shape)


def test_goal_is_terminal_and_100_steps_truncate():
    env = NavigationEnv('s1')
    lx, ly = env.task.goal
    env.reset(options={'pose': (lx - 1.3, ly, 0.0)})
    s, r, term, trunc, info = env.step(0)
    assert term and not trunc and info['outcome'] == 'goal'
    env = NavigationEnv('s1', max_steps=3)
    env.reset(options={'pose': (3.0, 5.0, 0.0)})
    ends = [env.step(a)[3] for a in (0, 4, 0)]
    assert ends == [False, False, True]


def test_nan_and_inf_readings_follow_rep_117():
    c = HeadingController()
    ang = np.radians([-10.0, 0.0, 10.0])
    assert not c.obstacle_ahead(np.array([np.nan, np.inf, np.nan]), ang)
    assert c.obstacle_ahead(np.array([np.nan, -np.inf, 5.0]), ang)  # too close to measure
    assert c.obstacle_ahead(np.array([0.3, 5.0, 5.0]), ang)
    assert not c.obstacle_ahead(np.array([5.0, 5.0, 5.0]), ang)


def test_bad_task_parameters():
    with pytest.raises(ValueError, match='goal_radius'):
        NavigationTask((1.0, 1.0), goal_radius=0.0)
    with pytest.raises(ValueError, match='goal'):
        NavigationTask((float('nan'), 1.0))


def test_controller_profile_respects_limits_without_overshoot():
    """A half turn and a step follow the braking profile: within the limits, no overshoot
    past the tolerance, and in about the time-optimal number of control periods."""
    env = NavigationEnv('s1')
    env.reset(options={'pose': (3.0, 4.6, 0.0)})
    c, w = env.controller, env.world
    c.start(4, w.pose, w.time)  # west: a half turn first
    errs, periods = [], 0
    while True:
        v, om, outcome = c.update(w.pose, w.time)
        if outcome is not None:
            break
        assert abs(v) <= c.cfg.max_speed + 1e-9 and abs(om) <= c.cfg.max_turn + 1e-9
        w.command(v, om)
        w.step(env.control_period)
        errs.append(math.remainder(math.pi - w.pose[2], 2 * math.pi))
        periods += 1
    assert outcome == 'done'
    # the heading error never changes sign by more than the tolerance (no overshoot)
    assert min(e * np.sign(errs[0]) for e in errs) > -c.cfg.turn_tolerance
    # bang-bang bounds: pi at 1.74 rad/s with 4 rad/s^2, then 0.5 m at 0.75 m/s with 1 m/s^2
    assert periods <= 1.3 * (math.pi / 1.74 + 1.74 / 4 + 2 * math.sqrt(0.5 / 1.0)) / 0.1
    assert w.pose[0] == pytest.approx(2.5, abs=0.03)
