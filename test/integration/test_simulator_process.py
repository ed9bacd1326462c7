"""The simulator as a real process: lockstep over DDS, and a clean Ctrl-C."""

import math

import numpy as np
from geometry_msgs.msg import Twist
from sensor_msgs.msg import LaserScan
from sim_bridge.messages import seconds

from .procs import start, stop


def test_lockstep_simulator_process_answers_each_command_and_stops_on_ctrl_c(ros):
    proc = start('sim_bridge.simulator_node', '-p', 'lockstep:=true', '-p', 'seed:=2',
                 '-p', 'idle_republish:=0.5')
    try:
        scans = ros.collect(LaserScan, 'scan')
        cmd = ros.probe.create_publisher(Twist, 'cmd_vel', 10)
        # the simulator repeats its last observation while idle, so a late joiner sees one
        assert ros.spin_until(lambda: scans and cmd.get_subscription_count() > 0, 30)
        base = seconds(scans[-1].header.stamp)
        stamps = []
        for _ in range(5):
            n = len(scans)
            cmd.publish(Twist())
            assert ros.spin_until(lambda n=n: len(scans) > n, 10)
            stamps.append(seconds(scans[-1].header.stamp))
        assert np.allclose(np.diff([base] + stamps), 0.1, atol=1e-6)
        r = np.asarray(scans[-1].ranges)
        assert r.size == 181 and np.isfinite(r).sum() > 50 and not math.isnan(r[90])
    finally:
        code, out = stop(proc)
    assert code == 0, out
    assert 'waiting for cmd_vel' in out
    assert 'Traceback' not in out
