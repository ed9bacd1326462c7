"""Occupancy maps: Nav2 map_server YAML + image, and MobileSim / ARIA ``.map`` files.

Semantics follow Nav2's map_server: the image path is relative to the YAML; row 0 of the
image is the top of the map (rows are flipped so that cell ``[0, 0]`` is the lower-left
pixel at ``origin``); ``p = (255 - grey) / 255``, or ``grey / 255`` with ``negate``;
``trinary`` mode gives occupied where ``p > occupied_thresh``, free where
``p < free_thresh`` and unknown otherwise (Nav2 compares strictly), ``scale`` keeps the
in-between values as 0-100, ``raw`` takes the grey value itself.

Maps are bounded: at most :data:`MAX_CELLS` cells (4,000 x 4,000, a 200 x 200 m floor at
5 cm; loading a world and its simulator peaks near 50 bytes a cell, some 750 MB for a map
that size), or the number in the environment variable ``RVMTD_MAX_MAP_CELLS``. A larger
map is refused before anything its size is allocated.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import yaml

UNKNOWN = -1
FREE = 0
OCCUPIED = 100

#: Default largest map, in cells (4,000 x 4,000); ``RVMTD_MAX_MAP_CELLS`` overrides it.
MAX_CELLS = 4000 * 4000
MAX_CELLS_ENV = 'RVMTD_MAX_MAP_CELLS'
#: Every point of a map lies within this many metres of 0 on each axis (1,000 km): beyond,
#: a float's step grows past what a 5 cm grid and the physics need.
MAX_COORD = 1e6


class MapError(ValueError):
    """A map or task file is missing, malformed or inconsistent."""


@dataclass
class OccupancyMap:
    """An occupancy grid in the ROS convention.

    :param data: int8 array of shape ``(height, width)``, row 0 at the bottom (lowest y),
        values -1 (unknown), 0..100.
    :param resolution: metres per cell.
    :param origin: ``(x, y, yaw)`` of the lower-left corner of cell ``[0, 0]``.
    """

    data: np.ndarray
    resolution: float
    origin: tuple = (0.0, 0.0, 0.0)
    source: str = ''

    @property
    def height(self):
        return self.data.shape[0]

    @property
    def width(self):
        return self.data.shape[1]

    @property
    def occupied(self):
        """Boolean grid: cells that block the robot (occupied or unknown)."""
        return (self.data >= 50) | (self.data < 0)

    @property
    def extent(self):
        """``(x_min, y_min, x_max, y_max)`` of the map in metres (yaw ignored)."""
        x0, y0 = self.origin[0], self.origin[1]
        return (x0, y0, x0 + self.width * self.resolution, y0 + self.height * self.resolution)

    def world_to_cell(self, x, y):
        """Cell indices ``(row, col)`` of world points (arrays or scalars)."""
        col = np.floor((np.asarray(x) - self.origin[0]) / self.resolution).astype(int)
        row = np.floor((np.asarray(y) - self.origin[1]) / self.resolution).astype(int)
        return row, col

    def cell_to_world(self, row, col):
        """World coordinates of cell centres."""
        return (self.origin[0] + (np.asarray(col) + 0.5) * self.resolution,
                self.origin[1] + (np.asarray(row) + 0.5) * self.resolution)

    def is_free(self, x, y):
        """True where ``(x, y)`` is inside the map on a free cell."""
        row, col = self.world_to_cell(x, y)
        inside = (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)
        out = np.zeros(np.shape(row), dtype=bool)
        r, c = np.asarray(row)[inside], np.asarray(col)[inside]
        out[inside] = ~self.occupied[r, c]
        return out if out.shape else bool(out)


def cell_limit(value=None):
    """The largest map allowed, in cells: ``value`` if given, else ``RVMTD_MAX_MAP_CELLS``
    from the environment, else :data:`MAX_CELLS`."""
    if value is not None:
        return int(value)
    text = os.environ.get(MAX_CELLS_ENV, '').strip()
    if not text:
        return MAX_CELLS
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n <= 0:
        raise MapError(f'{MAX_CELLS_ENV} must be a positive integer, got {text!r}')
    return n


def _too_large(width, height, limit, resolution=None):
    at = f' at {resolution} m' if resolution else ''
    return (f'{width} x {height} cells{at}, more than the limit of {limit} cells; set '
            f'{MAX_CELLS_ENV} to allow larger maps')


def _far(value):
    return not abs(value) <= MAX_COORD


def _far_message(axis, value):
    return f'{axis} = {value:g} m, further than {MAX_COORD:g} m from 0'


def _require(doc, key, path, kind):
    if key not in doc:
        raise MapError(f'{path}: missing key {key!r} ({kind})')
    return doc[key]


def _number(doc, key, path, default=None):
    if key not in doc and default is not None:
        return float(default)
    value = _require(doc, key, path, 'a number')
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise MapError(f'{path}: key {key!r} must be a number, got {value!r}') from None
    if not math.isfinite(value):
        raise MapError(f'{path}: key {key!r} must be finite, got {value!r}')
    return value


def read_image(path, limit=None):
    """Grey values of an image file, row 0 at the top, shape ``(h, w)`` uint8.

    :param limit: largest number of pixels (cells) accepted, see :func:`cell_limit`.
    """
    import warnings

    from PIL import Image, UnidentifiedImageError

    limit = cell_limit(limit)
    if not os.path.exists(path):
        raise MapError(f'{path}: map image does not exist')
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', Image.DecompressionBombWarning)
            im_file = Image.open(path)
        with im_file as im:
            w, h = im.size
            if w * h > limit:
                raise MapError(f'{path}: the image is {_too_large(w, h, limit)}')
            if im.mode in ('RGBA', 'LA'):
                im = im.convert('LA').getchannel('L')  # alpha ignored, as trinary does
            return np.asarray(im.convert('L'), dtype=np.uint8)
    except Image.DecompressionBombError as exc:
        raise MapError(f'{path}: the image is larger than the limit of {limit} cells ({exc}); '
                       f'set {MAX_CELLS_ENV} to allow larger maps') from None
    except (UnidentifiedImageError, OSError) as exc:
        raise MapError(f'{path}: not a readable image ({exc})') from None


def read_yaml(path, what):
    """The document in a YAML file, or a :class:`MapError` naming the file and the problem.

    :param what: what the file is, for messages ('map file').
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise MapError(f'{path}: {what} is a folder')
    if not os.path.exists(path):
        raise MapError(f'{path}: {what} does not exist')
    try:
        with open(path) as f:
            return yaml.safe_load(f)
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise MapError(f'{path}: not valid YAML ({" ".join(str(exc).split())})') from None
    except OSError as exc:
        raise MapError(f'{path}: cannot read the {what} ({exc.strerror})') from None


