"""A short lockstep training run recorded by the recorder node, for the tests that read a
real bag."""

from rclpy.parameter import Parameter
from rvmtd_ros.learner_node import LearnerNode
from rvmtd_ros.recorder_node import RecorderNode
from sim_bridge.simulator_node import SimulatorNode
from std_msgs.msg import String


def record_episodes(ros, bag, episodes=2, max_steps=3):
    """Train ``episodes`` short episodes on S1 in lockstep with the recorder on; return the
    recorder, closed (its bag complete)."""
    rec = ros.add(RecorderNode(context=ros.ctx,
                               parameter_overrides=[Parameter('bag_path', value=str(bag))]))
    ros.add(SimulatorNode(context=ros.ctx, parameter_overrides=[
        Parameter('lockstep', value=True)]))
    stats = ros.collect(String, 'episode_stats', 100)
    ros.spin_for(0.5)  # let the recorder's subscriptions match before learning starts
    learner = ros.add(LearnerNode(context=ros.ctx, parameter_overrides=[
        Parameter('episodes', value=episodes), Parameter('max_steps', value=max_steps)]))
    assert ros.spin_until(lambda: learner.finished and len(stats) >= episodes, 60)
    assert ros.spin_until(lambda: rec.counts['episode_stats'] >= episodes, 5)
    rec.close()
    return rec
