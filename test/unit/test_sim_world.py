import math
import os

import numpy as np
import pytest
from sim_bridge.maps import FREE, OCCUPIED, OccupancyMap, load_map_yaml, load_task
from sim_bridge.planning import clearance, compass_steps_to_goal, start_cells
from sim_bridge.sensors import LaserSpec, RayCaster, SonarSpec
from sim_bridge.world import OdometryNoise, World, merged_rectangles

MAPS = os.path.join(os.path.dirname(__file__), '..', '..', 'maps')


def box_map(width=6.0, height=4.0, res=0.05):
    """A closed box: walls one cell thick along the border, free inside."""
    w, h = int(round(width / res)), int(round(height / res))
    data = np.full((h, w), FREE, dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = OCCUPIED
    return OccupancyMap(data, res, (0.0, 0.0, 0.0))


@pytest.mark.parametrize('world', ['s1', 's2'])
def test_every_start_reaches_the_goal_within_100_compass_steps(world):
    task = load_task(os.path.join(MAPS, f'{world}_task.yaml'))
    occ = load_map_yaml(task.map_yaml)
    clear = clearance(occ)
    starts = start_cells(occ, task, spacing=1.0, clear=clear)
    assert len(starts) > 80
    for s in starts:
        steps = compass_steps_to_goal(occ, s, task.landmark, task.goal_radius, clear=clear)
        assert steps is not None and steps <= 100, (world, s)
    # the landmark box is drawn in the map
    assert not occ.is_free(*task.landmark)


def test_merged_rectangles_cover_exactly_the_blocked_cells():
    rng = np.random.default_rng(0)
    blocked = rng.random((30, 40)) < 0.3
    cover = np.zeros_like(blocked)
    for r0, c0, r1, c1 in merged_rectangles(blocked):
        assert not cover[r0:r1, c0:c1].any()  # no overlaps
        cover[r0:r1, c0:c1] = True
    assert np.array_equal(cover, blocked)
    s1 = load_map_yaml(os.path.join(MAPS, 's1.yaml'))
    assert len(merged_rectangles(s1.occupied)) < 200


def test_laser_and_sonar_ranges_in_a_box():
    # inner faces of the box walls: x = 0.05 and 5.95, y = 0.05 and 3.95
    w = World(box_map(), laser=LaserSpec(offset=0.0), sonar=SonarSpec(ring_radius=0.0,
                                                                      rays_per_cone=1))
    w.reset((2.0, 1.5, 0.0))
    r = w.laser()
    assert r.shape == (181,)
    tol = 0.05
    assert r[90] == pytest.approx(5.95 - 2.0, abs=tol)  # ahead
    assert r[0] == pytest.approx(1.5 - 0.05, abs=tol)  # right (-90 deg)
    assert r[180] == pytest.approx(3.95 - 1.5, abs=tol)  # left (+90 deg)
    a = np.radians(45.0)
    assert r[135] == pytest.approx(min((5.95 - 2.0) / math.cos(a), (3.95 - 1.5) / math.sin(a)),
                                   abs=tol * 1.5)
    s = w.sonar()
    assert s.shape == (16,)
    assert s[0] == pytest.approx(2.45, abs=tol)  # +90: left wall, 2.45 m
    assert s[3] == pytest.approx(3.95 / math.cos(np.radians(10)), abs=0.1)  # +10 deg
    # beyond 5 m the sonar reads +inf (REP 117); laser range limit too
    w2 = World(box_map(12.0, 12.0), laser=LaserSpec(range_max=4.0))
    w2.reset((1.0, 6.0, 0.0))
    assert np.isposinf(w2.laser()[90])
    assert np.isposinf(w2.sonar()[3])


@pytest.mark.parametrize('world', ['s1', 's2'])
def test_ray_casting_in_runs_gives_the_ranges_of_one_full_march(world):
    occ = load_map_yaml(os.path.join(MAPS, f'{world}.yaml'))
    caster = RayCaster(occ)
    w = World(occ, seed=3)
    rng = np.random.default_rng(0)
    hits = misses = 0
    for _ in range(20):
        x, y, _ = w.random_free_pose()
        origins = np.repeat([[x, y]], 181, axis=0)
        angles = rng.uniform(-np.pi, np.pi, 181)
        for max_range in (2.0, 8.0):
            whole = caster.cast(origins, angles, max_range, chunk=10_000)
            hits, misses = hits + np.isfinite(whole).sum(), misses + np.isinf(whole).sum()
            for chunk in (1, 7, 64):
                np.testing.assert_array_equal(
                    caster.cast(origins, angles, max_range, chunk=chunk), whole)
    assert hits > 1000 and misses > 100  # both kinds of ray end were compared


def test_a_subset_of_sonar_transducers_reads_as_in_the_whole_ring():
    w = World(box_map())
    w.reset((2.0, 1.5, 0.7))
    ring = w.sonar()
    assert len(set(np.round(ring, 3))) > 4  # the cones see different walls
    for only in ([0], [3, 0, 15], [7, 8, 9, 10]):
        np.testing.assert_array_equal(w.sonar(only=only), ring[only])


def test_a_constant_command_drives_the_expected_arc():
    w = World(box_map(12.0, 12.0))
    w.reset((6.0, 4.0, 0.0))
    v, om = 0.5, 0.5
    w.command(v, om)
    w.step(1.0)  # let the speed ramp up
    pts = []
    for _ in range(40):
        w.step(0.1)
        pts.append(w.pose[:2].copy())
    pts = np.array(pts)
    # fit a circle: all points at one distance from a centre, radius v / omega
    A = np.c_[2 * pts, np.ones(len(pts))]
    sol, *_ = np.linalg.lstsq(A, (pts ** 2).sum(1), rcond=None)
    cx, cy = sol[:2]
    radius = math.sqrt(sol[2] + cx * cx + cy * cy)
    assert radius == pytest.approx(v / om, rel=0.01)
    assert np.ptp(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)) < 0.01
    assert w.vel == pytest.approx((v, om))


