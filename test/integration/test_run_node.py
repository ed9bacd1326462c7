"""The shared node main(): Ctrl-C stops the spin loop between callbacks, never inside one."""

import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import os, signal, sys
    from rclpy.node import Node
    from sim_bridge.run_node import run_node

    class Probe(Node):
        def __init__(self):
            super().__init__('probe')
            self.finished_callback = False
            self.create_timer(0.05, self.tick)

        def tick(self):
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C lands mid-callback
            total = sum(range(100000))  # bytecodes run after it: an interrupt would raise here
            self.finished_callback = total > 0

    def report(node):
        print('callback finished' if node.finished_callback else 'callback cut short')

    sys.exit(run_node('probe', Probe, on_exit=report))
""")


def test_ctrl_c_mid_callback_lets_it_finish_then_exits_cleanly():
    proc = subprocess.run([sys.executable, '-c', SCRIPT], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'callback finished' in proc.stdout
    assert 'Traceback' not in proc.stderr
