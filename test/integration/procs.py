"""Starting and ending real node processes for integration tests."""

import os
import signal
import subprocess
import sys


def start(module, *ros_args, env=None):
    """Start ``python -m module --ros-args ...``; its output goes to a pipe."""
    cmd = [sys.executable, '-m', module]
    if ros_args:
        cmd += ['--ros-args', *ros_args]
    return subprocess.Popen(cmd, env=env or os.environ.copy(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def stop(proc, timeout=10.0):
    """Ctrl-C the process, then kill it if it lingers; return its exit code and output."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    out = proc.stdout.read() if proc.stdout else ''
    return proc.returncode, out
