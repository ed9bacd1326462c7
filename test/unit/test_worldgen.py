"""Generated worlds: reproducible from a seed, doorways as specified, every start able to
reach the goal (with the robot's disc, and with ``rvmtd-worldgen`` in the step model),
files in the task-file schema."""

import os

import numpy as np
import pytest
from rvmtd_ros.evaluate import evaluation_starts
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.worlds import main as worlds_main
from rvmtd_ros.worlds import step_model_check
from sim_bridge.maps import load_task
from sim_bridge.worldgen import door_width_of, draw, generate, task_of, unreachable_starts, write
from sim_bridge.worlds import load_world


def test_a_seed_gives_one_world_and_another_seed_another():
    a, occ_a, _ = generate(5)
    b, occ_b, _ = generate(5)
    c, occ_c, _ = generate(6)
    assert np.array_equal(occ_a.data, occ_b.data) and a.landmark == b.landmark
    assert not np.array_equal(occ_a.data, occ_c.data)


@pytest.mark.parametrize('seed', [1, 2, 3, 11])
def test_rooms_doorways_and_reachability(seed):
    spec, occ, task = generate(seed)
    assert len(spec.rooms) >= 2 and len(spec.doors) == len(spec.rooms) - 1
    for x0, y0, x1, y1 in spec.doors:
        width = door_width_of((x0, y0, x1, y1))
        assert 1.0 - 1e-9 <= width <= 1.6 + 1e-9
        # the gap is free on the map
        assert occ.is_free(np.array([(x0 + x1) / 2]), np.array([(y0 + y1) / 2])).all()
    bad, n = unreachable_starts(occ, task)
    assert n > 0 and len(bad) == 0
    # the landmark lies in one of the rooms, the start region is one of the rooms
    assert any(r[0] < spec.landmark[0] < r[2] and r[1] < spec.landmark[1] < r[3]
               for r in spec.rooms)
    assert tuple(spec.start_region) in {tuple(round(v, 2) for v in r) for r in spec.rooms}


def test_the_reachability_check_finds_a_sealed_room():
    spec, _, _ = generate(2)
    # close every doorway: the starts of another room can no longer reach the goal
    sealed = type(spec)(**{**spec.__dict__, 'rects': spec.rects + list(spec.doors)})
    occ, task = draw(sealed), task_of(sealed)
    goal_room = next(r for r in spec.rooms if r[0] < spec.landmark[0] < r[2]
                     and r[1] < spec.landmark[1] < r[3])
    bad, n = unreachable_starts(occ, task)
    if tuple(spec.start_region) == tuple(round(v, 2) for v in goal_room):
        assert len(bad) == 0
    else:
        assert n > 0 and len(bad) == n


def test_files_load_as_a_task_and_an_environment(tmp_path):
    spec, occ, _ = generate(3, name='w3')
    path = write(spec, str(tmp_path))
    task = load_task(path)
    assert task.landmark == spec.landmark and task.start_region == spec.start_region
    loaded, t2 = load_world(path)
    assert np.array_equal(loaded.occupied, occ.occupied) and t2.goal_radius == 1.0
    env = NavigationEnv(path)
    s, info = env.reset(seed=0)
    x0, y0, x1, y1 = spec.start_region
    assert x0 <= s[0] <= x1 and y0 <= s[1] <= y1 and info['action_mask'].shape == (8,)
    assert (tmp_path / 'w3.pgm').stat().st_size < 100_000


def test_a_world_four_times_s1s_area():
    spec, occ, task = generate(4, size=(30.0, 20.0))
    assert occ.width * occ.height * occ.resolution ** 2 == pytest.approx(4 * 15 * 10)
    bad, n = unreachable_starts(occ, task)
    assert n > 0 and len(bad) == 0


def test_bad_sizes_and_doorways_are_refused():
    with pytest.raises(ValueError, match='size'):
        generate(1, size=(2.0, 10.0))
    with pytest.raises(ValueError, match='door_width'):
        generate(1, door_width=(0.8, 1.2))


def test_a_further_check_draws_again_and_keeps_the_worlds_it_accepts():
    """``accept`` sees each draw that passed the disc's check; a refused draw is drawn
    again, an accepted first draw is the world without the check, and when every draw is
    refused the error gives the check's reason."""
    plain, occ_plain, _ = generate(5)
    seen = []

    def second_only(spec, occ, task):
        seen.append(occ.data.copy())
        return None if len(seen) == 2 else 'not the second draw'

    again, occ_again, _ = generate(5, accept=second_only)
    assert len(seen) == 2 and np.array_equal(seen[0], occ_plain.data)
    assert np.array_equal(occ_again.data, seen[1])
    assert not np.array_equal(occ_again.data, occ_plain.data)
    first, occ_first, _ = generate(5, accept=lambda *a: None)
    assert np.array_equal(occ_first.data, occ_plain.data) and first.landmark == plain.landmark
    with pytest.raises(ValueError, match='seed 5: no world passed the checks in 3 draws.*'
                       'never'):
        generate(5, attempts=3, accept=lambda *a: 'never')


def test_the_step_model_check_redraws_a_world_its_compass_steps_cannot_solve(
        tmp_path, capsys, monkeypatch):
    """Seed 4's first draw passes the disc's check, but no start reaches the goal with the
    task's compass steps (its doorways stop them); ``rvmtd-worldgen`` draws again until the
    step model's optimum reaches the goal from the starts asked for."""
    cache = str(tmp_path / 'cache')
    monkeypatch.setenv('RVMTD_OPTIMUM_CACHE', cache)
    spec, _, _ = generate(4)
    assert step_model_check(30)(spec, draw(spec), task_of(spec)) == (
        '0 start cells reach the goal within 100 compass steps in the step model, 30 needed '
        '(--min-starts)')
    out = tmp_path / 'w'
    assert worlds_main(['--seed', '4', '--out', str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == 'gen4: 0 of 30 starts reach the goal in the step model'
    assert lines[-2] == 'gen4: 30 of 30 starts reach the goal in the step model'
    env = NavigationEnv(str(out / 'gen4_task.yaml'))
    assert len(evaluation_starts(env, 30).optimal) == 30
    assert len(os.listdir(cache)) == 2  # each draw's optimum, for the runs that follow
    with pytest.raises(ValueError, match='min_starts must be a whole number'):
        step_model_check(0)


def test_the_command_takes_the_doorway_widths(tmp_path, capsys):
    from sim_bridge.worldgen import main as gen_main
    assert gen_main(['--seed', '2', '--door-width', '1.3', '1.4', '--out', str(tmp_path)]) == 0
    task = load_task(str(tmp_path / 'gen2_task.yaml'))
    spec, _, _ = generate(2, door_width=(1.3, 1.4))
    assert task.landmark == spec.landmark
    widths = [door_width_of(d) for d in spec.doors]
    assert all(1.3 - 1e-9 <= w <= 1.4 + 1e-9 for w in widths)
    printed = ', '.join(f'{w:.2f}' for w in widths)
    assert f'{len(widths)} doorways ({printed} m)' in capsys.readouterr().out
    assert gen_main(['--seed', '2', '--door-width', '0.8', '1.2', '--out', str(tmp_path)]) == 1
    assert 'door_width must be (least, most) with 1.0 <= least <= most' in capsys.readouterr().err
