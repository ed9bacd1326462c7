import csv
import json

from rvmtd_core.experiment import main
from rvmtd_ros.task import NavigationConfig


def test_experiment_writes_results_summary_and_overlaid_plots(tmp_path, capsys):
    out = tmp_path / 'run'
    common = ['--env', 'mountain-car', '--episodes', '2', '--seeds', '2', '--out', str(out),
              '--no-progress']
    assert main(common + ['--method', 'gptd']) == 0
    assert main(common + ['--method', 'rvmtd-paper']) == 0
    with open(out / 'results.csv') as f:
        rows = list(csv.DictReader(f))
    for col in ('method', 'env', 'seed', 'episode', 'steps', 'return', 'dictionary_size',
                'relevance_vectors', 'wall_s'):
        assert col in rows[0]
    assert len(rows) == 8
    assert {r['method'] for r in rows} == {'gptd', 'rvmtd-paper'}
    assert all(r['relevance_vectors'] == '' for r in rows if r['method'] == 'gptd')
    assert all(r['relevance_vectors'] != '' for r in rows if r['method'] == 'rvmtd-paper')
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['mountain-car/gptd']['seeds'] == 2
    assert 'mountain-car/rvmtd-paper' in summary
    assert (out / 'steps.png').stat().st_size > 1000
    assert (out / 'return.png').stat().st_size > 1000
    # rerunning a method replaces its rows rather than duplicating them
    assert main(common + ['--method', 'gptd']) == 0
    with open(out / 'results.csv') as f:
        assert len(list(csv.DictReader(f))) == 8
    assert 'results:' in capsys.readouterr().out


def test_experiment_refuses_bad_arguments(tmp_path, capsys):
    assert main(['--env', 'nowhere', '--out', str(tmp_path), '--no-progress']) == 2
    assert 'unknown env' in capsys.readouterr().err
    assert main(['--episodes', '0', '--out', str(tmp_path), '--no-progress']) == 2
    assert main(['--state-var', '-1', '1', '--out', str(tmp_path), '--no-progress']) == 2


def _learner_opts_of(argv, tmp_path, monkeypatch):
    """The learner options ``rvmtd-experiment argv`` would train its first seed with."""
    import pytest
    from rvmtd_core import experiment as core
    from rvmtd_ros.experiment import PRESETS
    seen = []

    class Stop(Exception):
        pass

    def fake_run_seed(*args, learner_opts, **kwargs):
        seen.append(learner_opts)
        raise Stop

    monkeypatch.setattr(core, 'run_seed', fake_run_seed)
    args = core.build_parser().parse_args(argv + ['--out', str(tmp_path), '--no-progress'])
    with pytest.raises(Stop):
        core.run_experiment(args, PRESETS)
    return seen[-1]


def test_targets_default_to_the_tasks_and_can_be_chosen(tmp_path, monkeypatch):
    for argv, want in ((['--env', 'mountain-car'], 'lambda'), (['--env', 'nav-s1'], 'joint'),
                       (['--env', 'nav-s2', '--targets', 'lambda'], 'lambda')):
        assert _learner_opts_of(argv, tmp_path, monkeypatch)['targets'] == want


def test_the_forgetting_defaults_to_the_tasks_and_the_flag_changes_it(tmp_path, monkeypatch):
    """Cart pole learns without forgetting, mountain car with RVMTD's 0.999 per step, and
    ``--forget`` sets it for either."""
    from rvmtd_core.rvmtd import RVMTDConfig
    for argv, want in ((['--env', 'cart-pole'], 1.0),
                       (['--env', 'mountain-car'], RVMTDConfig.forget),
                       (['--env', 'cart-pole', '--forget', '0.99'], 0.99)):
        assert _learner_opts_of(argv, tmp_path, monkeypatch)['forget'] == want, argv


def test_the_navigation_presets_exploration_reaches_the_learner_flags_over_it(tmp_path,
                                                                             monkeypatch):
    """``rvmtd-experiment --env nav-s1`` trains with the navigation preset's options (its
    exploration: visits, cells, cuts), as the learner node and the benches do; a flag
    changes only what it names."""
    from rvmtd_ros.experiment import NAV_LEARNER_OPTS
    seen = [_learner_opts_of(argv, tmp_path, monkeypatch)
            for argv in (['--env', 'nav-s1'], ['--env', 'nav-s1', '--forget', '0.99'])]
    assert {k: seen[0][k] for k in NAV_LEARNER_OPTS} == NAV_LEARNER_OPTS
    assert seen[0]['forget'] == NAV_LEARNER_OPTS['forget'] != 0.99
    assert seen[1]['forget'] == 0.99
    others = {k: v for k, v in NAV_LEARNER_OPTS.items() if k != 'forget'}
    assert {k: seen[1][k] for k in others} == others


def test_any_task_file_is_an_experiment_env_and_the_core_presets_are_read_only():
    import os

    import pytest
    from rvmtd_core.presets import PRESETS as CORE
    from rvmtd_ros.experiment import PRESETS, get_preset
    from sim_bridge.worlds import maps_dir

    path = os.path.join(maps_dir(), 's2_task.yaml')
    assert f'nav:{path}' in PRESETS and 'nav:' not in PRESETS
    env = get_preset(f'nav:{path}').make_env()
    assert env.task.goal == get_preset('nav-s2').make_env().task.goal
    with pytest.raises(ValueError, match='unknown env'):
        get_preset('nav-s3')
    with pytest.raises(TypeError):
        CORE['mine'] = CORE['mountain-car']


