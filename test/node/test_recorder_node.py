import pytest
from rclpy.parameter import Parameter
from rvmtd_ros.learner_node import LearnerNode
from rvmtd_ros.recorder_node import RecorderNode
from sim_bridge.simulator_node import SimulatorNode
from std_msgs.msg import String


def test_bag_reads_back_with_the_topics_and_episode_boundaries(ros, tmp_path):
    from rosbags.highlevel import AnyReader

    bag = tmp_path / 'bag'
    rec = ros.add(RecorderNode(context=ros.ctx,
                               parameter_overrides=[Parameter('bag_path', value=str(bag))]))
    ros.add(SimulatorNode(context=ros.ctx, parameter_overrides=[
        Parameter('lockstep', value=True)]))
    stats = ros.collect(String, 'episode_stats', 100)
    ros.spin_for(0.5)  # let the recorder's subscriptions match before learning starts
    learner = ros.add(LearnerNode(context=ros.ctx, parameter_overrides=[
        Parameter('episodes', value=2), Parameter('max_steps', value=3)]))
    assert ros.spin_until(lambda: learner.finished and len(stats) >= 2, 60)
    assert ros.spin_until(lambda: rec.counts['episode_stats'] >= 2, 5)
    rec.close()
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
        assert topics['/episode_stats'] == 2
        for t in ('/scan', '/odom', '/ground_truth', '/cmd_vel', '/sonar', '/collision'):
            assert topics[t] > 0, t
        # several Range messages per scan (in one process the recorder shares an executor
        # with the simulator, so it may fall behind; the process test counts exactly)
        assert topics['/sonar'] > 2 * topics['/scan']
        ends = [reader.deserialize(raw, c.msgtype).data
                for c, _, raw in reader.messages(
                    [c for c in reader.connections if c.topic == '/episode_stats'])]
        assert '"episode": 1' in ends[0] and '"episode": 2' in ends[1]
        scans = [reader.deserialize(raw, c.msgtype)
                 for c, _, raw in reader.messages(
                     [c for c in reader.connections if c.topic == '/scan'])]
        assert len(scans[0].ranges) == 181
    assert (bag / 'metadata.yaml').read_text().count('version: 9') == 1


def test_recorder_refuses_to_overwrite(ros, tmp_path):
    with pytest.raises(ValueError, match='bag_path'):
        ros.add(RecorderNode(context=ros.ctx,
                             parameter_overrides=[Parameter('bag_path', value=str(tmp_path))]))
