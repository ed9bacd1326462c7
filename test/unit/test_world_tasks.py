"""Worlds and their tasks: goals that no start can reach, starts outside the walls, the grid's
edge, maps without a goal."""

import math

import numpy as np
import pytest
from sim_bridge.maps import FREE, OCCUPIED, MapError, OccupancyMap
from sim_bridge.sensors import LaserSpec, RayCaster
from sim_bridge.world import World
from sim_bridge.worlds import load_world

RES = 0.05


def _world_files(tmp_path, blocks=(), task='', size=(6.0, 4.0), border=True):
    """A map (PGM + YAML) of ``size`` metres with walls two cells thick on its border and
    the ``blocks`` ``(x0, y0, x1, y1)`` (metres) filled; a task file with ``task`` added.

    :return: the task file's path.
    """
    w, h = int(round(size[0] / RES)), int(round(size[1] / RES))
    occ = np.zeros((h, w), dtype=bool)
    if border:
        occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    for x0, y0, x1, y1 in blocks:
        occ[int(round(y0 / RES)):int(round(y1 / RES)), int(round(x0 / RES)):int(round(x1 / RES))] \
            = True
    grey = np.where(occ[::-1], 0, 254).astype(np.uint8)  # image row 0 is the map's top
    (tmp_path / 'm.pgm').write_bytes(f'P5\n{w} {h}\n255\n'.encode() + grey.tobytes())
    (tmp_path / 'm.yaml').write_text(f'image: m.pgm\nresolution: {RES}\n'
                                     'origin: [0.0, 0.0, 0.0]\n')
    doc = ('map: m.yaml\nlandmark: [5.0, 2.0]\nlandmark_size: [0.4, 0.4]\ngoal_radius: 0.5\n'
           f'start_region: [0.0, 0.0, {size[0]}, {size[1]}]\n')
    path = tmp_path / 't.yaml'
    path.write_text(doc + task)
    return path


# a wall across the room at x = 3 m, with or without a 1.2 m doorway
WALL = (2.9, 0.0, 3.1, 4.0)
WALL_WITH_DOOR = [(2.9, 0.0, 3.1, 1.4), (2.9, 2.6, 3.1, 4.0)]


def _region(path, region):
    path.write_text(path.read_text().replace('start_region: [0.0, 0.0, 6.0, 4.0]',
                                             f'start_region: {region}'))
    return path


def test_a_goal_behind_a_doorway_is_accepted(tmp_path):
    path = _region(_world_files(tmp_path, WALL_WITH_DOOR), '[0.5, 0.5, 2.5, 3.5]')
    occ, task = load_world(str(path))
    assert task.goal == (5.0, 2.0) and task.start_mask.shape == occ.data.shape


@pytest.mark.parametrize('blocks, task, message', [
    ([WALL], '', "t.yaml: key 'landmark'.* no start in start_region"),
    ([], 'goal: [20.0, 2.0]\n', "t.yaml: key 'goal'.* off the map"),
    ([(4.0, 1.0, 6.0, 3.0)], '', "t.yaml: key 'landmark'.* inside an obstacle or walled off"),
])
def test_a_goal_no_start_can_reach_is_refused_at_load(tmp_path, blocks, task, message):
    # the starts are all in the room west of x = 2.8 m
    path = _region(_world_files(tmp_path, blocks, task), '[0.0, 0.0, 2.8, 4.0]')
    with pytest.raises(MapError, match=message) as err:
        load_world(str(path))
    assert '\n' not in str(err.value)


def test_a_start_region_without_room_for_the_robot_is_refused(tmp_path):
    path = _region(_world_files(tmp_path, [(0.0, 0.0, 2.0, 4.0)]), '[0.5, 0.5, 1.5, 3.5]')
    with pytest.raises(MapError, match=r"t.yaml: key 'start_region': no pose in "
                                       r'\[0.5, 0.5, 1.5, 3.5\] has room for the robot'):
        load_world(str(path))


