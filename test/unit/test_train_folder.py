"""rvmtd-train's checks of its input and output folder, before any node starts."""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
from rvmtd_core.persistence import save_model
from rvmtd_core.presets import make_learner
from rvmtd_core.results import RESULT_COLUMNS
from rvmtd_ros import train

HEADER = ','.join(RESULT_COLUMNS) + '\n'


def _row(ep, ret='-100.0'):
    return f'rvmtd,nav-s1,0,{ep},4,{ret},3,,0.1,,timeout,,\n'


def _main(capsys, *argv):
    code = train.main(list(argv))
    return code, capsys.readouterr().err


@pytest.fixture(autouse=True)
def _domain_locks(tmp_path, monkeypatch):
    # domain lock files of these tests stay in their own folder
    monkeypatch.setenv('TMPDIR', str(tmp_path))
    monkeypatch.setattr(tempfile, 'tempdir', None)


@pytest.mark.parametrize('bad, where', [
    (_row(2, 'lots'), 'line 3'),                   # not a number
    ('garbage\n', 'line 3'),                        # too few fields
    (_row(1), 'line 3'),                            # a repeated episode number
    (b'\xff\xfe\x00junk\n', 'line 3'),             # not text
])
def test_a_garbage_line_in_results_is_one_line_naming_file_and_line(tmp_path, capsys, bad,
                                                                    where):
    out = tmp_path / 'run'
    out.mkdir()
    data = (HEADER + _row(1)).encode() + (bad if isinstance(bad, bytes) else bad.encode())
    (out / 'results.csv').write_bytes(data)
    code, err = _main(capsys, '--out', str(out), '--no-bag', '--episodes', '3')
    assert code == 2
    assert err.count('\n') == 1 and 'Traceback' not in err
    assert f'{out / "results.csv"}, {where}' in err


def test_out_that_is_a_file_is_refused_clearly(tmp_path, capsys):
    f = tmp_path / 'afile'
    f.write_text('x')
    code, err = _main(capsys, '--out', str(f), '--no-bag')
    assert code == 2
    assert f'--out {f}: is a file, not a folder' in err


@pytest.mark.parametrize('value', ['500', '233', '-1', 'x'])
def test_domain_id_out_of_ros_range_is_refused(capsys, value):
    with pytest.raises(SystemExit) as exc:
        train.main(['--domain-id', value, '--no-bag'])
    assert exc.value.code == 2
    assert 'argument --domain-id: must be an integer in 0..232' in capsys.readouterr().err


def test_random_domain_is_wide_and_skips_those_other_runs_hold(tmp_path):
    assert len(train.RANDOM_DOMAINS) > 100
    assert 0 not in train.RANDOM_DOMAINS and max(train.RANDOM_DOMAINS) == 232
    held = [train.pick_domain(d, lock_dir=str(tmp_path))[1] for d in train.RANDOM_DOMAINS[:-1]]
    domain, fd = train.pick_domain(lock_dir=str(tmp_path))
    assert domain == train.RANDOM_DOMAINS[-1]  # the only one left
    with pytest.raises(train.TrainError, match='another rvmtd-train run'):
        train.pick_domain(domain, lock_dir=str(tmp_path))
    for f in held + [fd]:
        os.close(f)


def test_a_second_run_is_refused_and_a_dead_run_leaves_no_stuck_lock(tmp_path, capsys):
    out = tmp_path / 'run'
    out.mkdir()
    holder = subprocess.Popen([sys.executable, '-c', (
        'import sys, time; from rvmtd_ros.train import lock_out; lock_out(sys.argv[1]); '
        'print("locked", flush=True); time.sleep(60)'), str(out)], stdout=subprocess.PIPE,
        text=True)
    try:
        assert holder.stdout.readline().strip() == 'locked'
        code, err = _main(capsys, '--out', str(out), '--no-bag')
        assert code == 2
        assert f'{out} is in use by another rvmtd-train run (pid {holder.pid}' in err
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    fd = train.lock_out(str(out))  # the kernel released the dead run's lock
    os.close(fd)


def _model(path, method='gptd'):
    kernel = StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel())
    save_model(path, make_learner(method, kernel, 0.1), extra={'episode': 0})


@pytest.mark.parametrize('saved, argv, named', [
    ({'method': 'gptd', 'world': 's1', 'max_steps': 100, 'seed': 0}, ['--method', 'rvmtd'],
     '--method gptd (this run: rvmtd)'),
    ({'method': 'rvmtd', 'world': 's1', 'max_steps': 100, 'seed': 0}, ['--world', 's2'],
     '--world s1 (this run: s2)'),
    ({'method': 'rvmtd', 'world': 's1', 'max_steps': 50, 'seed': 0}, ['--seed', '3'],
     '--max-steps 50 (this run: 100), --seed 0 (this run: 3)'),
    (None, ['--method', 'rvmtd'], '--method gptd (this run: rvmtd)'),  # no run.json: the model
])
def test_a_resume_with_other_settings_is_refused_naming_them(tmp_path, capsys, saved, argv,
                                                             named):
    out = tmp_path / 'run'
    out.mkdir()
    _model(out / 'model.npz')
    if saved is not None:
        (out / 'run.json').write_text(json.dumps(saved))
    code, err = _main(capsys, '--out', str(out), '--no-bag', *argv)
    assert code == 2
    assert named in err and 'Traceback' not in err


def test_results_without_a_model_are_not_numbered_again(tmp_path, capsys):
    out = tmp_path / 'run'
    out.mkdir()
    (out / 'results.csv').write_text(HEADER + _row(1) + _row(2))
    code, err = _main(capsys, '--out', str(out), '--no-bag')
    assert code == 2
    assert 'has 2 episode(s) in results.csv but no model.npz' in err
    assert (out / 'results.csv').read_text() == HEADER + _row(1) + _row(2)  # nothing lost


def test_first_start_stores_the_settings(tmp_path, capsys):
    out = tmp_path / 'run'
    out.mkdir()
    (out / 'results.csv').write_text(HEADER + _row(1))
    _model(out / 'model.npz', 'rvmtd')
    t0 = time.monotonic()
    code, _ = _main(capsys, '--out', str(out), '--no-bag', '--episodes', '1')  # all done
    # no episode trained (only the final greedy evaluation ran: a generous bound for a
    # loaded host)
    assert code == 0 and time.monotonic() - t0 < 300
    assert (out / 'results.csv').read_text() == HEADER + _row(1)
    assert json.loads((out / 'run.json').read_text()) == {
        'method': 'rvmtd', 'world': 's1', 'max_steps': 100, 'seed': 0}


def test_an_out_that_cannot_be_created_is_refused_at_start(tmp_path, capsys):
    (tmp_path / 'afile').write_text('x')
    code, err = _main(capsys, '--out', str(tmp_path / 'afile' / 'run'), '--no-bag')
    assert code == 2
    assert 'cannot create the folder: Not a directory' in err
