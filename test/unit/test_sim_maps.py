import numpy as np
import pytest
from sim_bridge.maps import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    MapError,
    load_map_yaml,
    load_task,
    parse_aria_map,
    rasterise_aria,
)


def _pgm(path, grey):
    grey = np.asarray(grey, dtype=np.uint8)
    h, w = grey.shape
    path.write_bytes(f'P5\n{w} {h}\n255\n'.encode() + grey.tobytes())


def _yaml(path, **kw):
    doc = {'image': 'm.pgm', 'resolution': 0.5, 'origin': '[1.0, 2.0, 0.0]', 'negate': 0,
           'occupied_thresh': 0.65, 'free_thresh': 0.25}
    doc.update(kw)
    path.write_text(''.join(f'{k}: {v}\n' for k, v in doc.items() if v is not None))
    return path


# top row first, as in the image file: black (0), white (254), grey (128), mid-dark (64)
IMAGE = [[0, 254, 128],
         [254, 64, 200]]


def test_trinary_flips_rows_and_applies_thresholds(tmp_path):
    _pgm(tmp_path / 'm.pgm', IMAGE)
    m = load_map_yaml(_yaml(tmp_path / 'm.yaml'))
    # p = (255 - grey) / 255: 0 -> 1.0 occ, 254 -> 0.004 free, 128 -> 0.498 unknown,
    # 64 -> 0.749 occ, 200 -> 0.216 free. Row 0 of the grid is the image's bottom row.
    assert m.data.tolist() == [[FREE, OCCUPIED, FREE], [OCCUPIED, FREE, UNKNOWN]]
    assert m.resolution == 0.5 and m.origin == (1.0, 2.0, 0.0)
    assert m.is_free(1.25, 2.25) and not m.is_free(1.75, 2.25)  # lower-left cell free
    assert not m.is_free(1.25, 2.75)  # upper-left: the black pixel
    assert not m.is_free(0.0, 0.0)  # off the map


def test_negate_inverts_the_grey_scale(tmp_path):
    _pgm(tmp_path / 'm.pgm', IMAGE)
    m = load_map_yaml(_yaml(tmp_path / 'm.yaml', negate=1))
    # p = grey / 255: 0 -> free, 254 -> occ, 128 -> unknown, 64 -> 0.25 unknown, 200 -> occ
    assert m.data.tolist() == [[OCCUPIED, UNKNOWN, OCCUPIED], [FREE, OCCUPIED, UNKNOWN]]


def test_scale_and_raw_modes(tmp_path):
    _pgm(tmp_path / 'm.pgm', IMAGE)
    m = load_map_yaml(_yaml(tmp_path / 'm.yaml', mode='scale'))
    p = (255 - 128) / 255
    assert m.data[1, 2] == round(99 * (p - 0.25) / 0.4)
    assert m.data[1, 0] == OCCUPIED and m.data[0, 0] == FREE
    _pgm(tmp_path / 'm.pgm', [[0, 50, 100, 101, 255]])
    m = load_map_yaml(_yaml(tmp_path / 'm.yaml', mode='raw'))
    assert m.data.tolist() == [[0, 50, 100, -1, -1]]


@pytest.mark.parametrize('change, message', [
    (dict(image=None), "missing key 'image'"),
    (dict(resolution=None), "missing key 'resolution'"),
    (dict(resolution=-1), "'resolution' must be > 0"),
    (dict(resolution='abc'), "'resolution' must be a number"),
    (dict(origin='[1, 2]'), "'origin' must be"),
    (dict(mode='fancy'), "'mode' must be trinary, scale or raw"),
    (dict(free_thresh=0.9), 'thresholds'),
    (dict(negate=3), "'negate' must be 0 or 1"),
    (dict(image='none.pgm'), 'none.pgm: map image does not exist'),
])
def test_malformed_map_yaml_names_file_key_and_expectation(tmp_path, change, message):
    _pgm(tmp_path / 'm.pgm', IMAGE)
    path = _yaml(tmp_path / 'm.yaml', **change)
    with pytest.raises(MapError, match=message) as err:
        load_map_yaml(path)
    assert 'm.yaml' in str(err.value) or 'none.pgm' in str(err.value)


