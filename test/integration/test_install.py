"""`pip install .` makes a ROS 2 package: the ament index finds it and `ros2 run`'s
executables exist in lib/rvmtd_ros and start the nodes."""

import os
import pathlib
import subprocess
import sys
import sysconfig
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    venv = tmp_path_factory.mktemp('prefix') / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True)
    site = next((venv / 'lib').glob('python*/site-packages'))
    # reuse this venv's dependencies; install only our package, non-editable
    (site / 'deps.pth').write_text(sysconfig.get_paths()['purelib'] + '\n')
    # --ignore-installed: never uninstall this venv's own (editable) copy on the way
    subprocess.run([sys.executable, '-m', 'pip', 'install', '--quiet', '--no-deps',
                    '--ignore-installed',
                    '--prefix', str(venv), str(ROOT)], check=True,
                   cwd=venv)
    return venv


def test_ament_index_finds_the_package_and_its_share_files(prefix):
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix))
    code = ('from ament_index_python.packages import get_package_share_directory as g; '
            'import os; d = g("rvmtd_ros"); print(d); '
            'print(sorted(os.listdir(os.path.join(d, "maps"))))')
    out = subprocess.run([str(prefix / 'bin' / 'python3'), '-c', code], env=env, cwd='/',
                         capture_output=True, text=True, check=True).stdout
    share = out.splitlines()[0]
    assert pathlib.Path(share) == prefix / 'share' / 'rvmtd_ros'
    assert (pathlib.Path(share) / 'package.xml').exists()
    assert 's1.yaml' in out and 's2_task.yaml' in out


def test_ros2_run_executable_exists_and_starts_the_simulator(prefix):
    exe = prefix / 'lib' / 'rvmtd_ros' / 'simulator'
    assert exe.exists() and os.access(exe, os.X_OK)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix))
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', 'lockstep:=true'], env=env, cwd='/',
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if 'waiting for cmd_vel' in line:
                break
        assert any('waiting for cmd_vel' in x for x in lines), ''.join(lines)
        # it runs the installed copy, not the source tree
        assert proc.poll() is None
    finally:
        proc.send_signal(2)
        assert proc.wait(timeout=10) == 0


def test_installing_elsewhere_leaves_this_environment_alone(prefix):
    here = pathlib.Path(sys.executable).parent
    for exe in ('rvmtd-simulator', 'rvmtd-learner', 'rvmtd-recorder', 'rvmtd-train',
                'rvmtd-plot', 'rvmtd-experiment'):
        assert (here / exe).exists(), exe