def read_yaml_mapping(path, what, keys):
    """The mapping in a YAML file, or a :class:`MapError` naming the file and the problem.

    :param what: what the file is, for messages ('map file'). :param keys: expected keys.
    """
    doc = read_yaml(path, what)
    if not isinstance(doc, dict):
        raise MapError(f'{os.fspath(path)}: expected a mapping with keys {keys}')
    return doc


def load_map_yaml(path, max_cells=None):
    """Load a Nav2 map_server YAML and its image into an :class:`OccupancyMap`.

    :param max_cells: largest image accepted, in cells (default :func:`cell_limit`).
    """
    path = os.fspath(path)
    doc = read_yaml_mapping(path, 'map file', 'image, resolution, origin, ...')
    image = _require(doc, 'image', path, 'the image file name')
    if not isinstance(image, str) or not image:
        raise MapError(f"{path}: key 'image' must be a file name, got {image!r}")
    resolution = _number(doc, 'resolution', path)
    if resolution <= 0:
        raise MapError(f"{path}: key 'resolution' must be > 0, got {resolution}")
    origin = _require(doc, 'origin', path, '[x, y, yaw]')
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise MapError(f"{path}: key 'origin' must be [x, y, yaw], got {origin!r}")
    try:
        origin = tuple(float(v) for v in origin)
    except (TypeError, ValueError):
        raise MapError(f"{path}: key 'origin' must hold three numbers, got {origin!r}") from None
    if not all(math.isfinite(v) for v in origin):
        raise MapError(f"{path}: key 'origin' must hold three finite numbers, got "
                       f'{list(origin)}')
    negate = doc.get('negate', 0)
    if negate not in (0, 1, True, False):
        raise MapError(f"{path}: key 'negate' must be 0 or 1, got {negate!r}")
    occ = _number(doc, 'occupied_thresh', path, 0.65)
    free = _number(doc, 'free_thresh', path, 0.25)
    if not 0 <= free <= occ <= 1:
        raise MapError(f'{path}: thresholds must satisfy 0 <= free_thresh <= occupied_thresh '
                       f'<= 1, got free_thresh={free}, occupied_thresh={occ}')
    mode = doc.get('mode', 'trinary')
    if mode not in ('trinary', 'scale', 'raw'):
        raise MapError(f"{path}: key 'mode' must be trinary, scale or raw, got {mode!r}")
    image_path = image if os.path.isabs(image) else os.path.join(os.path.dirname(path), image)
    grey = read_image(image_path, max_cells)
    h, w = grey.shape
    for axis, lo, size in (('x', origin[0], w), ('y', origin[1], h)):
        for value in (lo, lo + size * resolution):
            if _far(value):
                key = 'origin' if _far(lo) else 'resolution'
                raise MapError(f'{path}: key {key!r}: the map reaches {_far_message(axis, value)}')
    data = grey_to_occupancy(grey, negate=bool(negate), occupied_thresh=occ,
                             free_thresh=free, mode=mode)
    return OccupancyMap(data[::-1].copy(), resolution, origin, source=path)


