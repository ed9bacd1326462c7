"""Finding and loading the built-in worlds (``s1``, ``s2``) or a user's map file.

A world with a task is checked at load: some start in its start region must be able to
reach the goal (within the goal radius) with the robot's disc, and the free space from
which it can becomes the task's :attr:`~sim_bridge.maps.Task.start_mask`, where random
starts are drawn.
"""

from __future__ import annotations

import os
import sys

import numpy as np
from sim_bridge.maps import (
    MapError,
    Task,
    load_map_yaml,
    load_task,
    parse_aria_map,
    rasterise_aria,
    read_yaml,
)

BUILT_IN = ('s1', 's2')

#: What a user can do about a world without a goal, for messages.
GIVE_A_TASK = ('give a task file (a YAML with map, landmark, goal_radius and start_region) '
               'or set the goal (goal_x and goal_y)')


def maps_dir():
    """The folder holding the built-in worlds: the source tree's ``maps/`` or the installed
    ``share/rvmtd_ros/maps``."""
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.path.join(os.path.dirname(here), 'maps'),
                  os.path.join(sys.prefix, 'share', 'rvmtd_ros', 'maps')]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(os.path.join(prefix, 'share', 'rvmtd_ros', 'maps'))
    for c in candidates:
        if os.path.exists(os.path.join(c, 's1.yaml')):
            return c
    raise MapError(f'built-in worlds not found; looked in {candidates}')


def load_world(world, resolution=0.05, need_task=False, max_cells=None):
    """Load a world by name or path.

    :param world: ``'s1'``, ``'s2'``, a task YAML (``*_task.yaml``), a Nav2 map YAML, or a
        MobileSim ``.map`` file (its first ``Cairn: Goal`` becomes the goal and landmark, its
        ``MinPos`` to ``MaxPos`` the start region).
    :param resolution: metres per cell when rasterising a ``.map`` file.
    :param need_task: refuse a world without a task (a map without a goal), saying what to
        do, instead of returning ``None`` for it.
    :param max_cells: largest map accepted, in cells (see :func:`sim_bridge.maps.cell_limit`).
    :return: ``(OccupancyMap, Task or None)``; the task's goal is reachable from its start
        region (else :class:`MapError`) and its ``start_mask`` is set.
    """
    world = os.fspath(world)
    if world in BUILT_IN:
        path = os.path.join(maps_dir(), f'{world}_task.yaml')
        task = load_task(path)
        return _checked(_task_map(task, path, max_cells), task, path)
    if world.endswith('.map'):
        aria = parse_aria_map(world)
        occ = rasterise_aria(aria, resolution, max_cells=max_cells)
        if not aria.goals:
            if need_task:
                raise MapError(f"{world}: the map has no goal (no 'Cairn: Goal' line); "
                               f'{GIVE_A_TASK}')
            return occ, None
        name, (x, y, _) = next(iter(aria.goals.items()))
        task = Task((x, y), (0.4, 0.4), 1.0, (*aria.min_pos, *aria.max_pos), world, name)
        return _checked(occ, task, world, f'line {aria.goal_lines[name]} (Cairn: Goal)',
                        'the region MinPos to MaxPos')
    if not world.endswith(('.yaml', '.yml')):
        raise MapError(f'world {world!r}: expected s1, s2, a .yaml map or task file, or a '
                       f'.map file')
    doc = read_yaml(world, 'world file')
    if isinstance(doc, dict) and 'landmark' in doc:
        task = load_task(world)
        return _checked(_task_map(task, world, max_cells), task, world)
    occ = load_map_yaml(world, max_cells)
    if need_task:
        raise MapError(f"{world}: a map without a task (no 'landmark' key); {GIVE_A_TASK}")
    return occ, None


def _task_map(task, path, max_cells):
    """The map of a task file's ``map`` key; a missing one is named with the key."""
    if not os.path.isfile(task.map_yaml):
        what = 'is a folder' if os.path.isdir(task.map_yaml) else 'does not exist'
        raise MapError(f"{path}: key 'map': {task.map_yaml}: map file {what}")
    return load_map_yaml(task.map_yaml, max_cells)


