"""The multi-host recipe on one host: simulators and a learner started as separate processes
(as on separate machines: same domain id), each simulator hosting its own robots."""

import os

from rvmtd_core.persistence import load_model
from rvmtd_core.results import read_results

from .procs import start, stop, wait_for


def _rows(path):
    try:
        return read_results(path) if os.path.exists(path) else []
    except ValueError:
        return []


def test_two_simulator_processes_and_one_learner_train_four_robots(tmp_path):
    results, model = str(tmp_path / 'results.csv'), str(tmp_path / 'model.npz')
    procs = []
    try:
        # "host A": robots 0 and 1, and the clock
        procs.append(start('sim_bridge.simulator_node', '-p', 'lockstep:=true',
                           '-p', 'robots:=2', '-p', 'bare_names:=false', '-p', 'seed:=1'))
        # "host B": robots 2 and 3, no clock
        procs.append(start('sim_bridge.simulator_node', '-r', '__node:=simulator_b',
                           '-p', 'lockstep:=true', '-p', 'robots:=2', '-p', 'robot_offset:=2',
                           '-p', 'publish_clock:=false', '-p', 'seed:=2'))
        # enough episodes that the robots of the simulator discovered last get some: each
        # robot advances on its own (per-robot lockstep), and the learner does not wait for
        # a robot it has not seen yet while others can train
        learner = start('rvmtd_ros.learner_node', '-p', 'robots:=4', '-p', 'episodes:=40',
                        '-p', 'max_steps:=3', '-p', f'model_path:={model}',
                        '-p', f'results_path:={results}')
        procs.append(learner)
        assert wait_for(lambda: learner.poll() is not None, 120)
        code, out = stop(learner)
        assert code == 0, out
        assert 'all 40 episodes done' in out
    finally:
        outs = [stop(p) for p in procs]
    rows = _rows(results)
    assert [int(r['episode']) for r in rows] == list(range(1, 41))
    assert {r['robot'] for r in rows} == {'0', '1', '2', '3'}  # every robot, both hosts
    extra = load_model(model)[1]
    assert extra['episode'] == 40 and sum(extra['robots'].values()) == 40
    assert '2 robots (robot_0 .. robot_1)' in outs[0][1]  # each hosts only its own
    assert '2 robots (robot_2 .. robot_3)' in outs[1][1]