def grey_to_occupancy(grey, negate=False, occupied_thresh=0.65, free_thresh=0.25,
                      mode='trinary'):
    """Nav2's pixel rule. :param grey: uint8 ``(h, w)``. :return: int8 ``(h, w)``."""
    grey = np.asarray(grey, dtype=float)
    if mode == 'raw':
        out = grey.copy()
        out[out > 100] = UNKNOWN  # map_server: values above 100 are unknown in raw mode
        return out.astype(np.int8)
    p = grey / 255.0 if negate else (255.0 - grey) / 255.0
    out = np.full(grey.shape, UNKNOWN, dtype=np.int8)
    out[p > occupied_thresh] = OCCUPIED
    out[p < free_thresh] = FREE
    if mode == 'scale':
        mid = (p >= free_thresh) & (p <= occupied_thresh)
        scaled = 99.0 * (p - free_thresh) / max(occupied_thresh - free_thresh, 1e-12)
        out[mid] = np.rint(scaled[mid]).astype(np.int8)
    return out


@dataclass
class AriaMap:
    """What an ARIA / MobileSim ``.map`` file holds: line segments and points in metres.

    ``min_pos`` and ``max_pos`` bound the header's ``MinPos`` / ``MaxPos`` (and their
    ``Line`` forms) and every coordinate, so nothing lies outside them; ``bound_lines`` are
    the file's line numbers that set ``x_min, y_min, x_max, y_max``, and ``goal_lines`` the
    line of each goal, for messages.
    """

    lines: np.ndarray  # (n, 4) x1, y1, x2, y2
    points: np.ndarray  # (m, 2)
    goals: dict  # name -> (x, y, heading_rad)
    min_pos: tuple
    max_pos: tuple
    source: str = ''
    bound_lines: tuple = (0, 0, 0, 0)
    goal_lines: dict = field(default_factory=dict)