def test_results_rows_appended_one_at_a_time_read_back_whole(tmp_path):
    from rvmtd_core.results import RESULT_COLUMNS, append_result, read_results

    path = str(tmp_path / 'results.csv')
    append_result(path, {'method': 'gptd', 'episode': 1, 'relevance_vectors': None})
    append_result(path, {'method': 'gptd', 'episode': 2, 'steps': 7})
    rows = read_results(path)
    assert [r['episode'] for r in rows] == ['1', '2'] and rows[1]['steps'] == '7'
    assert rows[0]['relevance_vectors'] == '' and list(rows[0]) == list(RESULT_COLUMNS)


def test_navigation_summaries_carry_the_greedy_policy_against_the_optimum(tmp_path):
    import json

    from rvmtd_ros.experiment import main as nav_main

    out = tmp_path / 'nav'
    assert nav_main(['--env', 'nav-s1', '--method', 'gptd', '--episodes', '1', '--seeds', '2',
                     '--out', str(out), '--eval-every', '0', '--no-plots',
                     '--no-progress']) == 0
    entry = json.loads((out / 'summary.json').read_text())['nav-s1/gptd']
    for key in ('greedy_reach', 'greedy_within_10pct'):
        assert 0.0 <= entry[key] <= 1.0
        assert entry[key] == sum(p[key] for p in entry['per_seed']) / 2
    ratio = entry['greedy_steps_over_optimal']
    assert ratio is None or ratio >= 1.0  # never fewer steps than the fewest possible
    assert all(p['greedy_starts'] == 30 for p in entry['per_seed'])
    assert entry['greedy_loop_cell'] == NavigationConfig.loop_cell > 0  # the deployment


def test_the_faithful_variant_trains_on_the_navigation_preset(tmp_path):
    """``rvmtd-paper`` takes the navigation preset's options, the exploitation of the
    deployed values among them, though its targets have no optimism to stop."""
    from rvmtd_ros.experiment import main as nav_main

    out = tmp_path / 'paper'
    assert nav_main(['--env', 'nav-s1', '--method', 'rvmtd-paper', '--episodes', '2',
                     '--seeds', '1', '--out', str(out), '--eval-every', '0', '--no-plots',
                     '--no-progress']) == 0
    with open(out / 'results.csv', newline='') as f:
        rows = list(csv.DictReader(f))
    assert [int(r['episode']) for r in rows] == [1, 2]
    assert all(int(r['steps']) > 0 for r in rows)


def test_rvmtd_train_evaluates_the_saved_model(tmp_path, capsys):
    from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
    from rvmtd_core.persistence import save_model
    from rvmtd_core.presets import make_learner
    from rvmtd_ros import train

    kernel = StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel())
    save_model(str(tmp_path / 'model.npz'), make_learner('gptd', kernel, 0.1))
    ev, f = train._evaluate('s1', str(tmp_path / 'model.npz'))
    assert 0.0 <= f['greedy_reach'] <= 1.0 and f['greedy_starts'] == 30 == len(ev.paths)
    assert 'evaluation starts: reaches the goal from' in capsys.readouterr().out
    from rvmtd_ros.plot import fig5

    png = fig5('s1', str(tmp_path / 'fig5.png'), evaluation=ev)
    assert open(png, 'rb').read(8) == b'\x89PNG\r\n\x1a\n'
    (tmp_path / 'bad.npz').write_bytes(b'not a model')
    assert train._evaluate('s1', str(tmp_path / 'bad.npz')) == (None, None)


def test_the_navigation_kernel_moves_pairs_by_the_action_shift():
    import numpy as np
    import pytest
    from rvmtd_ros.experiment import NavigationEnv, nav_kernel_parts, nav_preset

    env = NavigationEnv('s1')
    plain = nav_preset('s1', action_shift=0.0).kernel(env)
    assert plain.action_shifts is None
    np.testing.assert_allclose(nav_preset('s1').kernel(env).action_shifts,
                               nav_preset('s1', action_shift=0.5).kernel(env).action_shifts)
    k = nav_preset('s1', action_similarities=[1, 1, 1, 1, 1], action_shift=0.5).kernel(env)
    # east from (0, 0) and west from (1, 0) both end at (0.5, 0): the same afterstate
    assert k(np.zeros((1, 2)), [0], np.array([[1.0, 0.0]]), [4])[0, 0] == pytest.approx(1.0)
    assert plain(np.zeros((1, 2)), [0], np.array([[1.0, 0.0]]), [4])[0, 0] == 0.0
    for bad in (-0.1, float('nan')):
        with pytest.raises(ValueError, match='action_shift'):
            nav_kernel_parts(action_shift=bad)


def test_the_learner_node_trains_with_every_option_of_the_navigation_preset():
    """Each option of the headless navigation preset is a learner node parameter with the
    same default, so ``ros2 run`` and ``rvmtd-train`` learn as the benches do."""
    from rvmtd_ros.experiment import NAV_LEARNER_OPTS
    from rvmtd_ros.learner_node import LEARNER_PARAMS, PARAMS
    defaults = {p.name: p.default for p in PARAMS}
    missing = sorted(set(NAV_LEARNER_OPTS) - set(LEARNER_PARAMS))
    assert not missing, f'navigation options the learner node does not take: {missing}'
    assert {k: defaults[k] for k in NAV_LEARNER_OPTS} == NAV_LEARNER_OPTS
