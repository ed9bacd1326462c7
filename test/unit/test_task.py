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


def test_obstacle_points_follow_rep_117_and_the_mounts():
    from rvmtd_ros.task import obstacle_points

    r = np.array([1.0, np.nan, np.inf, -np.inf])
    a = np.radians([0.0, 90.0, 180.0, 90.0])
    P = obstacle_points(r, a, radial_offset=0.2)
    # NaN and +inf give no point; -inf one at the sensor, 0.2 m out along its bearing
    assert np.allclose(P, [[1.2, 0.0], [0.0, 0.2]])
    assert np.allclose(obstacle_points([1.0], [0.0], forward_offset=0.02), [[1.02, 0.0]])
    with pytest.raises(ValueError, match='ranges'):
        obstacle_points([1.0, 2.0], [0.0])


def test_blocked_headings_from_points():
    from rvmtd_ros.task import blocked_headings

    wall_east = np.array([[0.9, y] for y in np.linspace(-1.0, 1.0, 21)])  # robot frame
    b = blocked_headings(wall_east, yaw=0.0)
    assert b[0] and b[1] and b[7]  # east, and the diagonals towards the wall
    assert not b[2:7].any()  # north round to south
    # the same wall seen by a robot facing north is north of the compass
    b90 = blocked_headings(wall_east, yaw=math.pi / 2)
    assert b90[2] and not b90[6]
    far = wall_east + [2.0, 0.0]  # 2.9 m: a whole step still ends clear of it
    assert not blocked_headings(far, 0.0).any()
    assert not blocked_headings(np.zeros((0, 2)), 0.0).any()


def test_the_masks_enlargement_of_the_stop_region_is_configurable():
    from rvmtd_ros.task import ControllerConfig, blocked_headings

    # a 0.95 m doorway's jambs, 0.7 m ahead of a robot centred on it
    jambs = np.array([[0.7, 0.475], [0.7, -0.475]])
    assert blocked_headings(jambs, 0.0)[0]  # the default mask closes the doorway
    tight = ControllerConfig(mask_margin=0.0, mask_extra_angle=0.0)
    assert not blocked_headings(jambs, 0.0, tight)[0]  # the stop rule's own region
    assert blocked_headings(np.array([[0.7, 0.0]]), 0.0, tight)[0]  # straight ahead


def test_the_landmark_blocks_nothing_and_reaching_it_costs_one_step():
    from rvmtd_ros.task import drop_goal_points

    task = NavigationTask(goal=(5.0, 0.0), goal_radius=1.0)
    P = np.array([[4.8, 0.0], [1.0, 0.0]])  # robot frame, robot at the origin facing east
    assert np.allclose(drop_goal_points(P, (0.0, 0.0, 0.0), task), [[1.0, 0.0]])
    assert np.allclose(drop_goal_points(P, (0.0, 0.0, math.pi), task), P)  # facing west
    # a step stopped short by the landmark inside the goal radius reaches the goal
    assert task.outcome((4.2, 0.0), True, 3) == (-1.0, True, False, 'goal')
    assert task.outcome((3.0, 0.0), True, 3) == (-100.0, False, False, 'collision')


def test_the_action_mask_foresees_the_collisions_of_random_steps():
    """The environment's mask against what the steps then do, from random starts in S1:
    almost every collision is foreseen, and most headings it blocks would have collided."""
    env = NavigationEnv('s1')
    rng = np.random.default_rng(0)
    foreseen = unforeseen = blocked = blocked_ok = 0
    for ep in range(25):
        s, info = env.reset(seed=ep)
        for _ in range(6):
            m, a = info['action_mask'], int(rng.integers(8))
            assert m.dtype == np.int8 and m.shape == (8,)
            s, r, term, trunc, info = env.step(a)
            collided = r == -100.0
            foreseen += collided and not m[a]
            unforeseen += collided and bool(m[a])
            blocked += not m[a]
            blocked_ok += not m[a] and not collided
            if term or trunc:
                break
    assert foreseen >= 20 and unforeseen <= 0.1 * (foreseen + unforeseen)
    assert blocked_ok <= 0.3 * blocked
    assert 'action_mask' not in NavigationEnv('s1', action_mask=False).reset(seed=0)[1]


