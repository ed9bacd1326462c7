"""The simulator's fast paths give what the straightforward ones give, bit for bit.

The oracle for the core is its previous implementation, kept as the benches' baseline in
``bench/sim_baseline.py``; for the headless environment's part casts, the environment
casting full scans.
"""

import math
import os
import sys

import numpy as np
import pytest
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.task import (
    HeadingController,
    SonarReadings,
    blocked_headings,
    mask_range,
    obstacle_range,
)
from sim_bridge.sensors import LaserSpec, RayCaster, SonarSpec
from sim_bridge.world import OdometryNoise, World, wrap_angle
from sim_bridge.worlds import load_world

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', 'bench'))
import sim_baseline  # noqa: E402


@pytest.mark.parametrize('noise', [OdometryNoise(), OdometryNoise(0.05, 0.1)])
def test_world_moves_and_senses_as_the_baseline_bit_for_bit(noise):
    occ, _ = load_world('s1', need_task=True)
    kw = dict(seed=4, odometry_noise=noise,
              laser=LaserSpec(range_max=8.0, noise_std=0.01 if noise.angle_std else 0.0))
    # the baseline predates reset_ring: fire_sonar fires what it is asked after a reset too
    old, new = sim_baseline.World(occ, **kw), World(occ, reset_ring=False, **kw)
    rng = np.random.default_rng(0)
    touched = 0
    for _ in range(4):
        pose = old.random_free_pose(rng=rng)
        old.reset(pose=pose)
        new.reset(pose=pose)
        for k in range(60):
            v, w = (0.75, 0.0) if k % 5 == 0 else (rng.uniform(-1, 1), rng.uniform(-2, 2))
            old.command(v, w)
            new.command(v, w)
            hit = old.step(0.1)
            assert new.step(0.1) == hit
            touched += hit
            assert new.time == old.time and new.vel == old.vel
            assert np.array_equal(new.pose, old.pose)
            assert np.array_equal(new.odom_pose, old.odom_pose)
            assert new.body.velocity == old.body.velocity  # what the next step starts from
            assert new.body.angular_velocity == old.body.angular_velocity
            if k % 4 == 0:
                assert np.array_equal(new.laser(), old.laser())
                assert np.array_equal(new.fire_sonar(4)[1], old.fire_sonar(4)[1])
    assert touched > 5  # the walls were hit: contacts are covered too


@pytest.mark.parametrize('world', ['s1', 's2'])
def test_casts_give_the_baseline_march_exactly(world):
    occ, _ = load_world(world, need_task=True)
    old, new = sim_baseline.RayCaster(occ), RayCaster(occ)
    rng = np.random.default_rng(5)
    x1, y1 = occ.width * occ.resolution, occ.height * occ.resolution
    hits = 0
    for _ in range(60):
        n = int(rng.choice([3, 20, 181]))
        origins = rng.uniform(occ.origin[:2], np.add(occ.origin[:2], (x1, y1)), (n, 2))
        angles = rng.uniform(-4.0, 4.0, n)
        max_range = float(rng.choice([0.5, 1.3, 5.0, 8.0, 32.767]))
        want = old.cast(origins, angles, max_range)
        hits += np.isfinite(want).sum()
        for chunk in (1, 7, 64):
            assert np.array_equal(new.cast(origins, angles, max_range, chunk=chunk), want)
    assert hits > 1000


def test_part_scans_read_as_the_full_scan_within_their_range():
    occ, _ = load_world('s1', need_task=True)
    w = World(occ, seed=1)
    rng = np.random.default_rng(2)
    beams = np.array([3, 50, 90, 91, 177])
    cut = kept = 0
    for _ in range(40):
        w.reset()
        full, sonar = w.laser(), w.sonar()
        reach = rng.uniform(0.3, 3.0)
        near = np.where(full <= reach, full, np.inf)
        assert np.array_equal(w.laser(max_range=reach), near)
        assert np.array_equal(w.laser(beams=beams), full[beams])
        assert np.array_equal(w.laser(max_range=reach, beams=beams), near[beams])
        assert np.array_equal(w.sonar(max_range=reach), np.where(sonar <= reach, sonar, np.inf))
        kept += np.isfinite(near).sum()
        cut += (np.isposinf(near) & np.isfinite(full)).sum()
    assert kept > 100 and cut > 100  # both sides of the range were read


def _run(env, actions):
    out = [env.reset(seed=5)]
    for a in actions:
        out.append(env.step(int(a)))
    return out


