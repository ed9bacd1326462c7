import pytest
from rclpy.parameter import Parameter
from recording import record_episodes
from rvmtd_ros.recorder_node import RecorderNode


def test_bag_reads_back_with_the_topics_and_episode_boundaries(ros, tmp_path):
    from rosbags.highlevel import AnyReader

    bag = tmp_path / 'bag'
    record_episodes(ros, bag)
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
        assert topics['/episode_stats'] == 2
        for t in ('/scan', '/odom', '/ground_truth', '/cmd_vel', '/sonar_ring', '/collision'):
            assert topics[t] > 0, t
        # sonar_ring carries the readings once; their Range messages are left out
        assert '/sonar' not in topics
        rings = [reader.deserialize(raw, c.msgtype)
                 for c, _, raw in reader.messages(
                     [c for c in reader.connections if c.topic == '/sonar_ring'])]
        assert {r.width for r in rings} <= {4, 16} and len(rings) > 2
        ends = [reader.deserialize(raw, c.msgtype).data
                for c, _, raw in reader.messages(
                    [c for c in reader.connections if c.topic == '/episode_stats'])]
        assert '"episode": 1' in ends[0] and '"episode": 2' in ends[1]
        scans = [reader.deserialize(raw, c.msgtype)
                 for c, _, raw in reader.messages(
                     [c for c in reader.connections if c.topic == '/scan'])]
        assert len(scans[0].ranges) == 181
    assert (bag / 'metadata.yaml').read_text().count('version: 9') == 1
    # an independent reader decodes the same compressed bag: the mcap library with its
    # ROS 2 decoder, as Foxglove and ros2 bag's MCAP plugin read it
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = bag.glob('*.mcap')
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert {c.compression for c in reader.get_summary().chunk_indexes} == {'zstd'}
        decoded = [m.ranges for _, _, _, m in reader.iter_decoded_messages(topics=['/scan'])]
    assert len(decoded) == len(scans) and len(decoded[0]) == 181


def test_recorder_refuses_to_overwrite(ros, tmp_path):
    with pytest.raises(ValueError, match='bag_path'):
        ros.add(RecorderNode(context=ros.ctx,
                             parameter_overrides=[Parameter('bag_path', value=str(tmp_path))]))