@pytest.mark.parametrize('world', ['s1', 's2'])
def test_every_random_start_leaves_the_robot_a_heading_to_move_off(world):
    """A start closer to a wall than the robot's front plus the safety distance can leave
    every heading a collision, and a whole episode of -100 steps."""
    from sim_bridge.world import START_CLEARANCE

    cfg = HeadingController().cfg
    assert START_CLEARANCE > cfg.robot_front + cfg.safety_distance
    def can_move(env, seed):
        for a in range(8):
            env.reset(seed=seed)
            if env.step(a)[1] == -1.0:
                return True
        return False

    env = NavigationEnv(world)
    masked = []  # starts where the mask blocks every heading (it then allows all)
    for seed in range(300):
        _, info = env.reset(seed=seed)
        x, y, _ = env.world.pose
        assert env.world.clear[env.occ_map.world_to_cell(x, y)] > START_CLEARANCE
        if info['action_mask'].sum() == 0:
            masked.append(seed)
    assert len(masked) <= 3
    assert all(can_move(env, seed) for seed in masked)
    # with only the footprint kept clear, the robot cannot leave some starts at all (seen
    # with the whole sonar ring at the start)
    tight = NavigationEnv(world, start_clearance=0.0, sonar_per_period=16)
    stuck = [seed for seed in range(300)
             if tight.reset(seed=seed)[1]['action_mask'].sum() == 0]
    assert stuck and not all(can_move(tight, seed) for seed in stuck)


def test_sonar_readings_keep_the_latest_per_transducer_with_its_stamp():
    from rvmtd_ros.task import SonarReadings

    s = SonarReadings()
    s.record(3, 1.0, 2.0)
    s.record(1, 1.1, 1.5)
    s.record(3, 1.2, 0.7)  # replaces transducer 3's older reading
    s.record(16, 1.2, 0.1)  # not on the ring
    s.record(-1, 1.2, 0.1)
    r, a = s.within(1.2, 0.0)
    assert list(r) == [0.7] and np.degrees(a) == pytest.approx([10.0])
    r, a = s.within(1.2, 0.15)
    assert list(r) == [1.5, 0.7] and np.degrees(a) == pytest.approx([50.0, 10.0])
    assert s.within(2.0, 0.5)[0].size == 0


def test_the_headless_env_fires_the_sonar_ring_in_sequence_as_the_simulator_does():
    from sim_bridge.sensors import SONAR_BEARINGS_DEG

    env = NavigationEnv('s1', reset_ring=False)
    env.reset(options={'pose': (3.0, 4.6, 0.0)})
    w = env.world

    def fired_now():
        return sorted(i for i, (st, _) in env.stepper.sonar._last.items() if st == w.time)

    assert fired_now() == [0, 1, 2, 3]
    periods = 0
    c = env.controller
    c.start(2, w.pose, w.time)
    while c.update(w.pose, w.time)[2] is None:
        periods += 1
        w.step(env.control_period)
        env._observe()
        first = 4 * periods % 16
        assert fired_now() == sorted((first + j) % 16 for j in range(4))
    # the mask reads the last mask_sonar_window seconds: a ring's worth of transducers
    window = env.stepper.sonar.within(w.time, env.mask_sonar_window)[1]
    assert window.size == len(SONAR_BEARINGS_DEG)
    whole = NavigationEnv('s1', sonar_per_period=16)
    whole.reset(options={'pose': (3.0, 4.6, 0.0)})
    assert whole.stepper.sonar.within(whole.world.time, 0.0)[0].size == 16


def test_a_reset_fires_the_whole_ring_so_the_first_mask_sees_behind_the_robot():
    pose = (8.111, 8.916, 1.985)  # S1, facing north-west, a wall behind to the south-east
    env = NavigationEnv('s1')
    _, info = env.reset(options={'pose': pose})
    w = env.world
    stamps = env.stepper.sonar._stamps
    assert np.all(stamps == w.time) and w.sonar_next == 0  # 16 fired: the order runs on
    part = NavigationEnv('s1', reset_ring=False)
    _, part_info = part.reset(options={'pose': pose})
    whole, four = info['action_mask'], part_info['action_mask']
    assert np.all(whole <= four) and whole[7] == 0 and four[7] == 1
    # the heading only the whole ring masks is a collision when taken
    assert part.step(7)[1] == pytest.approx(-100.0)


