"""Range sensors by ray marching on the occupancy grid: an LMS200-like laser, the sonar ring.

Other robots in a shared world are discs, met by an exact ray-disc intersection
(:func:`ray_disc_distances`) and read where they are nearer than the map's walls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sim_bridge.planning import clearance

# PeopleBot sonar ring: bearings in degrees (docs/DESIGN.md, "PeopleBot reference values");
# ring radius approximate.
SONAR_BEARINGS_DEG = (90, 50, 30, 10, -10, -30, -50, -90, -90, -130, -150, -170, 170, 150, 130,
                      90)
SONAR_RADIUS = 0.2
#: Transducers fired per 0.1 s control period: a real ring fires in sequence, about 4 per 100 ms.
SONAR_PER_PERIOD = 4


@dataclass(frozen=True)
class LaserSpec:
    """An LMS200-like scanner.

    :param beams: number of readings (181 over 180 degrees).
    :param fov: field of view in radians, centred ahead.
    :param range_min: metres; closer returns read ``-inf`` (REP 117).
    :param range_max: metres; no return reads ``+inf``. LMS200: 32.767.
    :param offset: mount position ahead of the robot centre, metres.
    :param noise_std: Gaussian range noise, metres (0 for none).
    """

    beams: int = 181
    fov: float = np.pi
    range_min: float = 0.02
    range_max: float = 32.767
    offset: float = 0.02
    noise_std: float = 0.0

    @property
    def angles(self):
        return np.linspace(-self.fov / 2, self.fov / 2, self.beams)


@dataclass(frozen=True)
class SonarSpec:
    """The 16-transducer sonar ring: 30 degree cones, 0.1-5 m.

    :param rays_per_cone: rays cast across each cone; the reading is their minimum.
    """

    bearings_deg: tuple = SONAR_BEARINGS_DEG
    cone: float = np.radians(30.0)
    range_min: float = 0.1
    range_max: float = 5.0
    ring_radius: float = SONAR_RADIUS
    rays_per_cone: int = 5
    noise_std: float = 0.0


class RayCaster:
    """Casts many rays at once on one occupancy map by a vectorised grid march.

    Each ray is sampled every cell width up to its range (clipped to the map's diagonal);
    the first sample in a blocking cell is the hit, reported half a cell back, so ranges are
    within about half a cell of the true distance. The map's edge is a wall: outside the
    map counts as blocked, as it does for the robot (:class:`~sim_bridge.world.World`).

    :param occ_map: a :class:`~sim_bridge.maps.OccupancyMap`.
    """

    def __init__(self, occ_map, max_range=32.767):
        self.map = occ_map
        self.max_range = float(max_range)
        self.clear = clearance(occ_map)
        self.res = occ_map.resolution
        h, w = occ_map.height, occ_map.width
        x0, y0, x1, y1 = occ_map.extent
        self._diag = float(np.hypot(x1 - x0, y1 - y0))
        # Blocked cells inside a border of blocked 'outside' cells as wide as the longest
        # ray, so sample indices never need bounds checks.
        self._pad = pad = int(np.ceil(min(max_range, self._diag) / self.res)) + 2
        grid = np.ones((h + 2 * pad, w + 2 * pad), dtype=bool)
        grid[pad:pad + h, pad:pad + w] = occ_map.occupied
        self._blocked = grid.ravel()
        self._stride = w + 2 * pad
        self._steps = {}  # reach -> sample offsets, in cells
        self._sonar_geometry = {}  # SonarSpec -> (bearings, spread)
        self._laser_angles = {}  # LaserSpec -> its beams' angles

    def cast(self, origins, angles, max_range, chunk=64):
        """Distance along each ray to the first blocking cell, ``inf`` if none within range.

        Many rays are sampled in runs, the first ``chunk`` samples long and each next one
        twice as long, and a ray stops being sampled after the run that ends it: indoors
        most rays end within a few metres. The result does not depend on ``chunk``.

        :param origins: ``(n, 2)`` ray origins; :param angles: ``(n,)`` world headings.
        :return: ``(n,)`` distances.
        """
        origins = np.asarray(origins, dtype=float)
        res = self.res
        reach = min(float(max_range), self._diag, (self._pad - 2) * res)
        steps = self._steps.get(reach)
        if steps is None:
            steps = self._steps[reach] = np.arange(0.0, reach / res + 1.0, dtype=np.float32)
        inv = 1.0 / res
        ox = ((origins[:, 0] - self.map.origin[0]) * inv + self._pad).astype(np.float32)
        oy = ((origins[:, 1] - self.map.origin[1]) * inv + self._pad).astype(np.float32)
        cos = np.cos(angles).astype(np.float32)
        sin = np.sin(angles).astype(np.float32)
        n = len(ox)
        if n * steps.size <= 4096:
            chunk = steps.size  # few rays: one run costs less than the bookkeeping
        blocked, stride = self._blocked, self._stride
        # the first run: every ray is live
        run = steps[:chunk]
        idx = (oy[:, None] + sin[:, None] * run).astype(np.int32)
        idx *= stride
        idx += (ox[:, None] + cos[:, None] * run).astype(np.int32)
        ended = blocked[idx]  # (rays, run): free False, blocked or outside True
        done = ended.any(axis=1)
        first = ended.argmax(axis=1)  # 0 where not done
        if run.size == steps.size or done.all():  # every ray ended or sampled to the end
            dist = np.maximum((first - 0.5) * res, 0.0)
            return np.where(done & (dist <= max_range), dist, np.inf)
        dist = np.full(n, np.inf)
        dist[done] = np.maximum((first[done] - 0.5) * res, 0.0)
        live = np.flatnonzero(~done)  # rays without a hit so far
        start = run.size
        chunk *= 2
        while live.size and start < steps.size:
            run = steps[start:start + chunk]
            idx = (oy[live, None] + sin[live, None] * run).astype(np.int32)
            idx *= stride
            idx += (ox[live, None] + cos[live, None] * run).astype(np.int32)
            ended = blocked[idx]
            done = ended.any(axis=1)
            first = ended[done].argmax(axis=1)
            dist[live[done]] = np.maximum((start + first - 0.5) * res, 0.0)
            live = live[~done]
            start += run.size
            chunk *= 2
        dist[dist > max_range] = np.inf
        return dist

    def laser(self, pose, spec, rng=None, max_range=None, beams=None, discs=None):
        """An LMS200-like scan from ``pose = (x, y, theta)``: ``(beams,)`` ranges, REP 117.

        :param max_range: cast only this far: readings beyond it read ``+inf``, those within
            it are the full scan's (a ray's result does not depend on how far it is cast).
        :param beams: indices of the beams to cast (their readings, in that order), or
            ``None`` for all. With noise, part scans draw other noise than the full one.
        :param discs: ``(centres (m, 2), radii (m,))`` of obstacles besides the map's (other
            robots), or ``None``: a beam reads the nearer of the wall and the discs.
        """
        x, y, th = pose
        origin = np.array([x + spec.offset * np.cos(th), y + spec.offset * np.sin(th)])
        angles = self._laser_angles.get(spec)
        if angles is None:
            angles = self._laser_angles[spec] = spec.angles
        angles = th + angles
        if beams is not None:
            angles = angles[beams]
        reach = spec.range_max if max_range is None else min(spec.range_max, max_range)
        r = self.cast(np.repeat(origin[None, :], angles.size, axis=0), angles, reach)
        if discs is not None:
            r = _nearer(r, ray_disc_distances(origin[None, :], angles, *discs), reach)
        return _finish(r, spec.range_min, spec.range_max, spec.noise_std, rng)

    def sonar(self, pose, spec, rng=None, only=None, max_range=None, discs=None):
        """Ranges of the 16 sonar cones, ``(16,)``: the nearest return across each cone;
        with ``only`` (transducer indices), those cones' alone, in that order.

        :param max_range: cast only this far: readings beyond it read ``+inf``, those within
            it are the full cast's. With noise, it draws other noise than the full one.
        :param discs: ``(centres (m, 2), radii (m,))`` of other obstacles, as for
            :meth:`laser`.
        """
        x, y, th = pose
        geometry = self._sonar_geometry.get(spec)
        if geometry is None:
            n = spec.rays_per_cone
            geometry = self._sonar_geometry[spec] = (
                np.radians(np.asarray(spec.bearings_deg, dtype=float)),
                np.linspace(-spec.cone / 2, spec.cone / 2, n) if n > 1 else np.zeros(1))
        bearings, spread = geometry
        if only is not None:
            bearings = bearings[np.asarray(only, dtype=int)]
        mounts = th + bearings
        origins = np.empty((mounts.size, 2))
        origins[:, 0] = x + spec.ring_radius * np.cos(mounts)
        origins[:, 1] = y + spec.ring_radius * np.sin(mounts)
        angles = (mounts[:, None] + spread[None, :]).ravel()
        reach = spec.range_max if max_range is None else min(spec.range_max, max_range)
        origins = np.repeat(origins, spec.rays_per_cone, axis=0)
        r = self.cast(origins, angles, reach)
        if discs is not None:
            r = _nearer(r, ray_disc_distances(origins, angles, *discs), reach)
        r = r.reshape(len(bearings), spec.rays_per_cone).min(axis=1)
        return _finish(r, spec.range_min, spec.range_max, spec.noise_std, rng)


def ray_disc_distances(origins, angles, centres, radii):
    """Distance along each ray to the nearest disc it meets ahead, exactly.

    A ray ``o + t u`` (``u`` the unit vector of its angle, ``t >= 0``) meets the disc of
    centre ``c`` and radius ``r`` where ``|o + t u - c| = r``: with ``f = o - c``,
    ``t = -f.u - sqrt((f.u)^2 - (|f|^2 - r^2))``, the nearer root, when the root is real and
    ``t >= 0``. An origin inside a disc (``|f| <= r``) reads 0.

    :param origins: ``(n, 2)`` ray origins, or ``(1, 2)`` for one shared by every ray.
    :param angles: ``(n,)`` world headings.
    :param centres: ``(m, 2)`` disc centres. :param radii: ``(m,)`` or one radius for all.
    :return: ``(n,)`` distances, ``inf`` for a ray that meets none (or for ``m = 0``).
    """
    angles = np.asarray(angles, dtype=float)
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    if centres.shape[0] == 0:
        return np.full(angles.shape, np.inf)
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    r2 = np.broadcast_to(np.asarray(radii, dtype=float) ** 2, centres.shape[:1])
    ux, uy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    fx = origins[:, 0, None] - centres[None, :, 0]  # (n or 1, m)
    fy = origins[:, 1, None] - centres[None, :, 1]
    b = fx * ux + fy * uy  # f.u, (n, m)
    q = fx * fx + fy * fy - r2  # |f|^2 - r^2: <= 0 inside the disc
    disc = b * b - q
    t = -b - np.sqrt(np.maximum(disc, 0.0))
    d = np.where((disc >= 0.0) & (t >= 0.0), t, np.inf)
    d = np.where(q <= 0.0, 0.0, d)
    return d.min(axis=1)


def _nearer(r, d, reach):
    """The nearer of the grid's ranges ``r`` and the discs' ``d``, within ``reach``."""
    d = np.where(d <= reach, d, np.inf)
    return np.minimum(r, d)


def _finish(r, range_min, range_max, noise_std, rng):
    r = r.copy()
    if noise_std and rng is not None:
        finite = np.isfinite(r)
        r[finite] += rng.normal(0.0, noise_std, finite.sum())
    r[r > range_max] = np.inf
    r[r < range_min] = -np.inf
    return r
