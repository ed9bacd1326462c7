"""rvmtd-train --shared-world: passed to the one simulator, refused with several."""

from rvmtd_ros import train


def _params(*argv):
    args = train.build_parser().parse_args(list(argv))
    layout = train.spread(args.robots, args.simulators)
    return [train.simulator_params(args, layout, j, 0) for j in range(len(layout))]


def test_shared_world_reaches_the_simulator_and_is_off_by_default():
    (shared,) = _params('--robots', '4', '--shared-world', '--seed', '3')
    assert shared == {'world': 's1', 'lockstep': 'true', 'seed': 3, 'robots': 4,
                      'robot_offset': 0, 'bare_names': 'false', 'publish_clock': 'true',
                      'shared_world': 'true'}
    (alone,) = _params('--robots', '4', '--seed', '3')
    assert 'shared_world' not in alone
    assert {k: v for k, v in shared.items() if k != 'shared_world'} == alone
    assert [p['robots'] for p in _params('--robots', '5', '--simulators', '2')] == [3, 2]


def test_shared_world_over_several_simulators_is_refused_before_anything_starts(tmp_path,
                                                                                capsys):
    out = tmp_path / 'run'
    assert train.main(['--robots', '4', '--simulators', '2', '--shared-world', '--out',
                       str(out), '--no-bag']) == 2
    err = capsys.readouterr().err.strip()
    assert err == ('rvmtd-train: error: --shared-world needs --simulators 1 (one world is one '
                   'simulator process), got --simulators 2')
    assert not out.exists()
