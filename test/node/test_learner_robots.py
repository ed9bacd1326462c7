"""The learner node driving several robots with one model."""

import csv
import json

from rclpy.parameter import Parameter
from rvmtd_core.persistence import load_model
from rvmtd_ros.learner_node import LearnerNode
from sim_bridge.simulator_node import SimulatorNode
from std_msgs.msg import String


def _node(cls, ros, **params):
    return ros.add(cls(context=ros.ctx,
                       parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_two_robots_one_model_episodes_numbered_once_and_resumed(ros, tmp_path):
    model, results = str(tmp_path / 'model.npz'), str(tmp_path / 'results.csv')
    sim = _node(SimulatorNode, ros, lockstep=True, seed=1, robots=2)
    learner = _node(LearnerNode, ros, episodes=5, max_steps=4, model_path=model,
                    results_path=results, seed=2, robots=2)
    stats = ros.collect(String, 'episode_stats', 100)
    assert ros.spin_until(lambda: learner.finished, 120)
    assert ros.spin_until(lambda: len(stats) >= 5, 5)
    got = [json.loads(m.data) for m in stats]
    assert [g['episode'] for g in got] == [1, 2, 3, 4, 5]
    rows = _rows(results)
    assert [int(r['episode']) for r in rows] == [1, 2, 3, 4, 5]
    robots = [int(r['robot']) for r in rows]
    assert set(robots) == {0, 1}  # both robots ran episodes
    saved, extra = load_model(model)
    assert extra['episode'] == saved.episodes_ == 5  # every episode in the one model
    assert {int(k): v for k, v in extra['robots'].items()} == {
        k: robots.count(k) for k in (0, 1)}
    # each robot's world went on at its own pace (per-robot lockstep), both well past the
    # start
    assert min(r.world.time for r in sim.robots) > 1.0
    # a new learner on the same files resumes the count over both robots
    learner2 = _node(LearnerNode, ros, episodes=7, max_steps=4, model_path=model,
                     results_path=results, seed=2, robots=2)
    assert learner2.episode == 5 and learner2.count.per_robot == {
        k: robots.count(k) for k in (0, 1)}
    assert ros.spin_until(lambda: learner2.finished, 120)
    rows = _rows(results)
    assert [int(r['episode']) for r in rows] == list(range(1, 8))
    assert load_model(model)[1]['episode'] == 7


def test_a_robot_whose_simulator_goes_away_is_waited_for_while_the_other_goes_on(ros, tmp_path):
    results = str(tmp_path / 'results.csv')
    # one simulator per robot, as on two hosts: robot_0 here, robot_1 there
    _node(SimulatorNode, ros, lockstep=True, seed=1, robots=1, robot_offset=0,
          bare_names=False, idle_republish=0.3)
    there = _node(SimulatorNode, ros, lockstep=True, seed=2, robots=1, robot_offset=1,
                  publish_clock=False, idle_republish=0.3)
    learner = _node(LearnerNode, ros, episodes=40, max_steps=3, results_path=results,
                    seed=3, robots=2, sensor_timeout=1.0)
    link0, link1 = learner.links

    def by_robot():
        rows = _rows(results) if (tmp_path / 'results.csv').exists() else []
        return [sum(int(r['robot']) == k for r in rows) for k in (0, 1)]
    assert ros.spin_until(lambda: min(by_robot()) >= 1, 60)
    ros.executor.remove_node(there)
    ros.nodes.remove(there)
    there.destroy_node()  # robot_1's simulator goes away
    assert ros.spin_until(lambda: link1.stalled, 10)
    n0, n1 = by_robot()
    assert ros.spin_until(lambda: by_robot()[0] >= n0 + 3, 60)  # robot_0 goes on
    assert by_robot()[1] <= n1 + 1 and link1.stalled and not link0.stalled
    back = _node(SimulatorNode, ros, lockstep=True, seed=4, robots=1, robot_offset=1,
                 publish_clock=False, idle_republish=0.3)
    assert back.robots[0].name == 'robot_1'
    assert ros.spin_until(lambda: not link1.stalled, 20)
    n1 = by_robot()[1]
    assert ros.spin_until(lambda: by_robot()[1] >= n1 + 2, 60)  # and robot_1 is back
    episodes = [int(r['episode']) for r in _rows(results)]
    assert episodes == list(range(1, len(episodes) + 1))


def test_gptd_with_two_robots_checkpoints_a_model_that_loads(ros, tmp_path):
    model = str(tmp_path / 'model.npz')
    _node(SimulatorNode, ros, lockstep=True, seed=5, robots=2)
    learner = _node(LearnerNode, ros, method='gptd', episodes=4, max_steps=3, seed=6,
                    robots=2, model_path=model)
    assert ros.spin_until(lambda: learner.finished, 120)
    saved, extra = load_model(model)
    assert saved.method == 'gptd' and extra['episode'] == saved.episodes_ == 4
    assert saved.alpha_.shape == (saved.dictionary_size,)  # every entry, others' included
