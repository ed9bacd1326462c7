"""Worlds from a seed: rooms joined by doorways, furniture, a landmark, a start region.

Nobody tuned these worlds for a learner: a seed draws the layout, and the files are the
same Nav2 map YAML + PGM and task YAML as the built-in S1 and S2 (:mod:`sim_bridge.maps`)::

    python -m sim_bridge.worldgen --seed 1 --out maps/generated
    python -m sim_bridge.worldgen --seed 7 --size 30 20 --out /tmp/big   # 4 x S1's area

The floor is split recursively into rooms (each split wall gets one doorway 1.0 to 1.6 m
wide, so every room is reachable); each room gets a few pieces of furniture, none near a
doorway; the landmark (a 0.4 m box) goes in one room and the start region is the floor of
a room drawn independently, often another one. A world is accepted only when the robot's
disc (its circumscribed radius, :mod:`sim_bridge.planning`) can go from every start cell
(:func:`sim_bridge.planning.start_cells` at the training start clearance) to the goal
radius; otherwise the seed's generator draws again. A doorway the disc passes can still stop
the learner's compass steps (they stop short before an obstacle, and the action mask leaves
out headings it shows blocked): ``rvmtd-worldgen`` (:mod:`rvmtd_ros.worlds`) takes the same
arguments and also draws again until the task's step model reaches the goal from enough
starts.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import label
from sim_bridge.maps import FREE, OCCUPIED, OccupancyMap, Task
from sim_bridge.planning import clearance, start_cells
from sim_bridge.world import START_CLEARANCE, RobotSpec

RES = 0.05
WALL = 0.1
LANDMARK_SIZE = 0.4
GOAL_RADIUS = 1.0


@dataclass
class WorldSpec:
    """A drawn world: its blocking rectangles (metres) and its task.

    :param size: ``(width, height)`` in metres. :param rooms: interior rectangles
        ``(x0, y0, x1, y1)`` of the rooms. :param doors: door gaps ``(x0, y0, x1, y1)``.
    """

    name: str
    size: tuple
    rects: list
    rooms: list
    doors: list
    landmark: tuple
    start_region: tuple
    goal_radius: float = GOAL_RADIUS
    furniture: list = field(default_factory=list)


def _split(room, rng, min_room, walls, doors, door_width):
    """Split ``room`` recursively; append wall rectangles and door gaps; return leaves."""
    x0, y0, x1, y1 = room
    w, h = x1 - x0, y1 - y0
    can_x, can_y = w >= 2 * min_room + WALL, h >= 2 * min_room + WALL
    if not (can_x or can_y) or (rng.random() < 0.4 and w * h < 8 * min_room ** 2):
        return [room]
    vertical = can_x and (not can_y or w / h > 1.25 or (h / w <= 1.25 and rng.random() < 0.5))
    if vertical:
        x = rng.uniform(x0 + min_room, x1 - min_room)
        x = round(x / RES) * RES
        dw = rng.uniform(*door_width)
        a = rng.uniform(y0 + 0.5, y1 - 0.5 - dw)
        door = (x - WALL / 2, a, x + WALL / 2, a + dw)
        walls += [(x - WALL / 2, y0, x + WALL / 2, a), (x - WALL / 2, a + dw, x + WALL / 2, y1)]
        parts = [(x0, y0, x - WALL / 2, y1), (x + WALL / 2, y0, x1, y1)]
    else:
        y = rng.uniform(y0 + min_room, y1 - min_room)
        y = round(y / RES) * RES
        dw = rng.uniform(*door_width)
        a = rng.uniform(x0 + 0.5, x1 - 0.5 - dw)
        door = (a, y - WALL / 2, a + dw, y + WALL / 2)
        walls += [(x0, y - WALL / 2, a, y + WALL / 2), (a + dw, y - WALL / 2, x1, y + WALL / 2)]
        parts = [(x0, y0, x1, y - WALL / 2), (x0, y + WALL / 2, x1, y1)]
    doors.append(door)
    return [leaf for p in parts for leaf in _split(p, rng, min_room, walls, doors, door_width)]


def _near(rect, others, gap):
    x0, y0, x1, y1 = rect
    return any(x0 < b[2] + gap and b[0] - gap < x1 and y0 < b[3] + gap and b[1] - gap < y1
               for b in others)


def draw(spec):
    """Rasterise ``spec`` (walls, furniture and the landmark box) into an
    :class:`~sim_bridge.maps.OccupancyMap` at 5 cm."""
    W, H = spec.size
    occ = np.zeros((int(round(H / RES)), int(round(W / RES))), dtype=bool)
    lx, ly = spec.landmark
    box = (lx - LANDMARK_SIZE / 2, ly - LANDMARK_SIZE / 2, lx + LANDMARK_SIZE / 2,
           ly + LANDMARK_SIZE / 2)
    for x0, y0, x1, y1 in spec.rects + [box]:
        occ[int(round(y0 / RES)):int(round(y1 / RES)),
            int(round(x0 / RES)):int(round(x1 / RES))] = True
    return OccupancyMap(np.where(occ, OCCUPIED, FREE).astype(np.int8), RES, (0.0, 0.0, 0.0),
                        source=spec.name)


def door_width_of(door):
    """The width (metres) of a door gap ``(x0, y0, x1, y1)`` of :class:`WorldSpec`."""
    x0, y0, x1, y1 = door
    return max(x1 - x0, y1 - y0)


def task_of(spec):
    return Task(tuple(spec.landmark), (LANDMARK_SIZE, LANDMARK_SIZE), spec.goal_radius,
                tuple(spec.start_region), '', spec.name)


def unreachable_starts(occ_map, task, robot=None, start_clearance=START_CLEARANCE):
    """Start cells of ``task`` (:func:`sim_bridge.planning.start_cells`, 0.5 m apart) from
    which the robot's disc cannot reach the goal radius through the free space.

    :return: ``(n, 2)`` array of such starts (empty when every start reaches the goal), and
        the number of start cells.
    """
    robot = robot or RobotSpec()
    clear = clearance(occ_map)
    free = clear > robot.radius + occ_map.resolution * 0.7072
    lab, _ = label(free, structure=np.ones((3, 3)))
    rows, cols = np.nonzero(free)
    xs, ys = occ_map.cell_to_world(rows, cols)
    gx, gy = task.landmark
    at_goal = np.hypot(xs - gx, ys - gy) <= task.goal_radius
    goal_labels = set(lab[rows[at_goal], cols[at_goal]].tolist()) - {0}
    starts = start_cells(occ_map, task, radius=robot.radius, clear=clear,
                         clearance=start_clearance)
    r, c = occ_map.world_to_cell(starts[:, 0], starts[:, 1])
    ok = np.isin(lab[r, c], list(goal_labels))
    return starts[~ok], len(starts)


def generate(seed, size=(15.0, 10.0), min_room=3.5, door_width=(1.0, 1.6), furniture=(0, 3),
             name=None, attempts=50, accept=None):
    """Draw a world from ``seed``.

    :param size: ``(width, height)`` metres of the floor.
    :param min_room: least room side, metres. :param door_width: doorway widths, metres.
    :param furniture: ``(least, most)`` pieces per room.
    :param accept: ``None``, or a further check of a draw that passed the disc's:
        ``accept(spec, occ_map, task)`` returns ``None`` to accept it, or a sentence saying
        why not, and the generator draws again (a learner's own step model, for example:
        :func:`rvmtd_ros.worlds.step_model_check`). A draw the first check accepts is the
        same world with or without it.
    :return: ``(WorldSpec, OccupancyMap, Task)``.
    :raises ValueError: for a floor too small for one room, or when no draw passes the
        checks in ``attempts`` (naming the last draw's reason).
    """
    W, H = (float(v) for v in size)
    if not (W >= min_room + 2 * WALL and H >= min_room + 2 * WALL):
        raise ValueError(f'size must be at least {min_room + 2 * WALL} m each way, got {size}')
    if not 1.0 <= door_width[0] <= door_width[1]:
        raise ValueError(f'door_width must be (least, most) with 1.0 <= least <= most, got '
                         f'{door_width}')
    rng = np.random.default_rng(seed)
    name = name or f'gen{seed}'
    why = "no start able to reach the goal radius with the robot's disc"
    for _ in range(attempts):
        walls = [(0, 0, W, WALL), (0, H - WALL, W, H), (0, 0, WALL, H), (W - WALL, 0, W, H)]
        doors = []
        rooms = _split((WALL, WALL, W - WALL, H - WALL), rng, min_room, walls, doors,
                       door_width)
        # keep furniture clear of the doorways (1.2 m) and of the walls (0.9 m: a lane)
        door_zones = [(d[0] - 1.2, d[1] - 1.2, d[2] + 1.2, d[3] + 1.2) for d in doors]
        pieces = []
        for x0, y0, x1, y1 in rooms:
            for _ in range(int(rng.integers(furniture[0], furniture[1] + 1))):
                for _ in range(20):
                    a, b = rng.uniform(0.6, 2.0), rng.uniform(0.4, 0.9)
                    w, h = (a, b) if rng.random() < 0.5 else (b, a)
                    if w > x1 - x0 - 2.0 or h > y1 - y0 - 2.0:
                        continue
                    px = rng.uniform(x0 + 0.9, x1 - 0.9 - w)
                    py = rng.uniform(y0 + 0.9, y1 - 0.9 - h)
                    rect = tuple(round(v / RES) * RES for v in (px, py, px + w, py + h))
                    if not _near(rect, door_zones, 0.0) and not _near(rect, pieces, 0.9):
                        pieces.append(rect)
                        break
        goal_room = rooms[int(rng.integers(len(rooms)))]
        start_room = rooms[int(rng.integers(len(rooms)))]
        landmark = None
        for _ in range(200):
            gx0, gy0, gx1, gy1 = goal_room
            p = (round(rng.uniform(gx0 + 1.0, gx1 - 1.0), 2),
                 round(rng.uniform(gy0 + 1.0, gy1 - 1.0), 2))
            box = (p[0] - 0.2, p[1] - 0.2, p[0] + 0.2, p[1] + 0.2)
            if not _near(box, pieces, 0.9) and not _near(box, door_zones, 0.0):
                landmark = p
                break
        if landmark is None:
            continue
        spec = WorldSpec(name, (W, H), walls + pieces, rooms, doors, landmark,
                         tuple(round(v, 2) for v in start_room), furniture=pieces)
        occ, task = draw(spec), task_of(spec)
        bad, n = unreachable_starts(occ, task)
        if not (n > 0 and len(bad) == 0):
            why = (f'{len(bad)} of its {n} start cells cannot reach the goal radius with the '
                   "robot's disc")
            continue
        refused = accept(spec, occ, task) if accept is not None else None
        if refused is None:
            return spec, occ, task
        why = str(refused)
    raise ValueError(f'seed {seed}: no world passed the checks in {attempts} draws (size '
                     f'{size}; the last draw: {why})')


def write(spec, folder):
    """Write ``spec`` as ``<name>.pgm``, ``<name>.yaml`` (Nav2 map) and
    ``<name>_task.yaml`` in ``folder``; return the task file's path."""
    os.makedirs(folder, exist_ok=True)
    occ = draw(spec)
    grey = np.where(occ.occupied, 0, 254).astype(np.uint8)[::-1]  # image row 0 = top
    h, w = grey.shape
    name = spec.name
    with open(os.path.join(folder, f'{name}.pgm'), 'wb') as f:
        f.write(f'P5\n# rvmtd_ros generated world {name}\n{w} {h}\n255\n'.encode())
        f.write(grey.tobytes())
    with open(os.path.join(folder, f'{name}.yaml'), 'w') as f:
        f.write(f'image: {name}.pgm\nmode: trinary\nresolution: {RES}\n'
                f'origin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\n'
                f'free_thresh: 0.25\n')
    lx, ly = spec.landmark
    path = os.path.join(folder, f'{name}_task.yaml')
    with open(path, 'w') as f:
        f.write(f'name: {name}\nmap: {name}.yaml\nlandmark: [{lx}, {ly}]\n'
                f'landmark_size: [{LANDMARK_SIZE}, {LANDMARK_SIZE}]\n'
                f'goal_radius: {spec.goal_radius}\n'
                f'start_region: {[float(v) for v in spec.start_region]}\n')
    return path


def parser(description=None):
    """The generator's command line (``--seed``, ``--size``, ``--out``, ``--name``)."""
    ap = argparse.ArgumentParser(description=description or __doc__.split('\n')[0])
    ap.add_argument('--seed', type=int, nargs='+', required=True, help='one world per seed')
    ap.add_argument('--size', type=float, nargs=2, default=(15.0, 10.0), metavar=('W', 'H'),
                    help="floor width and height, metres (default 15 10, S1's)")
    ap.add_argument('--door-width', type=float, nargs=2, default=(1.0, 1.6),
                    metavar=('LEAST', 'MOST'), help='doorway widths, metres (default 1.0 1.6; '
                    "with the learner's action mask, the heading straight through a 1.0 m "
                    'doorway is closed from 0.5-0.8 m in front of it and open from strips of '
                    '3-9 cm at 0.9-1.1 m, so the compass steps pass it only along a few '
                    'precise ways; 1.2 m leaves strips of 0.15-0.3 m)')
    ap.add_argument('--out', required=True, help='folder for the files')
    ap.add_argument('--name', default=None, help='file name stem (one seed only; default '
                    'gen<seed>)')
    return ap


def run(ap, argv=None, accept=None, accept_for=None):
    """Parse ``argv`` with ``ap`` (:func:`parser`), then draw (``accept``: see
    :func:`generate`; or ``accept_for(args)``, which builds it from the parsed arguments)
    and write one world per seed, a line each; 1 with the reason on standard error when a
    seed gives no world."""
    a = ap.parse_args(argv)
    if a.name and len(a.seed) > 1:
        ap.error('--name takes one seed')
    if accept_for is not None:
        accept = accept_for(a)
    for seed in a.seed:
        try:
            spec, occ, task = generate(seed, tuple(a.size), door_width=tuple(a.door_width),
                                       name=a.name, accept=accept)
        except ValueError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 1
        path = write(spec, a.out)
        widths = ', '.join(f'{door_width_of(d):.2f}' for d in spec.doors)
        print(f'{path}: {len(spec.rooms)} rooms, {len(spec.doors)} doorways ({widths} m), '
              f'{len(spec.furniture)} pieces of furniture, landmark {spec.landmark}, starts '
              f'in {list(spec.start_region)}', flush=True)
    return 0


def main(argv=None):
    """``python -m sim_bridge.worldgen``: the disc's check only (``rvmtd-worldgen`` also
    checks the learner's compass steps)."""
    return run(parser(), argv)


if __name__ == '__main__':
    raise SystemExit(main())
