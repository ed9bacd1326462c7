"""Simulator and learner as real processes: kill -9 and restart, start order, outages."""

import os
import signal
import time

from rvmtd_core.persistence import load_model
from rvmtd_core.results import read_results

from .procs import start, stop, wait_for


def _rows(path):
    return read_results(path) if os.path.exists(path) else []


def _saved_episodes(path):
    return load_model(path)[1]['episode'] if os.path.exists(path) else 0


def _learner(tmp_path, episodes):
    return start('rvmtd_ros.learner_node', '-p', f'episodes:={episodes}', '-p', 'max_steps:=4',
                 '-p', f'model_path:={tmp_path / "model.npz"}',
                 '-p', f'results_path:={tmp_path / "results.csv"}', '-p', 'sensor_timeout:=1.0')


def test_killed_learner_resumes_and_loses_no_completed_episode(tmp_path):
    results = str(tmp_path / 'results.csv')
    sim = start('sim_bridge.simulator_node', '-p', 'lockstep:=true', '-p', 'idle_republish:=0.3')
    learner = _learner(tmp_path, 8)
    try:
        # the row is written just before the checkpoint: wait for the checkpoint itself
        assert wait_for(lambda: _saved_episodes(tmp_path / 'model.npz') >= 2, 90)
        learner.send_signal(signal.SIGKILL)
        learner.wait()
        done = load_model(tmp_path / 'model.npz')[1]['episode']
        assert done >= 2
        learner = _learner(tmp_path, 8)
        assert wait_for(lambda: learner.poll() is not None, 120)
        code, out = stop(learner)
        assert code == 0, out
        assert f'resumed {tmp_path / "model.npz"}: {done} episodes done' in out
    finally:
        stop(learner)
        stop(sim)
    episodes = [int(r['episode']) for r in _rows(results)]
    assert episodes == list(range(1, 9))  # every episode once, none lost, none twice
    assert load_model(tmp_path / 'model.npz')[1]['episode'] == 8


def test_reverse_start_order_and_a_simulator_outage(tmp_path):
    results = str(tmp_path / 'results.csv')
    learner = _learner(tmp_path, 4)  # the learner first: it waits for the simulator
    sim = None
    try:
        time.sleep(2.0)
        assert learner.poll() is None
        sim = start('sim_bridge.simulator_node', '-p', 'lockstep:=true',
                    '-p', 'idle_republish:=0.3')
        assert wait_for(lambda: len(_rows(results)) >= 1, 90)
        stop(sim)  # the simulator goes away mid-run ...
        time.sleep(3.0)
        assert learner.poll() is None  # ... the learner waits
        sim = start('sim_bridge.simulator_node', '-p', 'lockstep:=true',
                    '-p', 'idle_republish:=0.3')  # ... and carries on when it is back
        assert wait_for(lambda: learner.poll() is not None, 120)
        code, out = stop(learner)
        assert code == 0, out
        assert 'waiting for scan' in out
        assert 'sensors are back' in out
    finally:
        stop(learner)
        if sim is not None:
            stop(sim)
    assert [int(r['episode']) for r in _rows(results)] == [1, 2, 3, 4]


def test_ctrl_c_mid_episode_keeps_the_last_finished_episode(tmp_path):
    results = str(tmp_path / 'results.csv')
    sim = start('sim_bridge.simulator_node', '-p', 'lockstep:=true', '-p', 'idle_republish:=0.3')
    learner = _learner(tmp_path, 50)
    try:
        assert wait_for(lambda: len(_rows(results)) >= 2, 90)
        time.sleep(0.7)  # well inside the next episode
        code, out = stop(learner)  # SIGINT
        assert code == 0, out
    finally:
        stop(learner)
        stop(sim)
    learner_obj, extra = load_model(tmp_path / 'model.npz')  # loads: consistent
    assert extra['episode'] == learner_obj.episodes_ >= 2
    # the row is written just before the model; an interrupt between the two leaves one row
    # more, which the next start drops (see the kill -9 test)
    assert len(_rows(results)) - extra['episode'] in (0, 1)