def _checked(occ, task, source, goal_key=None, region_key=None):
    """Set ``task.start_mask`` from :func:`reachable_from_goal`, or raise a
    :class:`MapError` naming ``source`` and the key (or line) of the goal or start region
    when no start can reach the goal."""
    if goal_key is None:
        goal_key = "key 'goal'" if task.goal != tuple(task.landmark) else "key 'landmark'"
    region_key = region_key or "key 'start_region'"
    task.start_mask = reachable_from_goal(occ, task, source, goal_key, region_key)
    return occ, task


def reachable_from_goal(occ, task, source='', goal_key="key 'goal'",
                        region_key="key 'start_region'", radius=None, clear=None):
    """The free space from which the robot's disc can reach the goal, as a boolean grid
    of ``occ``'s cells: the robot's centre at least ``radius`` from any obstacle or the grid's
    edge, connected to a cell within the goal radius of the goal.

    :param radius: metres; default the robot's circumscribed radius
        (:class:`~sim_bridge.world.RobotSpec`), as it turns on the spot.
    :raise MapError: when no start the start region allows (a cell with room for the robot,
        as :meth:`~sim_bridge.world.World.pose_is_free` asks) lies in that space; the
        message names ``source`` and ``goal_key`` or ``region_key``.
    """
    from scipy.ndimage import label
    from sim_bridge.planning import clearance
    from sim_bridge.world import RobotSpec

    radius = RobotSpec().radius if radius is None else float(radius)
    clear = clearance(occ) if clear is None else clear
    res = occ.resolution
    where = f'{source}: ' if source else ''
    gx, gy = task.goal
    goal_txt = f'the goal ({gx:g}, {gy:g})'
    # starts: cell centres in the start region with room for the robot
    x0, y0, x1, y1 = task.start_region
    r0, c0 = occ.world_to_cell(x0, y0)
    r1, c1 = occ.world_to_cell(x1, y1)
    rows = slice(max(int(r0), 0), max(min(int(r1) + 1, occ.height), 0))
    cols = slice(max(int(c0), 0), max(min(int(c1) + 1, occ.width), 0))
    starts = np.zeros(occ.data.shape, dtype=bool)
    starts[rows, cols] = clear[rows, cols] > radius + res
    if not starts.any():
        raise MapError(f'{where}{region_key}: no pose in {list(task.start_region)} has room '
                       f'for the robot (radius {radius:.2f} m) on the map')
    ex0, ey0, ex1, ey1 = occ.extent
    near_x = max(ex0 - gx, 0.0, gx - ex1)
    near_y = max(ey0 - gy, 0.0, gy - ey1)
    if np.hypot(near_x, near_y) >= task.goal_radius:
        raise MapError(f'{where}{goal_key}: {goal_txt} is off the map (x {ex0:g}..{ex1:g}, '
                       f'y {ey0:g}..{ey1:g} m), further than the goal radius '
                       f'{task.goal_radius:g} m from it')
    free = clear > radius
    labels, _ = label(free)
    # cells within the goal radius of the goal (half a diagonal's slack for cell centres)
    reach = task.goal_radius + res * 0.7072
    gr0, gc0 = occ.world_to_cell(gx - reach, gy - reach)
    gr1, gc1 = occ.world_to_cell(gx + reach, gy + reach)
    grows = slice(max(int(gr0), 0), max(min(int(gr1) + 1, occ.height), 0))
    gcols = slice(max(int(gc0), 0), max(min(int(gc1) + 1, occ.width), 0))
    rr, cc = np.mgrid[grows, gcols]
    cx, cy = occ.cell_to_world(rr, cc)
    at_goal = free[grows, gcols] & (np.hypot(cx - gx, cy - gy) <= reach)
    goal_labels = np.unique(labels[grows, gcols][at_goal])
    mask = np.isin(labels, goal_labels[goal_labels > 0])
    if not (mask & starts).any():
        raise MapError(f'{where}{goal_key}: no start in start_region '
                       f'{[round(v, 3) for v in task.start_region]} can reach within the goal '
                       f'radius {task.goal_radius:g} m of {goal_txt}: it is inside an obstacle '
                       f'or walled off from the starts for the robot (radius {radius:.2f} m)')
    return mask