def _stepper(memory):
    from rvmtd_ros.agent import CompassStepper

    return CompassStepper(NavigationTask(goal=(50.0, 50.0), goal_radius=0.5),
                          mask_memory=memory)


def test_the_mask_remembers_earlier_step_ends_points_in_the_robots_frame():
    """A wall seen ahead-left from one pose lies behind-left after a step east, where the
    laser does not look: the remembered points still mask the heading towards it."""
    angles = np.radians(np.arange(-90.0, 90.5, 1.0))
    far = np.full(angles.size, np.inf)
    wall = far.copy()
    wall[(angles > np.radians(20)) & (angles < np.radians(80))] = 0.7  # ahead-left
    before, after = (1.0, 1.0, 0.0), (1.5, 1.0, 0.0)  # a step east, facing east
    for memory, blocked in ((0, False), (1, True), (3, True)):
        st = _stepper(memory)
        assert st.mask(before, 1.0, wall, angles)[2] == 0  # north blocked where seen
        mask = st.mask(after, 2.0, far, angles)
        assert (mask[3] == 0) == blocked, memory  # north-west: behind-left now
        assert mask[0] == 1  # east stays open
    # asked twice at one time: the earlier step end once, not this one as earlier
    st = _stepper(1)
    st.mask(before, 1.0, wall, angles)
    first = st.mask(after, 2.0, far, angles)
    assert np.array_equal(st.mask(after, 2.0, far, angles), first)
    # one step end only: two steps later the wall's points are forgotten
    st.mask(after, 3.0, far, angles)
    assert st.mask(after, 4.0, far, angles)[3] == 1


def test_the_masks_memory_is_forgotten_at_a_reset_and_when_the_clock_goes_back():
    angles = np.radians(np.arange(-90.0, 90.5, 1.0))
    far = np.full(angles.size, np.inf)
    wall = far.copy()
    wall[(angles > np.radians(20)) & (angles < np.radians(80))] = 0.7
    before, after = (1.0, 1.0, 0.0), (1.5, 1.0, 0.0)
    for forget in ('reset', 'clear', 'clock'):
        st = _stepper(2)
        st.mask(before, 5.0, wall, angles)
        if forget == 'clear':
            st.clear_sonar()
        t = 1.0 if forget == 'clock' else 6.0
        assert st.mask(after, t, far, angles, recent=forget != 'reset')[3] == 1, forget
    with pytest.raises(ValueError, match='mask_memory'):
        _stepper(-1)
    with pytest.raises(ValueError, match='mask_memory'):
        NavigationEnv('s1', mask_memory=1.5)


@pytest.mark.parametrize('start, first, second', [
    ((8.487, 4.769, math.pi / 2), 2, 7), ((2.39, 5.896, -math.pi / 4), 0, 6)])
def test_the_masks_memory_foresees_a_collision_behind_the_robot(start, first, second):
    """In S2, one step on: the heading 135 degrees off the robot's facing looks clear to
    the laser and the sonar window, and stops short when taken; the laser's points of the
    step before show its way blocked."""
    masks = {}
    for memory in (0, 1):
        env = NavigationEnv('s2', mask_memory=memory)
        env.reset(options={'pose': start})
        _, r, _, _, info = env.step(first)
        assert r == -1.0
        masks[memory] = info['action_mask']
        assert env.step(second)[1] == -100.0  # the step collides either way
    assert masks[0][second] == 1 and masks[1][second] == 0
    assert np.all(masks[1] <= masks[0])  # the memory only adds points


@pytest.mark.parametrize('kwargs, name', [
    ({'sonar_per_period': 0}, 'sonar_per_period'), ({'sonar_per_period': 17}, 'sonar_per_period'),
    ({'sonar_per_period': 2.5}, 'sonar_per_period'),
    ({'mask_sonar_window': -0.1}, 'mask_sonar_window'),
    ({'mask_sonar_window': float('nan')}, 'mask_sonar_window'),
    ({'reset_ring': 'yes'}, 'reset_ring')])
def test_bad_sensing_parameters_are_refused_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        NavigationEnv('s1', **kwargs)
