"""Several robots in one world (SharedWorld): obstacles to each other in contact, sensing and
resets; alone in it, a robot moves as in a world of its own."""

import itertools
import math

import numpy as np
import pytest
from sim_bridge.maps import FREE, OCCUPIED, OccupancyMap
from sim_bridge.sensors import LaserSpec, SonarSpec
from sim_bridge.world import OdometryNoise, RobotSpec, SharedWorld, World

R = RobotSpec().radius


def box_map(width=8.0, height=4.0, res=0.05):
    """A closed box: walls one cell thick along the border, free inside."""
    w, h = int(round(width / res)), int(round(height / res))
    data = np.full((h, w), FREE, dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = OCCUPIED
    return OccupancyMap(data, res, (0.0, 0.0, 0.0))


def _centre_distances(shared):
    xy = [w.pose[:2] for w in shared.worlds]
    return [float(np.hypot(*(a - b))) for a, b in itertools.combinations(xy, 2)]


def test_a_lone_robot_of_a_shared_world_moves_and_senses_as_in_a_world_of_its_own():
    occ = box_map()
    kw = dict(laser=LaserSpec(noise_std=0.01), sonar=SonarSpec(noise_std=0.02),
              odometry_noise=OdometryNoise(0.05, 0.05))
    alone, shared = World(occ, seed=3, **kw), SharedWorld(occ, 1, seeds=[3], **kw)
    mine = shared.worlds[0]
    assert np.array_equal(alone.pose, mine.pose)
    for w in (alone, mine):
        w.reset(region=(1.0, 1.0, 7.0, 3.0), clearance=0.6)
    touched = 0
    for k in range(60):  # turning, then into the east wall and along it
        v, om = (0.75, 0.0) if k > 5 else (0.2, 1.0)
        alone.command(v, om)
        mine.command(v, om)
        a, b = alone.step(0.1), shared.step(0.1)
        assert [a] == b and a == mine.collided
        touched += a
        assert np.array_equal(alone.pose, mine.pose)
        assert np.array_equal(alone.odom_pose, mine.odom_pose)
        assert alone.time == mine.time == shared.time
        assert np.array_equal(alone.laser(), mine.laser())
        assert np.array_equal(alone.fire_sonar(4)[1], mine.fire_sonar(4)[1])
    assert touched > 3  # the wall was met


def _three(occ=None):
    shared = SharedWorld(occ or box_map(), 3, seeds=[0, 1, 2],
                         laser=LaserSpec(offset=0.02, range_max=8.0))
    a, b, c = shared.worlds
    a.reset((2.0, 2.0, 0.0))
    b.reset((4.0, 2.0, 1.0))
    c.reset((6.5, 2.0, 0.0))
    return shared, a, b, c


def test_each_robot_sees_the_others_discs_where_they_are_now():
    shared, a, b, c = _three()
    scan = a.laser()
    assert scan[90] == pytest.approx(4.0 - R - 2.02, abs=1e-9)  # b's disc, exactly
    ahead = a.sonar()[[3, 4]]
    assert (ahead < 4.0 - R - 2.0 + 0.05).all()
    # c, behind b, reads b ahead of it? no: c faces +x, b is behind it; c reads the wall
    assert c.laser()[90] == pytest.approx(7.95 - 6.52, abs=0.05)
    assert c.laser()[0] == pytest.approx(2.0 - 0.05, abs=0.05)  # right: the south wall
    b.reset((4.0, 3.3, 1.0))  # b moves off the line: a sees through to c
    assert a.laser()[90] == pytest.approx(6.5 - R - 2.02, abs=1e-9)
    c.reset((6.5, 1.0, 0.0))  # and c too: a sees the wall
    assert a.laser()[90] == pytest.approx(7.95 - 2.02, abs=0.05)


def test_robots_that_drive_into_each_other_collide_and_do_not_overlap():
    shared, a, b, c = _three()
    b.reset((3.5, 2.0, math.pi))  # a and b face each other, 0.83 m between their discs
    c.reset((6.5, 1.0, -math.pi / 2))
    flags = []
    for _ in range(30):
        a.command(0.5, 0.0)
        b.command(0.5, 0.0)
        flags.append(shared.step(0.1))
        assert _centre_distances(shared)[0] > 2 * R - 0.01  # a-b: never overlapping
    assert any(f[0] for f in flags) and any(f[1] for f in flags)
    first = next(i for i, f in enumerate(flags) if f[0])
    assert flags[first][1]  # both at once: a contact is a collision for each robot in it
    assert 0.5 < first * 0.1 < 1.5  # when their discs meet
    assert not any(f[2] for f in flags)  # c, standing apart, touched nothing
    # a wall touch is still the toucher's alone
    flags = []
    a.command(-0.3, 0.0)  # a and b back off
    b.command(-0.3, 0.0)
    for _ in range(20):
        c.command(0.5, 0.0)  # c faces the south wall, 0.75 m off
        flags.append(shared.step(0.1))
    assert any(f[2] for f in flags)
    assert not any(f[0] or f[1] for f in flags[-10:])  # a and b apart, touching nothing


def test_stepping_one_robot_of_a_shared_world_steps_them_all():
    shared, a, b, c = _three()
    for w in shared.worlds:
        w.command(0.3, 0.0)
    t = shared.time
    assert b.step(0.1) is False
    assert a.time == b.time == c.time == pytest.approx(t + 0.1)
    assert a.pose[0] > 2.0 and c.pose[0] > 6.5


def test_resets_keep_every_robot_clear_of_the_others():
    shared = SharedWorld(box_map(), 5, seeds=range(5))
    gaps = []
    for k in range(100):
        w = shared.worlds[k % 5]
        w.reset(region=(0.5, 0.5, 5.0, 3.5), clearance=0.6)
        x, y = w.pose[:2]
        others = [o.pose[:2] for o in shared.worlds if o is not w]
        gaps.append(min(np.hypot(x - ox, y - oy) for ox, oy in others) - R)
        assert min(_centre_distances(shared)) > 2 * R
    assert min(gaps) >= 0.6  # the reset clearance, from the other robots' discs too
    assert min(gaps) < 0.8  # and they are drawn close enough for that to matter


def test_a_pose_on_another_robot_or_none_free_is_refused_clearly():
    shared, a, b, c = _three()
    with pytest.raises(ValueError, match=r'overlaps the robot at \(4.000, 2.000\).*0.666 m'):
        a.reset((4.3, 2.1, 0.0))
    assert np.allclose(a.pose, (2.0, 2.0, 0.0))  # not moved
    with pytest.raises(ValueError, match='clear of the other 2 robots'):
        a.reset(region=(3.8, 1.8, 4.2, 2.2), clearance=0.6)  # all of it on b
    with pytest.raises(ValueError, match='no free space fits another robot beside the 1'):
        SharedWorld(box_map(1.2, 1.2), 2)  # room for one robot only
    with pytest.raises(ValueError, match='robots must be an integer >= 1'):
        SharedWorld(box_map(), 0)
    with pytest.raises(ValueError, match=r'seeds: one per robot \(2\), got 3'):
        SharedWorld(box_map(), 2, seeds=[0, 1, 2])


def test_the_robots_start_apart_robot_0_where_a_lone_robot_starts():
    occ = box_map()
    shared = SharedWorld(occ, 4, seeds=[7, 8, 9, 10])
    assert np.array_equal(shared.worlds[0].pose, World(occ, seed=7).pose)
    assert min(_centre_distances(shared)) > 2 * R
    assert shared.worlds[0].caster is shared.worlds[3].caster  # one ray caster
