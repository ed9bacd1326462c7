"""Starting and ending real node processes for integration tests."""

import os
import signal
import subprocess
import sys
import time


def start(module, *ros_args, env=None):
    """Start ``python -m module --ros-args ...``; its output goes to a pipe."""
    cmd = [sys.executable, '-m', module]
    if ros_args:
        cmd += ['--ros-args', *ros_args]
    return subprocess.Popen(cmd, env=env or os.environ.copy(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def wait_for(cond, timeout):
    """Poll ``cond()`` every 0.2 s until it is true or ``timeout`` seconds pass; return it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.2)
    return cond()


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