def test_missing_garbled_and_non_image_files(tmp_path):
    with pytest.raises(MapError, match='does not exist'):
        load_map_yaml(tmp_path / 'nope.yaml')
    (tmp_path / 'bad.yaml').write_text('image: [unclosed\n')
    with pytest.raises(MapError, match='not valid YAML'):
        load_map_yaml(tmp_path / 'bad.yaml')
    (tmp_path / 'm.pgm').write_text('not an image')
    with pytest.raises(MapError, match='not a readable image'):
        load_map_yaml(_yaml(tmp_path / 'm.yaml'))


ARIA = """2D-Map
MinPos: 0 0
MaxPos: 4000 3000
NumPoints: 2
LineMinPos: 0 0
LineMaxPos: 4000 3000
NumLines: 4
Cairn: Goal 3000 1500 90 "" ICON "landmark"
LINES
0 0 4000 0
4000 0 4000 3000
4000 3000 0 3000
0 3000 0 0
DATA
2000 1000
2000 1050
"""


def test_aria_map_import(tmp_path):
    (tmp_path / 'w.map').write_text(ARIA)
    aria = parse_aria_map(tmp_path / 'w.map')
    assert aria.lines.shape == (4, 4) and aria.points.shape == (2, 2)
    assert aria.goals['landmark'] == pytest.approx((3.0, 1.5, np.pi / 2))
    m = rasterise_aria(aria, resolution=0.1, margin=0.5)
    assert not m.is_free(2.0, 0.0)  # the bottom wall
    assert not m.is_free(2.0, 1.0)  # a DATA point
    assert m.is_free(1.0, 1.5)  # inside the room
    assert m.is_free(-0.3, 1.5)  # the free margin outside


def test_malformed_aria_files_name_the_line(tmp_path):
    (tmp_path / 'a.map').write_text('Map of nothing\n')
    with pytest.raises(MapError, match='line 1: expected the header 2D-Map'):
        parse_aria_map(tmp_path / 'a.map')
    (tmp_path / 'b.map').write_text('2D-Map\nLINES\n0 0 10\n')
    with pytest.raises(MapError, match='b.map: line 3: expected 4 integers'):
        parse_aria_map(tmp_path / 'b.map')
    (tmp_path / 'c.map').write_text('2D-Map\nDATA\n10 abc\n')
    with pytest.raises(MapError, match='line 3'):
        parse_aria_map(tmp_path / 'c.map')


def test_task_files_are_validated(tmp_path):
    good = 'map: s.yaml\nlandmark: [1, 2]\nlandmark_size: [0.4, 0.4]\ngoal_radius: 1\n' \
           'start_region: [0, 0, 5, 5]\n'
    (tmp_path / 't.yaml').write_text(good)
    t = load_task(tmp_path / 't.yaml')
    assert t.landmark == (1.0, 2.0) and t.map_yaml == str(tmp_path / 's.yaml')
    (tmp_path / 't.yaml').write_text(good.replace('[0, 0, 5, 5]', '[5, 0, 0, 5]'))
    with pytest.raises(MapError, match="t.yaml: key 'start_region'"):
        load_task(tmp_path / 't.yaml')
    (tmp_path / 't.yaml').write_text(good.replace('goal_radius: 1', 'goal_radius: -1'))
    with pytest.raises(MapError, match="'goal_radius' must be > 0"):
        load_task(tmp_path / 't.yaml')


def _one_line(err):
    text = str(err.value)
    assert '\n' not in text, text
    return text


def test_an_image_too_large_for_memory_is_refused_before_it_is_decoded(tmp_path):
    # 20000 x 20000 declared in the header, a few bytes of data: PIL's bomb check fires
    (tmp_path / 'm.pgm').write_bytes(b'P5\n20000 20000\n255\n' + bytes(100))
    with pytest.raises(MapError, match='m.pgm: .*limit') as err:
        load_map_yaml(_yaml(tmp_path / 'm.yaml'))
    assert 'RVMTD_MAX_MAP_CELLS' in _one_line(err)
    # 5000 x 5000: under PIL's limit, over the default of 4000 x 4000 cells
    (tmp_path / 'm.pgm').write_bytes(b'P5\n5000 5000\n255\n' + bytes(100))
    with pytest.raises(MapError, match=r'm.pgm: the image is 5000 x 5000 cells, more than '
                                       r'the limit of 16000000'):
        load_map_yaml(_yaml(tmp_path / 'm.yaml'))