def test_random_starts_lie_only_where_the_goal_can_be_reached(tmp_path):
    # a closed 2 x 2 m box (inside free) in the middle of the start region
    path = _world_files(tmp_path, [(1.0, 1.0, 3.2, 1.1), (1.0, 3.1, 3.2, 3.2),
                                   (1.0, 1.0, 1.1, 3.2), (3.1, 1.0, 3.2, 3.2)])
    from rvmtd_ros.nav_env import NavigationEnv

    env = NavigationEnv(str(path))
    assert env.task.goal == (5.0, 2.0)
    for seed in range(300):
        x, y = env.reset(seed=seed)[0]
        assert not (1.0 < x < 3.2 and 1.0 < y < 3.2), (seed, x, y)
    in_box = sum(1.1 < x < 3.1 and 1.1 < y < 3.1 for x, y in start_cells_of(path))
    assert in_box == 0


def start_cells_of(path):
    from sim_bridge.planning import clearance, start_cells

    occ, task = load_world(str(path))
    return start_cells(occ, task, spacing=0.25, clear=clearance(occ))


def test_a_task_goal_apart_from_the_landmark_is_the_one_navigated_to(tmp_path):
    from rvmtd_ros.nav_env import NavigationEnv

    env = NavigationEnv(str(_world_files(tmp_path, task='goal: [4.0, 3.0]\n')))
    assert env.task.goal == (4.0, 3.0) and env.world_task.landmark == (5.0, 2.0)


ARIA_ROOM = """2D-Map
MinPos: 0 0
MaxPos: 4000 3000
Cairn: Goal 3000 1500 90 "" ICON "dock"
LINES
0 0 4000 0
4000 0 4000 3000
4000 3000 0 3000
0 3000 0 0
DATA
2000 1000
"""


def test_aria_starts_are_inside_the_walls(tmp_path):
    from rvmtd_ros.nav_env import NavigationEnv

    # a pillar 2.5 m outside the east wall: the grid covers 2 m of free floor out there
    (tmp_path / 'w.map').write_text(ARIA_ROOM + '6500 1500\n')
    occ, task = load_world(str(tmp_path / 'w.map'))
    assert task.goal == (3.0, 1.5) and occ.extent[2] >= 7.0
    assert task.start_region == (0.0, 0.0, 6.5, 3.0)
    env = NavigationEnv(str(tmp_path / 'w.map'))
    for seed in range(200):
        x, y = env.reset(seed=seed)[0]
        assert 0.0 < x < 4.0 and 0.0 < y < 3.0, (seed, x, y)


def test_an_aria_goal_off_the_map_names_its_line(tmp_path):
    (tmp_path / 'w.map').write_text(ARIA_ROOM.replace('Goal 3000 1500', 'Goal 9000 1500'))
    with pytest.raises(MapError, match=r'w.map: line 4 \(Cairn: Goal\): .*off the map'):
        load_world(str(tmp_path / 'w.map'))


def test_a_map_without_a_goal_says_what_to_do_when_a_task_is_needed(tmp_path):
    (tmp_path / 'w.map').write_text(ARIA_ROOM.replace('Cairn: Goal', 'Cairn: Dock'))
    occ, task = load_world(str(tmp_path / 'w.map'))  # the simulator needs no goal
    assert task is None
    with pytest.raises(MapError, match=r"w.map: the map has no goal \(no 'Cairn: Goal' line\)"
                                       r'.*task file.*goal_x and goal_y') as err:
        load_world(str(tmp_path / 'w.map'), need_task=True)
    assert '\n' not in str(err.value)
    _world_files(tmp_path)
    with pytest.raises(MapError, match=r"m.yaml: a map without a task \(no 'landmark' key\)"):
        load_world(str(tmp_path / 'm.yaml'), need_task=True)
    from rvmtd_ros.nav_env import NavigationEnv

    with pytest.raises(MapError, match=r'w.map: the map has no goal'):
        NavigationEnv(str(tmp_path / 'w.map'))


def _open_floor(size=(4.0, 3.0)):
    return OccupancyMap(np.full((int(size[1] / RES), int(size[0] / RES)), FREE, np.int8), RES)


def test_the_grid_edge_is_an_obstacle_to_the_robot():
    w = World(_open_floor(), seed=0)
    w.reset(pose=(2.0, 1.5, 0.0))
    hit = False
    for _ in range(80):  # 8 s at top speed: 6 m, past the edge 2 m ahead
        w.command(w.robot.max_speed, 0.0)
        hit |= w.step(0.1)
    assert hit
    assert w.pose[0] + w.robot.length / 2 <= 4.0 + 0.01
    assert not w.pose_is_free(3.9, 1.5)  # and no start is drawn against it
    for _ in range(2000):
        x, y, _ = w.reset()
        assert w.robot.radius < x < 4.0 - w.robot.radius
        assert w.robot.radius < y < 3.0 - w.robot.radius


