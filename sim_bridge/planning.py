"""Shortest compass-step paths on a map: the optimum a navigation policy is measured against.

The robot moves in the 8 compass headings, a fixed step each; a step is allowed when the
robot's disc (the footprint's circumscribed radius) stays clear of obstacles all along it.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

COMPASS = np.array([[np.cos(k * np.pi / 4), np.sin(k * np.pi / 4)] for k in range(8)])


def clearance(occ_map):
    """Distance in metres from each cell centre to the nearest blocking cell, the cells
    just outside the map's edge counting as blocking."""
    free = np.pad(~occ_map.occupied, 1, constant_values=False)
    return distance_transform_edt(free)[1:-1, 1:-1] * occ_map.resolution


_clearance_field = clearance  # for start_cells, whose argument 'clearance' hides it


def segment_clear(occ_map, clear, p0, p1, radius, samples=11):
    """Vectorised: True where the disc of ``radius`` stays clear from ``p0`` to ``p1``.

    :param p0, p1: arrays of shape ``(n, 2)``.
    """
    t = np.linspace(0.0, 1.0, samples)[None, :, None]
    pts = p0[:, None, :] + t * (p1 - p0)[:, None, :]
    row, col = occ_map.world_to_cell(pts[..., 0], pts[..., 1])
    inside = (row >= 0) & (row < occ_map.height) & (col >= 0) & (col < occ_map.width)
    ok = np.zeros(row.shape, dtype=bool)
    # a cell centre may be up to half a diagonal from the point: keep that margin
    margin = occ_map.resolution * 0.7072
    ok[inside] = clear[row[inside], col[inside]] > radius + margin
    return ok.all(axis=1)


def compass_steps_to_goal(occ_map, start, goal, goal_radius, radius=0.34, step=0.5,
                          max_steps=100, clear=None, merge=0.05):
    """Fewest compass steps from ``start`` until within ``goal_radius`` of ``goal``.

    Breadth-first over positions; positions falling in the same ``merge``-sized square are
    merged (the first to arrive is kept), so the count can exceed the continuous optimum
    by a step where two paths differ by less than ``merge``.
    :return: the number of steps, or ``None`` if unreachable within ``max_steps``.
    """
    clear = clearance(occ_map) if clear is None else clear
    goal = np.asarray(goal, dtype=float)
    frontier = np.asarray(start, dtype=float).reshape(1, 2)
    if np.hypot(*(frontier[0] - goal)) <= goal_radius:
        return 0
    x0, y0, x1, y1 = occ_map.extent
    nx, ny = int(np.ceil((x1 - x0) / merge)) + 1, int(np.ceil((y1 - y0) / merge)) + 1
    visited = np.zeros(nx * ny, dtype=bool)

    def key(P):
        ix = np.clip(((P[:, 0] - x0) / merge).astype(int), 0, nx - 1)
        iy = np.clip(((P[:, 1] - y0) / merge).astype(int), 0, ny - 1)
        return iy * nx + ix

    visited[key(frontier)] = True
    moves = COMPASS * step
    for depth in range(1, max_steps + 1):
        cand = (frontier[:, None, :] + moves[None, :, :]).reshape(-1, 2)
        src = np.repeat(frontier, 8, axis=0)
        k = key(cand)
        fresh = ~visited[k]
        cand, src, k = cand[fresh], src[fresh], k[fresh]
        ok = segment_clear(occ_map, clear, src, cand, radius)
        cand, k = cand[ok], k[ok]
        if cand.size == 0:
            return None
        if (np.hypot(cand[:, 0] - goal[0], cand[:, 1] - goal[1]) <= goal_radius).any():
            return depth
        _, first = np.unique(k, return_index=True)
        frontier = cand[first]
        visited[k[first]] = True
    return None


def start_cells(occ_map, task, radius=0.34, spacing=0.5, clear=None, clearance=0.0):
    """Grid of candidate starts in the task's start region whose disc is clear, ``(n, 2)``,
    each also at least ``clearance`` (m) from any obstacle and, if the task has a
    ``start_mask``, on it, as :meth:`sim_bridge.world.World.random_free_pose` draws them."""
    clear = _clearance_field(occ_map) if clear is None else clear
    x0, y0, x1, y1 = task.start_region
    xs = np.arange(x0, x1 + 1e-9, spacing)
    ys = np.arange(y0, y1 + 1e-9, spacing)
    P = np.array([(x, y) for y in ys for x in xs])
    row, col = occ_map.world_to_cell(P[:, 0], P[:, 1])
    inside = (row >= 0) & (row < occ_map.height) & (col >= 0) & (col < occ_map.width)
    ok = np.zeros(len(P), dtype=bool)
    ok[inside] = clear[row[inside], col[inside]] > max(radius + occ_map.resolution, clearance)
    mask = getattr(task, 'start_mask', None)
    if mask is not None:  # only where the goal can be reached from
        ok[inside] &= mask[row[inside], col[inside]]
    return P[ok]