def parse_aria_map(path):
    """Parse a MobileSim / ARIA ``.map`` file (header ``2D-Map``, ``LINES`` and ``DATA``)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise MapError(f'{path}: map file is a folder')
    if not os.path.exists(path):
        raise MapError(f'{path}: map file does not exist')
    try:
        with open(path, errors='replace') as f:
            lines = f.read().splitlines()
    except OSError as exc:
        raise MapError(f'{path}: cannot read the map file ({exc.strerror})') from None
    if not lines or not lines[0].strip().startswith('2D-Map'):
        raise MapError(f'{path}: line 1: expected the header 2D-Map')
    segs, seg_no, pts, pt_no, goals, goal_lines = [], [], [], [], {}, {}
    xs, ys = [], []  # (value in mm, line number) of the header's bounds
    section = None
    for no, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line:
            continue
        if line == 'LINES':
            section = 'lines'
            continue
        if line == 'DATA':
            section = 'data'
            continue
        key = line.split()[0]
        if key.endswith(':'):
            if key in ('LineMinPos:', 'MinPos:', 'LineMaxPos:', 'MaxPos:'):
                x, y = _ints(line.split()[1:3], path, no, 2)
                xs.append((x, no))
                ys.append((y, no))
            elif key == 'Cairn:':
                parts = line.split()
                if len(parts) >= 5 and parts[1] in ('Goal', 'GoalWithHeading'):
                    x, y, th = _ints(parts[2:5], path, no, 3)
                    name = ' '.join(parts[7:]).strip('"') if len(parts) > 7 else ''
                    goals[name or 'Goal'] = (x / 1000.0, y / 1000.0, math.radians(th))
                    goal_lines[name or 'Goal'] = no
            continue
        if section == 'lines':
            segs.append(_ints(line.split(), path, no, 4))
            seg_no.append(no)
        elif section == 'data':
            pts.append(_ints(line.split(), path, no, 2))
            pt_no.append(no)
    if not segs and not pts:
        raise MapError(f'{path}: no LINES or DATA section with coordinates')
    for (x1, y1, x2, y2), no in zip(segs, seg_no):
        xs += [(x1, no), (x2, no)]
        ys += [(y1, no), (y2, no)]
    for (x, y), no in zip(pts, pt_no):
        xs.append((x, no))
        ys.append((y, no))
    # the first line holding the extreme value, for messages
    (x_lo, x_lo_no), (x_hi, x_hi_no) = min(xs), max(xs, key=lambda v: (v[0], -v[1]))
    (y_lo, y_lo_no), (y_hi, y_hi_no) = min(ys), max(ys, key=lambda v: (v[0], -v[1]))
    for axis, mm, no in (('x', x_lo, x_lo_no), ('y', y_lo, y_lo_no), ('x', x_hi, x_hi_no),
                         ('y', y_hi, y_hi_no)):
        if _far(mm / 1e3):
            raise MapError(f'{path}: line {no}: {_far_message(axis, mm / 1e3)}')
    segs = np.asarray(segs, dtype=float).reshape(-1, 4) / 1000.0
    pts = np.asarray(pts, dtype=float).reshape(-1, 2) / 1000.0
    return AriaMap(segs, pts, goals, (x_lo / 1e3, y_lo / 1e3), (x_hi / 1e3, y_hi / 1e3),
                   path, (x_lo_no, y_lo_no, x_hi_no, y_hi_no), goal_lines)


def _ints(fields, path, no, n):
    if len(fields) < n:
        raise MapError(f'{path}: line {no}: expected {n} integers (millimetres), got '
                       f'{" ".join(fields)!r}')
    try:
        return tuple(int(float(v)) for v in fields[:n])
    except ValueError:
        raise MapError(f'{path}: line {no}: expected {n} integers (millimetres), got '
                       f'{" ".join(fields)!r}') from None
    except OverflowError:
        raise MapError(f'{path}: line {no}: expected {n} integers (millimetres), got '
                       f'{" ".join(fields)!r} (not finite)') from None


def rasterise_aria(aria, resolution=0.05, margin=0.5, wall_width=None, max_cells=None):
    """Rasterise an :class:`AriaMap` into an :class:`OccupancyMap` (unknown outside = free).

    :param resolution: metres per cell. :param margin: free border added around the map.
    :param wall_width: thickness of drawn lines; default one cell.
    :param max_cells: largest grid allowed (default :func:`cell_limit`); a larger one is
        refused, naming the line whose coordinate lies furthest out.
    """
    if not (resolution > 0 and math.isfinite(resolution)):
        raise MapError(f'resolution must be a finite number > 0, got {resolution}')
    limit = cell_limit(max_cells)
    x0, y0 = aria.min_pos[0] - margin, aria.min_pos[1] - margin
    w = max(1, int(math.ceil((aria.max_pos[0] + margin - x0) / resolution)))
    h = max(1, int(math.ceil((aria.max_pos[1] + margin - y0) / resolution)))
    if w * h > limit:
        raise MapError(_aria_too_large(aria, w, h, resolution, limit))
    occ = np.zeros((h, w), dtype=bool)
    step = resolution / 2.0
    for x1, y1, x2, y2 in aria.lines:
        n = max(int(math.hypot(x2 - x1, y2 - y1) / step), 1) + 1
        xs = np.linspace(x1, x2, n)
        ys = np.linspace(y1, y2, n)
        occ[((ys - y0) / resolution).astype(int).clip(0, h - 1),
            ((xs - x0) / resolution).astype(int).clip(0, w - 1)] = True
    if aria.points.size:
        occ[((aria.points[:, 1] - y0) / resolution).astype(int).clip(0, h - 1),
            ((aria.points[:, 0] - x0) / resolution).astype(int).clip(0, w - 1)] = True
    if wall_width and wall_width > resolution:
        from scipy.ndimage import binary_dilation

        r = int(round(wall_width / resolution / 2))
        occ = binary_dilation(occ, iterations=r)
    data = np.where(occ, OCCUPIED, FREE).astype(np.int8)
    return OccupancyMap(data, float(resolution), (x0, y0, 0.0), source=aria.source)


def _aria_too_large(aria, w, h, resolution, limit):
    """The message for a map too large: names the bound lying furthest from the middle of
    the map's coordinates (the likely typo)."""
    coords = np.concatenate([aria.lines.reshape(-1, 2), aria.points.reshape(-1, 2)])
    mid = np.median(coords, axis=0) if coords.size else np.zeros(2)
    bounds = [('x', aria.min_pos[0], 0), ('y', aria.min_pos[1], 1),
              ('x', aria.max_pos[0], 0), ('y', aria.max_pos[1], 1)]
    k = max(range(4), key=lambda i: abs(bounds[i][1] - mid[bounds[i][2]]))
    axis, value, _ = bounds[k]
    where = f'{aria.source}: line {aria.bound_lines[k]}: ' if aria.source else ''
    return f'{where}{axis} = {value:.3f} m makes the map {_too_large(w, h, limit, resolution)}'