def test_the_cell_limit_can_be_changed(tmp_path, monkeypatch):
    _pgm(tmp_path / 'm.pgm', np.full((50, 60), 254))
    path = _yaml(tmp_path / 'm.yaml')
    with pytest.raises(MapError, match='the image is 60 x 50 cells'):
        load_map_yaml(path, max_cells=2999)
    assert load_map_yaml(path, max_cells=3000).data.shape == (50, 60)
    monkeypatch.setenv('RVMTD_MAX_MAP_CELLS', '2999')
    with pytest.raises(MapError, match='limit of 2999 cells'):
        load_map_yaml(path)
    monkeypatch.setenv('RVMTD_MAX_MAP_CELLS', 'lots')
    with pytest.raises(MapError, match="RVMTD_MAX_MAP_CELLS must be a positive integer, got "
                                       "'lots'"):
        load_map_yaml(path)


@pytest.mark.parametrize('change, line', [
    (('4000 3000 0 3000', '4000 3000 0 300000000'), 12),  # a coordinate 300 km away
    (('4000 3000 0 3000', '4000 3000 0 1e400'), 12),  # no number at all (infinite)
    (('MaxPos: 4000 3000', 'MaxPos: 400000000 3000'), 3),  # 400 km
    (('2000 1050', '-90000000000000000000 1050'), 16),  # further than 1,000 km
])
def test_aria_maps_too_large_name_the_line(tmp_path, change, line):
    (tmp_path / 'w.map').write_text(ARIA.replace(*change))
    with pytest.raises(MapError, match=f'w.map: line {line}: ') as err:
        rasterise_aria(parse_aria_map(tmp_path / 'w.map'), resolution=0.05)
    assert any(w in _one_line(err) for w in ('limit', 'not finite', 'further than'))


def test_aria_data_beyond_max_pos_is_drawn_where_it_is(tmp_path):
    # MaxPos says 4 x 3 m, but a DATA point lies at x = 6 m: the grid grows to hold it,
    # instead of squashing it into a wall on the grid's last column
    (tmp_path / 'w.map').write_text(ARIA + '6000 1500\n')
    m = rasterise_aria(parse_aria_map(tmp_path / 'w.map'), resolution=0.1, margin=0.5)
    assert m.extent[2] >= 6.5
    assert not m.is_free(6.0, 1.5)
    assert m.is_free(4.45, 1.5) and m.is_free(5.5, 1.5)


TASK = ('map: s.yaml\nlandmark: [1, 2]\nlandmark_size: [0.4, 0.4]\ngoal_radius: 1\n'
        'start_region: [0, 0, 5, 5]\n')


def test_a_task_goal_defaults_to_the_landmark_and_may_be_set_apart(tmp_path):
    (tmp_path / 't.yaml').write_text(TASK)
    assert load_task(tmp_path / 't.yaml').goal == (1.0, 2.0)
    (tmp_path / 't.yaml').write_text(TASK + 'goal: [3.5, 2.25]\n')
    t = load_task(tmp_path / 't.yaml')
    assert t.goal == (3.5, 2.25) and t.landmark == (1.0, 2.0)
    (tmp_path / 't.yaml').write_text(TASK + 'goal: [3.5, .nan]\n')
    with pytest.raises(MapError, match="t.yaml: key 'goal' must be finite"):
        load_task(tmp_path / 't.yaml')


def test_unknown_task_keys_are_refused_by_name(tmp_path):
    (tmp_path / 't.yaml').write_text(TASK + 'goal_radus: 2\nstart: [1, 1]\n')
    with pytest.raises(MapError) as err:
        load_task(tmp_path / 't.yaml')
    text = _one_line(err)
    assert 't.yaml: unknown keys goal_radus, start' in text
    assert 'goal_radius' in text.split('known:')[1]  # and lists the keys it knows


@pytest.mark.parametrize('world, goal', [('s1', (13.0, 4.7)), ('s2', (14.2, 10.4))])
def test_built_in_tasks_keep_their_goal(world, goal):
    from sim_bridge.worlds import load_world

    _, task = load_world(world)
    assert task.goal == task.landmark == goal
