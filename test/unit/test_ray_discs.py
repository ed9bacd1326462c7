"""Exact ray-disc ranges: other robots as the laser and sonar see them in a shared world."""

import math

import numpy as np
import pytest
from sim_bridge.maps import FREE, OCCUPIED, OccupancyMap
from sim_bridge.sensors import LaserSpec, RayCaster, SonarSpec, ray_disc_distances


def box_map(width=6.0, height=4.0, res=0.05):
    """A closed box: walls one cell thick along the border, free inside."""
    w, h = int(round(width / res)), int(round(height / res))
    data = np.full((h, w), FREE, dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = OCCUPIED
    return OccupancyMap(data, res, (0.0, 0.0, 0.0))


@pytest.mark.parametrize('d, r', [(2.0, 0.3), (0.5, 0.1), (7.25, 1.5)])
def test_a_ray_towards_a_disc_reads_the_distance_to_its_near_side(d, r):
    # from the origin along +x towards the disc of radius r at (d, 0): d - r
    got = ray_disc_distances([[0.0, 0.0]], [0.0], [[d, 0.0]], [r])
    assert got == pytest.approx([d - r], abs=1e-12)


def test_off_centre_hits_misses_behind_and_inside():
    d, r = 3.0, 0.5
    h = np.array([0.0, 0.2, 0.49, 0.51, -0.3])  # the disc's centre off the ray's line
    got = np.array([ray_disc_distances([[0.0, 0.0]], [0.0], [[d, hk]], r)[0] for hk in h])
    chord = d - np.sqrt(np.maximum(r * r - h * h, 0.0))
    assert got[[0, 1, 2, 4]] == pytest.approx(chord[[0, 1, 2, 4]], abs=1e-12)
    assert np.isposinf(got[3])  # passes beside it
    assert np.isposinf(ray_disc_distances([[0.0, 0.0]], [math.pi], [[d, 0.0]], r))  # behind
    assert ray_disc_distances([[2.8, 0.1]], [1.0], [[d, 0.0]], r) == [0.0]  # inside: 0
    assert np.isposinf(ray_disc_distances([[0.0, 0.0]], [0.0], np.zeros((0, 2)), r))  # none


def test_many_rays_and_discs_give_the_nearest_as_a_fine_march_finds_it():
    rng = np.random.default_rng(4)
    origins = rng.uniform(-1, 1, (200, 2))
    angles = rng.uniform(-math.pi, math.pi, 200)
    centres = rng.uniform(-5, 5, (6, 2))
    radii = rng.uniform(0.2, 0.8, 6)
    keep = (np.hypot(origins[:, None, 0] - centres[None, :, 0],
                     origins[:, None, 1] - centres[None, :, 1]) > radii + 1e-3).all(axis=1)
    origins, angles = origins[keep], angles[keep]
    got = ray_disc_distances(origins, angles, centres, radii)
    t = np.arange(0.0, 15.0, 1e-4)
    hits = 0
    for o, a, g in zip(origins, angles, got):
        px, py = o[0] + t * math.cos(a), o[1] + t * math.sin(a)
        inside = ((px[:, None] - centres[:, 0]) ** 2 + (py[:, None] - centres[:, 1]) ** 2
                  <= radii ** 2).any(axis=1)
        if inside.any():
            hits += 1
            assert g == pytest.approx(t[inside.argmax()], abs=2e-4)
        else:
            assert np.isposinf(g)
    assert 20 < hits < len(got)  # both kinds met


def test_the_laser_and_sonar_read_a_disc_where_it_is_nearer_than_the_wall():
    caster = RayCaster(box_map(), 8.0)
    laser = LaserSpec(offset=0.02, range_max=8.0)
    pose = (2.0, 2.0, 0.0)
    discs = (np.array([[3.5, 2.0]]), np.array([0.33]))
    alone = caster.laser(pose, laser)
    seen = caster.laser(pose, laser, discs=discs)
    assert seen[90] == pytest.approx(3.5 - 0.33 - 2.02, abs=1e-12)  # ahead: the disc, exactly
    assert alone[90] == pytest.approx(5.95 - 2.02, abs=0.05)  # the wall behind it otherwise
    blocked = seen < alone
    assert blocked.sum() > 5 and np.array_equal(seen[~blocked], alone[~blocked])
    # a part scan, cast only so far, reads the same within its range and +inf beyond
    part = caster.laser(pose, laser, max_range=1.0, beams=[90], discs=discs)
    assert np.isposinf(part[0])
    part = caster.laser(pose, laser, max_range=1.5, beams=[89, 90], discs=discs)
    assert np.array_equal(part, seen[[89, 90]])
    sonar = SonarSpec(ring_radius=0.2, rays_per_cone=1)
    s_alone, s_seen = caster.sonar(pose, sonar), caster.sonar(pose, sonar, discs=discs)
    ahead = [3, 4]  # +10 and -10 degrees
    for k in ahead:
        a = math.radians(sonar.bearings_deg[k])
        o = np.array([[2.0 + 0.2 * math.cos(a), 2.0 + 0.2 * math.sin(a)]])
        assert s_seen[k] == pytest.approx(ray_disc_distances(o, [a], *discs)[0], abs=1e-12)
        assert s_seen[k] < s_alone[k]
    others = [k for k in range(16) if k not in ahead]
    assert np.array_equal(s_seen[others], s_alone[others])
