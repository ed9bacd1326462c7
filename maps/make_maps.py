"""Draw the two worlds S1 and S2 and write them as Nav2 map YAML + PGM, with task files.

The files in this folder are its output; rerun it after changing a layout:

    .venv/bin/python maps/make_maps.py

S1 is a laboratory-like floor, 15 x 10 m: a lab and an office joined by a doorway, with
benches and shelves. S2 is 16 x 12 m of rooms on both sides of a corridor. In both the
landmark is a 0.4 m box drawn into the map.
"""

from __future__ import annotations

import os

import numpy as np

RES = 0.05
WALL = 0.1


def _draw(size, rects):
    w, h = int(round(size[0] / RES)), int(round(size[1] / RES))
    occ = np.zeros((h, w), dtype=bool)
    for x0, y0, x1, y1 in rects:
        r0, r1 = int(round(y0 / RES)), int(round(y1 / RES))
        c0, c1 = int(round(x0 / RES)), int(round(x1 / RES))
        occ[r0:r1, c0:c1] = True
    return occ


def _border(size):
    W, H = size
    return [(0, 0, W, WALL), (0, H - WALL, W, H), (0, 0, WALL, H), (W - WALL, 0, W, H)]


def _wall_x(x, y0, y1, doors):
    """A vertical wall at ``x`` from ``y0`` to ``y1`` with door gaps ``[(ya, yb), ...]``."""
    out, y = [], y0
    for a, b in sorted(doors):
        out.append((x - WALL / 2, y, x + WALL / 2, a))
        y = b
    out.append((x - WALL / 2, y, x + WALL / 2, y1))
    return out


def _wall_y(y, x0, x1, doors):
    out, x = [], x0
    for a, b in sorted(doors):
        out.append((x, y - WALL / 2, a, y + WALL / 2))
        x = b
    out.append((x, y - WALL / 2, x1, y + WALL / 2))
    return out


def _box(c, size=0.4):
    return (c[0] - size / 2, c[1] - size / 2, c[0] + size / 2, c[1] + size / 2)


WORLDS = {
    's1': {
        'size': (15.0, 10.0),
        'rects': lambda: _border((15.0, 10.0)) + _wall_x(9.0, 0.0, 10.0, [(4.0, 5.4)]) + [
            (2.0, 6.5, 4.5, 7.3), (5.5, 6.5, 7.5, 7.3),  # benches
            (2.0, 2.0, 4.0, 2.8), (5.6, 1.4, 6.4, 3.4),  # desks
            (11.0, 8.2, 13.5, 8.8), (12.6, 0.6, 14.4, 1.4),  # shelves
        ],
        'landmark': (13.0, 4.7),
        'goal_radius': 1.0,
        'start_region': (0.5, 0.5, 14.5, 9.5),
    },
    's2': {
        'size': (16.0, 12.0),
        'rects': lambda: (
            _border((16.0, 12.0))
            + _wall_y(7.0, 0.0, 16.0, [(2.0, 3.2), (7.5, 8.7), (13.0, 14.2)])
            + _wall_y(5.0, 0.0, 16.0, [(2.5, 3.7), (8.0, 9.2), (12.5, 13.7)])
            + _wall_x(5.5, 7.0, 12.0, []) + _wall_x(11.0, 7.0, 12.0, [])
            + _wall_x(5.5, 0.0, 5.0, []) + _wall_x(11.0, 0.0, 5.0, [])
            + [(1.0, 9.5, 3.0, 10.3), (7.0, 1.0, 9.5, 1.8), (12.5, 2.0, 13.3, 3.5),
               (7.5, 10.0, 9.5, 11.0)]
        ),
        'landmark': (14.2, 10.4),
        'goal_radius': 1.0,
        'start_region': (0.5, 0.5, 15.5, 11.5),
    },
}


def write_world(name, spec, folder):
    occ = _draw(spec['size'], spec['rects']() + [_box(spec['landmark'])])
    grey = np.where(occ, 0, 254).astype(np.uint8)[::-1]  # row 0 of the image is the top
    h, w = grey.shape
    with open(os.path.join(folder, f'{name}.pgm'), 'wb') as f:
        f.write(f'P5\n# rvmtd_ros world {name}\n{w} {h}\n255\n'.encode())
        f.write(grey.tobytes())
    with open(os.path.join(folder, f'{name}.yaml'), 'w') as f:
        f.write(f'image: {name}.pgm\nmode: trinary\nresolution: {RES}\n'
                f'origin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\n'
                f'free_thresh: 0.25\n')
    lx, ly = spec['landmark']
    with open(os.path.join(folder, f'{name}_task.yaml'), 'w') as f:
        f.write(f'name: {name}\nmap: {name}.yaml\nlandmark: [{lx}, {ly}]\n'
                f'landmark_size: [0.4, 0.4]\ngoal_radius: {spec["goal_radius"]}\n'
                f'start_region: {list(spec["start_region"])}\n')


def main():
    folder = os.path.dirname(os.path.abspath(__file__))
    for name, spec in WORLDS.items():
        write_world(name, spec, folder)
        print(f'wrote {name}.pgm, {name}.yaml, {name}_task.yaml')


if __name__ == '__main__':
    main()
