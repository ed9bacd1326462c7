"""rvmtd-train as a real process tree: signals, kill -9, a killed simulator, resuming."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rvmtd_core.persistence import load_model
from rvmtd_core.results import read_results

from .procs import wait_for


def _proc_info(pid):
    with open(f'/proc/{pid}/environ', 'rb') as f:
        env = dict(kv.split(b'=', 1) for kv in f.read().split(b'\0') if b'=' in kv)
    with open(f'/proc/{pid}/cmdline', 'rb') as f:
        return env, f.read()


def _run_pids(out):
    """Processes of the run into ``out``: those naming ``out`` on their command line (the
    learner, the recorder) or marked in their environment, and the simulators in their ROS
    domain."""
    info = {}
    for d in os.listdir('/proc'):
        if d.isdigit() and int(d) != os.getpid():
            try:
                info[int(d)] = _proc_info(d)
            except OSError:
                pass
    mine = {pid for pid, (env, cmd) in info.items()
            if env.get(b'RVMTD_TRAIN_OUT') == str(out).encode()
            or (str(out).encode() in cmd and b'rvmtd_ros.' in cmd and b'--ros-args' in cmd)}
    domains = {info[pid][0].get(b'ROS_DOMAIN_ID') for pid in mine}
    mine |= {pid for pid, (env, cmd) in info.items()
             if b'sim_bridge.simulator_node' in cmd and env.get(b'ROS_DOMAIN_ID') in domains}
    return sorted(mine)


def _rows(out):
    p = out / 'results.csv'
    try:
        return read_results(str(p)) if p.exists() else []
    except ValueError:
        return []


def _train(out, *extra, ignore_sigint=False, episodes=40):
    def preexec():
        if ignore_sigint:  # as a shell does for a background job
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    return subprocess.Popen(
        [sys.executable, '-m', 'rvmtd_ros.train', '--out', str(out), '--episodes',
         str(episodes), '--max-steps', '4', '--time-limit', '60', *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=preexec)


def _end(proc, timeout=30):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


def _bag_messages(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def _assert_stopped_cleanly(out, since):
    assert wait_for(lambda: not _run_pids(out), 10 - (time.monotonic() - since)), \
        f'processes of the run still alive: {_run_pids(out)}'
    learner, extra = load_model(out / 'model.npz')  # intact
    assert extra['episode'] == learner.episodes_ >= 1
    assert _bag_messages(out / 'bag')['/scan'] > 0  # readable: closed with its summary


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_or_sighup_stop_every_node_and_a_second_run_is_refused(tmp_path, sig):
    out = tmp_path / 'run'
    proc = _train(out)
    try:
        assert wait_for(lambda: len(_rows(out)) >= 1, 40), _end(proc, 1)
        assert len(_run_pids(out)) == 3  # simulator, learner, recorder
        second = _train(out)
        code, _, err = _end(second)
        assert code == 2 and f'{out} is in use by another rvmtd-train run' in err
        t0 = time.monotonic()
        proc.send_signal(sig)
        code, _, err = _end(proc)
        assert code == 128 + sig, err
        assert 'Traceback' not in err
        _assert_stopped_cleanly(out, t0)
        assert (out / 'summary.json').exists()
    finally:
        _end(proc, 1)


def test_sigint_when_started_with_it_ignored_and_a_second_ctrl_c(tmp_path):
    out = tmp_path / 'run'
    proc = _train(out, ignore_sigint=True)
    try:
        assert wait_for(lambda: len(_rows(out)) >= 1, 40), _end(proc, 1)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)  # impatient
        code, _, err = _end(proc)
        assert code == 130, err
        assert 'Traceback' not in err and 'already stopping' in err
        _assert_stopped_cleanly(out, t0)
        assert (out / 'summary.json').exists()
    finally:
        _end(proc, 1)


def test_kill_9_of_rvmtd_train_ends_its_nodes_and_a_rerun_resumes(tmp_path):
    out = tmp_path / 'run'
    proc = _train(out)
    try:
        assert wait_for(lambda: len(_rows(out)) >= 1, 40), _end(proc, 1)
        t0 = time.monotonic()
        proc.kill()
        proc.wait()
        _assert_stopped_cleanly(out, t0)
    finally:
        _end(proc, 1)
    done = load_model(out / 'model.npz')[1]['episode']
    rerun = _train(out)
    try:
        assert wait_for(lambda: len(_rows(out)) >= done + 1, 40), _end(rerun, 1)
        rerun.send_signal(signal.SIGTERM)  # (a normal end would spend its time on fig5)
        code, stdout, err = _end(rerun)
        assert code == 128 + signal.SIGTERM, err
    finally:
        _end(rerun, 1)
    episodes = [int(r['episode']) for r in _rows(out)]
    assert episodes == list(range(1, len(episodes) + 1))  # numbered on, none repeated
    assert len(episodes) > done
    assert f'resumed {out / "model.npz"}: {done} episodes done' in \
        (out / 'logs' / 'learner.log').read_text()


def test_a_killed_simulator_is_restarted_and_learning_carries_on(tmp_path):
    out = tmp_path / 'run'
    proc = _train(out)
    try:
        assert wait_for(lambda: len(_rows(out)) >= 1, 40), _end(proc, 1)
        node = {p: Path(f'/proc/{p}/cmdline').read_bytes() for p in _run_pids(out)}
        sims = [p for p, cmd in node.items() if b'simulator_node' in cmd]
        recs = [p for p, cmd in node.items() if b'recorder_node' in cmd]
        assert len(sims) == len(recs) == 1
        n = len(_rows(out))
        os.kill(sims[0], signal.SIGKILL)
        os.kill(recs[0], signal.SIGKILL)  # without a recorder the run goes on, too
        assert wait_for(lambda: len(_rows(out)) >= n + 2, 40), _end(proc, 1)
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        code, _, err = _end(proc)
        assert code == 128 + signal.SIGTERM, err
        assert 'the simulator exited (code -9); restarting it' in err
        assert 'the recorder exited (code -9' in err and 'carries on without a bag' in err
    finally:
        _end(proc, 1)
    episodes = [int(r['episode']) for r in _rows(out)]
    assert episodes == list(range(1, len(episodes) + 1))  # none lost, none twice
    assert load_model(out / 'model.npz')[1]['episode'] == len(episodes)
    assert 'restart 1' in (out / 'logs' / 'simulator.log').read_text()