def test_at_top_speed_the_robot_stops_at_the_wall_within_v_dt():
    w = World(box_map(12.0, 4.0), physics_dt=0.01)
    w.reset((4.0, 2.0, 0.0))
    w.command(10.0, 0.0)  # clipped to 0.75 m/s
    hit = False
    for _ in range(1500):
        hit |= w.step()
    assert hit
    front = w.pose[0] + w.robot.length / 2
    face = 12.0 - 0.05
    assert front <= face + w.robot.max_speed * w.physics_dt
    assert front > face - 0.02  # it did get there
    assert abs(w.pose[1] - 2.0) < 1e-6


def test_ten_thousand_resets_land_on_free_space_only():
    occ = load_map_yaml(os.path.join(MAPS, 's1.yaml'))
    w = World(occ, seed=3)
    clear = w.clear
    for _ in range(10000):
        x, y, _ = w.reset()
        row, col = occ.world_to_cell(x, y)
        assert clear[row, col] > w.robot.radius
    # the footprint overlaps no wall
    assert not w.space.shape_query(w.shape)


def test_random_poses_keep_the_clearance_asked_for():
    occ = load_map_yaml(os.path.join(MAPS, 's1.yaml'))
    w = World(occ, seed=4)
    near = 0
    for _ in range(2000):
        x, y, _ = w.reset(clearance=0.8)
        assert w.clear[occ.world_to_cell(x, y)] > 0.8
        x, y, _ = w.reset()
        near += w.clear[occ.world_to_cell(x, y)] <= 0.8
    assert near > 50  # without it, poses that close are common
    with pytest.raises(ValueError, match='50.0 m of clearance'):
        w.random_free_pose(clearance=50.0, attempts=100)


def test_bad_poses_and_commands_are_refused_and_the_robot_is_untouched():
    w = World(box_map())
    w.reset((2.0, 2.0, 0.0))
    for pose in [(0.1, 0.1, 0.0), (50.0, 2.0, 0.0), (np.nan, 2.0, 0.0)]:
        with pytest.raises(ValueError):
            w.reset(pose)
    assert w.pose[:2] == pytest.approx([2.0, 2.0])
    with pytest.raises(ValueError, match='finite'):
        w.command(np.inf, 0.0)


def test_same_seed_same_run_and_odometry_drift():
    def run(seed, noise):
        w = World(load_map_yaml(os.path.join(MAPS, 's1.yaml')), seed=seed,
                  odometry_noise=noise)
        out = []
        for _ in range(3):
            w.reset()
            w.command(0.5, 0.3)
            w.step(2.0)
            out.append(np.r_[w.pose, w.odom_pose])
        return np.array(out)

    a, b = run(5, OdometryNoise()), run(5, OdometryNoise())
    assert np.array_equal(a, b)
    assert not np.array_equal(a, run(6, OdometryNoise()))
    assert np.allclose(a[:, :2], a[:, 3:5], atol=1e-9)  # no drift: odometry = truth
    drift = run(5, OdometryNoise(0.05, 0.05))
    assert not np.allclose(drift[:, :2], drift[:, 3:5], atol=1e-3)


def test_navigation_environment_api_and_seeding():
    from gymnasium.utils.env_checker import check_env
    from rvmtd_ros.nav_env import NavigationEnv

    check_env(NavigationEnv('s1', max_steps=5), skip_render_check=True)

    def rollout(seed, env=None):
        # a fresh environment: the sonar ring's firing order runs on across resets
        env = env or NavigationEnv('s1', max_steps=5)
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in (0, 2, 4, 6, 1):
            obs, r, term, trunc, info = env.step(a)
            out.append(obs)
            if term or trunc:
                break
        return np.array(out)

    env = NavigationEnv('s1', max_steps=5)
    a = rollout(3, env)
    t = env.world.time
    assert np.array_equal(a, rollout(3))
    assert not np.array_equal(a, rollout(4))
    rollout(3, env)
    assert env.world.time > t  # the world's clock never goes back across resets
    obs, _ = env.reset(options={'pose': (3.0, 5.0, 0.0)})
    assert obs == pytest.approx([3.0, 5.0])
