import numpy as np
from recording import record_episodes
from rvmtd_ros import plot


def test_fig5_draws_the_episodes_of_a_recorded_bag(ros, tmp_path, capsys):
    bag = tmp_path / 'bag'
    record_episodes(ros, bag)

    paths = plot.bag_trajectories(str(bag))  # a str, as the command line passes it
    assert len(paths) == 2
    for xy, outcome in paths:
        assert xy.ndim == 2 and xy.shape[1] == 2 and len(xy) > 1
        assert np.all((xy > 0) & (xy < [15.0, 10.0]))  # on S1's 15 x 10 m map
        assert outcome in ('goal', 'collision', 'timeout')
    out = tmp_path / 'fig5_bag.png'
    assert plot.main(['fig5', '--bag', str(bag), '--world', 's1', '--out', str(out)]) == 0
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert capsys.readouterr().out.strip() == str(out)


def test_fig5_with_a_missing_or_unreadable_bag_says_so(tmp_path, capsys):
    assert plot.main(['fig5', '--bag', str(tmp_path / 'none'), '--out',
                      str(tmp_path / 'f.png')]) == 2
    assert 'none: does not exist' in capsys.readouterr().err
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'metadata.yaml').write_text('not: a bag\n')
    assert plot.main(['fig5', '--bag', str(tmp_path / 'junk'), '--out',
                      str(tmp_path / 'f.png')]) == 2
    err = capsys.readouterr().err
    assert 'junk: not a readable bag' in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'f.png').exists()
