"""rvmtd-train --robots N --simulators K: processes, a killed simulator, resuming."""

import os
import signal
import subprocess
import sys
from pathlib import Path

from rvmtd_core.persistence import load_model

from .procs import wait_for
from .test_train_command import _bag_messages, _end, _rows, _run_pids


def _train(out, *extra, episodes=60):
    return subprocess.Popen(
        [sys.executable, '-m', 'rvmtd_ros.train', '--out', str(out), '--episodes',
         str(episodes), '--max-steps', '4', '--time-limit', '90', *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _per_robot(out, robots):
    runs = [r['robot'] for r in _rows(out)]
    return [runs.count(str(k)) for k in range(robots)]


def test_robots_over_two_simulators_a_killed_one_restarts_while_the_others_go_on(tmp_path):
    out = tmp_path / 'run'
    # a budget the two robots left cannot use up while robot 2's simulator restarts (the
    # run is stopped below; its time limit still ends it)
    proc = _train(out, '--robots', '3', '--simulators', '2', episodes=100000)
    try:
        assert wait_for(lambda: min(_per_robot(out, 3)) >= 1, 60), _end(proc, 1)
        cmds = {p: Path(f'/proc/{p}/cmdline').read_bytes() for p in _run_pids(out)}
        sims = {p: c for p, c in cmds.items() if b'simulator_node' in c}
        assert len(sims) == 2 and len(cmds) == 4  # two simulators, learner, recorder
        second = next(p for p, c in sims.items() if b'robot_offset:=2' in c)
        n = _per_robot(out, 3)
        os.kill(second, signal.SIGKILL)  # robot_2's simulator
        # robots 0 and 1 go on while robot 2's simulator is restarted, then robot 2 too
        assert wait_for(lambda: _per_robot(out, 3)[0] >= n[0] + 3, 60), _end(proc, 1)
        assert wait_for(lambda: _per_robot(out, 3)[2] >= n[2] + 2, 60), _end(proc, 1)
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        code, stdout, err = _end(proc)
        assert code == 128 + signal.SIGTERM, err
        assert 'simulator 1 exited (code -9); restarting it' in err
        assert 'robot_2; the other robots go on' in err
        assert '3 robots in 2 simulator processes' in stdout
    finally:
        _end(proc, 1)
    episodes = [int(r['episode']) for r in _rows(out)]
    assert episodes == list(range(1, len(episodes) + 1))  # none lost, none twice
    learner, extra = load_model(out / 'model.npz')
    assert extra['episode'] == learner.episodes_ == len(episodes)
    assert sum(extra['robots'].values()) == len(episodes)
    assert 'restart 1' in (out / 'logs' / 'simulator_1.log').read_text()
    assert 'restart' not in (out / 'logs' / 'simulator_0.log').read_text()
    topics = _bag_messages(out / 'bag')
    assert all(topics.get(f'/robot_{k}/scan', 0) > 0 for k in range(3)), topics
    # a rerun resumes every robot's count (with another robot count, too)
    done = len(episodes)
    rerun = _train(out, '--robots', '2', episodes=done + 3)
    code, stdout, err = _end(rerun, 120)
    assert code == 0, err
    rows = _rows(out)
    assert [int(r['episode']) for r in rows] == list(range(1, done + 4))
    assert f'resumed {out / "model.npz"}: {done} episodes done' in \
        (out / 'logs' / 'learner.log').read_text()


def test_bad_robot_counts_are_refused_before_any_node_starts(tmp_path):
    for args, say in ((('--robots', '0'), '--robots must be >= 1'),
                      (('--robots', '2', '--simulators', '3'), '--simulators must be in 1..')):
        proc = _train(tmp_path / 'run', *args)
        code, _, err = _end(proc)
        assert code == 2 and say in err, err
    assert not (tmp_path / 'run').exists()
