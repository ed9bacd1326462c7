"""Finding and loading the built-in worlds (``s1``, ``s2``) or a user's map file."""

from __future__ import annotations

import os
import sys

from sim_bridge.maps import MapError, load_map_yaml, load_task, parse_aria_map, rasterise_aria

BUILT_IN = ('s1', 's2')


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


def load_world(world, resolution=0.05):
    """Load a world by name or path.

    :param world: ``'s1'``, ``'s2'``, a task YAML (``*_task.yaml``), a Nav2 map YAML, or a
        MobileSim ``.map`` file (its ``Cairn: Goal`` becomes the landmark).
    :param resolution: metres per cell when rasterising a ``.map`` file.
    :return: ``(OccupancyMap, Task or None)``.
    """
    from sim_bridge.maps import Task

    if world in BUILT_IN:
        task = load_task(os.path.join(maps_dir(), f'{world}_task.yaml'))
        return load_map_yaml(task.map_yaml), task
    if world.endswith('.map'):
        aria = parse_aria_map(world)
        occ = rasterise_aria(aria, resolution)
        task = None
        if aria.goals:
            name, (x, y, _) = next(iter(aria.goals.items()))
            x0, y0, x1, y1 = occ.extent
            task = Task((x, y), (0.4, 0.4), 1.0, (x0, y0, x1, y1), world, name)
        return occ, task
    if not world.endswith(('.yaml', '.yml')):
        raise MapError(f'world {world!r}: expected s1, s2, a .yaml map or task file, or a '
                       f'.map file')
    if not os.path.exists(world):
        raise MapError(f'{world}: world file does not exist')
    import yaml

    with open(world) as f:
        try:
            doc = yaml.safe_load(f)
        except yaml.YAMLError as exc:
            raise MapError(f'{world}: not valid YAML ({exc})') from None
    if isinstance(doc, dict) and 'landmark' in doc:
        task = load_task(world)
        return load_map_yaml(task.map_yaml), task
    return load_map_yaml(world), None