@pytest.mark.parametrize('sonar_per_period', [4, 16])
def test_headless_env_decides_as_with_full_scans(sonar_per_period):
    actions = np.random.default_rng(3).integers(0, 8, 40)
    fast = NavigationEnv('s1', sonar_per_period=sonar_per_period, seed=0)
    full = NavigationEnv('s1', sonar_per_period=sonar_per_period, seed=0)
    full._parts = lambda: None  # the full laser scan, full sonar range
    full._sonar_reach = lambda: None
    a, b = _run(fast, actions), _run(full, actions)
    assert np.array_equal(a[0][0], b[0][0])
    np.testing.assert_array_equal(a[0][1]['action_mask'], b[0][1]['action_mask'])
    labels = set()
    for sa, sb in zip(a[1:], b[1:]):
        assert np.array_equal(sa[0], sb[0]) and sa[1:4] == sb[1:4]
        assert sa[4].keys() == sb[4].keys()
        for k in sa[4]:
            np.testing.assert_array_equal(sa[4][k], sb[4][k])
        labels.add(sa[4].get('outcome'))
        if sa[2] or sa[3]:
            a.append(fast.reset())  # keep both in step
            b.append(full.reset())
    assert 'collision' in labels  # obstacles were seen and stopped steps
    assert fast.world.time == full.world.time


def test_ranges_bound_what_the_checks_read():
    cfg = HeadingController().cfg
    ctl = HeadingController()
    limit = obstacle_range(cfg)
    angles = np.zeros(3)
    assert ctl.obstacle_ahead(np.array([np.inf, limit * 0.99, np.nan]), angles)
    assert not ctl.obstacle_ahead(np.array([np.inf, limit, np.nan]), angles)
    # a point just beyond mask_range blocks no heading, one well inside blocks some
    for yaw in np.linspace(-math.pi, math.pi, 9):
        for b in np.linspace(-math.pi, math.pi, 33):
            far = (mask_range(cfg) + 1e-6) * np.array([[math.cos(b), math.sin(b)]])
            assert not blocked_headings(far, yaw, cfg).any()
    assert blocked_headings(np.array([[0.6, 0.0]]), 0.0, cfg).any()


def test_obstacle_check_matches_its_definition():
    ctl = HeadingController()
    cfg = ctl.cfg
    limit = cfg.robot_front + cfg.safety_distance
    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(1, 12))
        r = rng.uniform(0.0, 1.5, n)
        r[rng.random(n) < 0.2] = np.nan
        r[rng.random(n) < 0.1] = np.inf
        r[rng.random(n) < 0.05] = -np.inf
        a = rng.uniform(-4, 4, n)
        ahead = np.abs(wrap_angle(a)) <= cfg.ahead_half_angle
        rr = r[ahead]
        rr = rr[~np.isnan(rr)]
        want = bool(np.any(np.isneginf(rr)) or np.any(rr[np.isfinite(rr)] < limit))
        assert ctl.obstacle_ahead(r, a) == want
        assert ctl.obstacle_ahead(None, None, r, a) == want


def test_sonar_selections_match_stamped():
    s = SonarReadings()
    rng = np.random.default_rng(1)
    stamps = np.round(rng.uniform(0, 2, 40), 1)
    for i, st in zip(rng.integers(0, 16, 40), stamps):
        s.record(i, st, rng.uniform(0.1, 5))
    for t in (0.0, 0.5, 1.0, 1.3, 2.0):
        for t0 in (-1.0, 0.4, 0.9):
            got, want = s.between(t0, t), s.stamped(lambda st, t0=t0, t=t: t0 < st <= t)
            assert all(np.array_equal(g, w) for g, w in zip(got, want))
        got, want = s.at(t), s.stamped(lambda st, t=t: st == t)
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
        got = s.within(t, 0.45)
        want = s.stamped(lambda st, t=t: t - 0.45 - 1e-9 <= st <= t + 1e-9)
        assert all(np.array_equal(g, w) for g, w in zip(got, want))
    assert SonarReadings().between(0.0, 1.0)[0].size == 0


def test_sonar_spec_noise_keeps_full_casts():
    env = NavigationEnv('s1', sonar=SonarSpec(noise_std=0.01), laser=LaserSpec(noise_std=0.01))
    assert env._parts() is None and env._sonar_reach() is None
    assert NavigationEnv('s1')._sonar_reach() > mask_range()