@dataclass
class Task:
    """A navigation task in a world: the landmark, the goal and where starts are drawn.

    :param landmark: ``(x, y)`` centre of the landmark box, metres.
    :param landmark_size: ``(width, height)`` of the box, metres.
    :param goal_radius: distance from the goal that counts as found.
    :param start_region: ``(x_min, y_min, x_max, y_max)`` of the start region.
    :param goal: ``(x, y)`` the robot is to reach, metres; default the landmark's centre.
    :param start_mask: boolean grid of the map's cells a random start may lie on (the free
        space from which the goal can be reached), or ``None`` for any free cell; set by
        :func:`sim_bridge.worlds.load_world`.
    """

    landmark: tuple
    landmark_size: tuple
    goal_radius: float
    start_region: tuple
    map_yaml: str = ''
    name: str = ''
    goal: tuple = None
    start_mask: np.ndarray = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if self.goal is None:
            self.goal = tuple(self.landmark)


#: The keys a task file may hold.
TASK_KEYS = ('name', 'map', 'landmark', 'landmark_size', 'goal', 'goal_radius', 'start_region')


def load_task(path):
    """Load a task YAML (keys ``map``, ``landmark``, ``landmark_size``, ``goal_radius``,
    ``start_region``, and optionally ``goal`` and ``name``); ``map`` is relative to the task
    file. Unknown keys are refused."""
    path = os.fspath(path)
    doc = read_yaml_mapping(path, 'task file', 'map, landmark, goal_radius, start_region, ...')
    unknown = [str(k) for k in doc if k not in TASK_KEYS]
    if unknown:
        word = 'keys' if len(unknown) > 1 else 'key'
        raise MapError(f'{path}: unknown {word} {", ".join(unknown)} (known: '
                       f'{", ".join(TASK_KEYS)})')

    def vec(key, n):
        v = _require(doc, key, path, f'{n} numbers')
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise MapError(f'{path}: key {key!r} must hold {n} numbers, got {v!r}')
        try:
            out = tuple(float(x) for x in v)
        except (TypeError, ValueError):
            raise MapError(f'{path}: key {key!r} must hold {n} numbers, got {v!r}') from None
        if not all(math.isfinite(x) for x in out):
            raise MapError(f'{path}: key {key!r} must be finite, got {v!r}')
        return out

    goal_radius = _number(doc, 'goal_radius', path)
    if goal_radius <= 0:
        raise MapError(f"{path}: key 'goal_radius' must be > 0, got {goal_radius}")
    region = vec('start_region', 4)
    if not (region[0] < region[2] and region[1] < region[3]):
        raise MapError(f"{path}: key 'start_region' must be [x_min, y_min, x_max, y_max] "
                       f'with min < max, got {list(region)}')
    map_rel = _require(doc, 'map', path, 'the map YAML file name')
    if not isinstance(map_rel, str) or not map_rel:
        raise MapError(f"{path}: key 'map' must be a file name, got {map_rel!r}")
    map_yaml = map_rel if os.path.isabs(map_rel) else os.path.join(os.path.dirname(path),
                                                                    map_rel)
    landmark = vec('landmark', 2)
    goal = vec('goal', 2) if 'goal' in doc else landmark
    size = vec('landmark_size', 2)
    if not min(size) > 0:
        raise MapError(f"{path}: key 'landmark_size' must hold 2 numbers > 0 (width, height "
                       f'in metres), got {list(size)}')
    return Task(landmark, size, goal_radius, region, map_yaml,
                str(doc.get('name', os.path.splitext(os.path.basename(path))[0])), goal)