def test_the_grid_edge_is_an_obstacle_to_the_laser():
    occ = _open_floor()
    caster = RayCaster(occ)
    r = caster.cast(np.array([[1.0, 1.5], [1.0, 1.5], [1.0, 1.5]]),
                    np.array([0.0, math.pi, math.pi / 2]), 32.767)
    assert r == pytest.approx([3.0, 1.0, 1.5], abs=RES)
    scan = caster.laser((2.0, 1.5, 0.0), LaserSpec())
    assert np.isfinite(scan).all()
    # a walled map reads the same as before: its walls end every ray
    walled = _open_floor()
    walled.data[0, :] = walled.data[-1, :] = walled.data[:, 0] = walled.data[:, -1] = OCCUPIED
    r = RayCaster(walled).cast(np.array([[1.0, 1.5]]), np.array([0.0]), 32.767)
    assert r == pytest.approx([3.0 - RES], abs=RES)


def test_start_cells_compute_the_clearance_field_when_not_given():
    occ, task = load_world('s1')
    from sim_bridge.planning import clearance, start_cells

    given = start_cells(occ, task, spacing=1.0, clear=clearance(occ))
    assert len(given) > 80
    assert np.array_equal(start_cells(occ, task, spacing=1.0), given)


def _bad_world(tmp_path, name):
    """Write the broken world ``name`` next to a good map m.yaml; :return: its path."""
    _world_files(tmp_path)
    task = (tmp_path / 't.yaml').read_text()
    p = tmp_path / name
    files = {
        'origin_nan.yaml': 'image: m.pgm\nresolution: 0.05\norigin: [.nan, 0.0, 0.0]\n',
        'origin_far.yaml': 'image: m.pgm\nresolution: 0.05\norigin: [1e308, 0.0, 0.0]\n',
        'resolution_huge.yaml': 'image: m.pgm\nresolution: 1e300\norigin: [0.0, 0.0, 0.0]\n',
        'binary.yaml': b'\xff\xfe\x00 not text \x80',
        'binary_task.yaml': task.encode() + b'\xff\xfe',
        'missing_map_task.yaml': task.replace('m.yaml', 'none.yaml'),
        'map_is_folder_task.yaml': task.replace('m.yaml', 'sub'),
        'bad_size_task.yaml': task.replace('[0.4, 0.4]', '[-1, 0.4]'),
        'far.map': '2D-Map\nLINES\n0 0 1000 0\nDATA\n2000000000000 0\n',
    }
    (tmp_path / 'sub').mkdir(exist_ok=True)
    if name.startswith('folder'):
        p.mkdir()
    elif isinstance(files[name], bytes):
        p.write_bytes(files[name])
    else:
        p.write_text(files[name])
    return p


@pytest.mark.parametrize('name, message', [
    ('origin_nan.yaml', "key 'origin' must hold three finite numbers"),
    ('origin_far.yaml', 'x = 1e[+]308 m, further than 1e[+]06 m from 0'),
    ('resolution_huge.yaml', 'x = 1.2e[+]302 m, further than 1e[+]06 m from 0'),
    ('binary.yaml', 'not valid YAML'),
    ('binary_task.yaml', 'not valid YAML'),
    ('missing_map_task.yaml', "key 'map': .*none.yaml: map file does not exist"),
    ('map_is_folder_task.yaml', "key 'map': .*sub: map file is a folder"),
    ('bad_size_task.yaml', "key 'landmark_size' must hold 2 numbers > 0"),
    ('folder.yaml', 'folder.yaml: world file is a folder'),
    ('folder.map', 'folder.map: map file is a folder'),
    ('far.map', r'far.map: line 5: x = 2e[+]09 m, further than 1e[+]06 m from 0'),
])
def test_every_bad_world_gives_one_line_naming_the_file(tmp_path, name, message):
    path = _bad_world(tmp_path, name)
    with pytest.raises(MapError, match=message) as err:
        load_world(str(path))
    text = str(err.value)
    assert '\n' not in text and name in text.split(':')[0], text
