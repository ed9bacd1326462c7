"""bench/robot_rates.py: the figures bench_train.py --robots prints, from a run's files."""

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', 'bench'))
import robot_rates  # noqa: E402

LOG = """[INFO] [100.000000000] [learner]: rvmtd on s1 ...
[INFO] [110.000000000] [learner]: robot_1: episode 1: goal in 10 steps, return -10
[INFO] [120.000000000] [learner]: robot_0: episode 2: timeout in 20 steps, return -20
[INFO] [125.000000000] [learner]: robot_1: episode 3: goal in 5 steps, return -5
"""


def _rows():
    return [{'episode': '1', 'steps': '10', 'wall_s': '10.0', 'robot': '1'},
            {'episode': '2', 'steps': '20', 'wall_s': '20.0', 'robot': '0'},
            {'episode': '3', 'steps': '5', 'wall_s': '15.0', 'robot': '1'}]


def test_episode_spans_and_the_steady_rate_of_two_robots():
    spans = robot_rates.episode_spans(LOG, _rows())
    assert spans == [(100.0, 110.0, 10, 1), (100.0, 120.0, 20, 0), (110.0, 125.0, 5, 1)]
    # two robots, three episodes: steady until episode 2 ends (then one robot has none left)
    rate, t0, t1 = robot_rates.steady_rate(spans, 2)
    assert (t0, t1) == (100.0, 120.0)
    assert rate == pytest.approx((10 + 20 + 5 * 10 / 15) / 20)
    # one robot's rate over all of it
    assert robot_rates.steady_rate(spans, 1)[2] == 125.0


def test_cpu_shares_interpolate_between_samples():
    samples = [(0.0, {'learner': 0.0, 'simulator': 1.0}), (10.0, {'learner': 5.0}),
               (20.0, {'learner': 10.0, 'simulator': 9.0})]
    shares = robot_rates.cpu_shares(samples, 5.0, 15.0)
    assert shares['learner'] == pytest.approx(0.5)
    assert shares['simulator'] == pytest.approx(0.4)
    assert robot_rates.proc_cpu_seconds(os.getpid()) > 0
    assert robot_rates.machine_idle_seconds() > 0



def test_runqueue_seconds_count_the_wait_for_a_core_in_seconds():
    import subprocess
    import time

    # twice as many busy processes as cores for 0.6 s: each waits for a core about half of
    # the time (more on a loaded machine), which is tenths of a second, not ns or us
    busy = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
            for _ in range(2 * os.cpu_count())]
    try:
        time.sleep(0.6)
        waited = robot_rates.proc_runqueue_seconds(busy[0].pid)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    assert 0.05 < waited < 1.0
    assert robot_rates.proc_runqueue_seconds(busy[0].pid) is None  # gone
