"""Laser scans checked against their own stream before the robot acts on them, ROS-free.

A scan that does not fit the stream is dropped rather than acted on: acted on, a scan from
another clock times a step out (a -100 collision) and one with other angles sees walls
where there are none. The first scan fixes the stream's geometry (beam count, first angle,
angle increment, range limits); a later one with other geometry is dropped, as is one whose
stamp is more than ``max_clock_gap`` seconds from the pose's (another clock, or a second
publisher). Single readings that REP 117 does not allow (finite and negative, or finite
and below ``range_min``) carry no information and become NaN, which the controller and the
action mask ignore; ``-inf`` (too close to measure) and ``+inf`` (no return) stay.
"""

from __future__ import annotations

import math

import numpy as np


class ScanCheck:
    """Checks a laser scan stream.

    :param max_clock_gap: seconds a scan's stamp may lie from the latest pose's stamp.
    :param angle_tol: radians two scans' angles may differ by and count as the same.
    """

    def __init__(self, max_clock_gap=1.0, angle_tol=1e-6):
        self.max_clock_gap = float(max_clock_gap)
        self.angle_tol = float(angle_tol)
        self.geometry = None  # (beams, angle_min, angle_increment, range_min, range_max)
        self.dropped = 0
        self.cleaned = 0

    def check(self, ranges, angle_min, angle_increment, range_min, range_max, stamp,
              pose_stamp=None):
        """:return: ``(ranges, None)`` with the ranges to act on (float array, readings
        REP 117 does not allow set to NaN), or ``(None, why)`` for a scan to drop, ``why``
        naming what was wrong."""
        r = np.asarray(ranges, dtype=float)
        geometry = (r.size, float(angle_min), float(angle_increment), float(range_min),
                    float(range_max))
        if not all(math.isfinite(v) for v in geometry[1:3]) or r.size == 0:
            return self._drop(f'a scan with {r.size} beams from angle {angle_min} by '
                              f'{angle_increment} rad cannot be placed')
        if not math.isfinite(stamp):
            return self._drop(f'scan stamp {stamp} is not a time')
        if pose_stamp is not None and abs(stamp - pose_stamp) > self.max_clock_gap:
            return self._drop(f'scan stamped {stamp:.3f} s, {abs(stamp - pose_stamp):.3f} s '
                              f'from the pose ({pose_stamp:.3f} s): another clock or another '
                              f'publisher on scan?')
        if self.geometry is None:
            self.geometry = geometry
        elif geometry != self.geometry:
            diff = self._differs(geometry)
            if diff:
                return self._drop(f'scan geometry changed: {diff} (the stream started with '
                                  f'{self._describe(self.geometry)})')
        bad = np.isfinite(r) & ((r < 0) | (r < geometry[3]))
        if bad.any():
            r = r.copy()
            r[bad] = np.nan
            self.cleaned += int(bad.sum())
        return r, None

    def _differs(self, g):
        names = ('beams', 'angle_min', 'angle_increment', 'range_min', 'range_max')
        out = []
        for name, new, old in zip(names, g, self.geometry):
            same = new == old if name == 'beams' else (
                abs(new - old) <= self.angle_tol or (math.isinf(new) and new == old))
            if not same:
                out.append(f'{name} {new} instead of {old}')
        return ', '.join(out)

    @staticmethod
    def _describe(g):
        return (f'{g[0]} beams from {g[1]:.4f} rad by {g[2]:.5f} rad, ranges {g[3]} to '
                f'{g[4]} m')

    def _drop(self, why):
        self.dropped += 1
        return None, why
