"""Both ways of installing make a ROS 2 package: `pip install .` into a prefix (with
AMENT_PREFIX_PATH pointing at it) and a colcon build (with its setup.bash sourced). In
each, the ament index finds the package and its share files, and `ros2 run`'s
executables exist in lib/rvmtd_ros, start the nodes from the installed copy and stop on
Ctrl-C."""

import os
import pathlib
import subprocess
import sys
import sysconfig
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
VENV_BIN = str(pathlib.Path(sys.executable).parent)


class Install:
    """Where an install put the package, and the environment a user would run it in."""

    def __init__(self, prefix, env):
        self.prefix = prefix
        self.env = env

    def python(self, code):
        return subprocess.run(['python3', '-c', code], env=self.env, cwd='/',
                              capture_output=True, text=True, check=True).stdout


def _pip_install(tmp):
    venv = tmp / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True)
    site = next((venv / 'lib').glob('python*/site-packages'))
    # reuse this venv's dependencies; install only our package, non-editable
    (site / 'deps.pth').write_text(sysconfig.get_paths()['purelib'] + '\n')
    # --ignore-installed: never uninstall this venv's own (editable) copy on the way
    subprocess.run([sys.executable, '-m', 'pip', 'install', '--quiet', '--no-deps',
                    '--ignore-installed',
                    '--prefix', str(venv), str(ROOT)], check=True,
                   cwd=venv)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(venv),
               PATH=f'{venv / "bin"}{os.pathsep}{os.environ["PATH"]}')
    return Install(venv, env)


def _colcon_build(tmp):
    # a Python with rclpy first on PATH, as after sourcing /opt/ros/jazzy/setup.bash
    base = dict(os.environ, PATH=f'{VENV_BIN}{os.pathsep}{os.environ["PATH"]}')
    base.pop('AMENT_PREFIX_PATH', None)
    base.pop('PYTHONPATH', None)
    subprocess.run([sys.executable, '-m', 'colcon', '--log-base', str(tmp / 'log'), 'build',
                    '--paths', str(ROOT), '--build-base', str(tmp / 'build'),
                    '--install-base', str(tmp / 'install')],
                   check=True, cwd=tmp, env=base, capture_output=True)
    dump = subprocess.run(['bash', '-c', f'source {tmp / "install" / "setup.bash"} && env -0'],
                          check=True, env=base, capture_output=True).stdout
    env = dict(item.split('=', 1) for item in dump.decode().split('\0') if '=' in item)
    return Install(tmp / 'install' / 'rvmtd_ros', env)


@pytest.fixture(scope='module', params=['pip', 'colcon'])
def install(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(request.param)
    return _pip_install(tmp) if request.param == 'pip' else _colcon_build(tmp)


def test_ament_index_finds_the_package_and_its_share_files(install):
    code = ('from ament_index_python.packages import get_package_share_directory as g; '
            'import os; d = g("rvmtd_ros"); print(d); '
            'print(sorted(os.listdir(os.path.join(d, "maps"))))')
    out = install.python(code)
    share = out.splitlines()[0]
    assert pathlib.Path(share) == install.prefix / 'share' / 'rvmtd_ros'
    assert (pathlib.Path(share) / 'package.xml').exists()
    assert (pathlib.Path(share) / 'launch' / 'train.launch.py').exists()
    assert 's1.yaml' in out and 's2_task.yaml' in out


def test_the_installed_modules_are_imported_not_the_source_tree(install):
    out = install.python('import rvmtd_ros, rvmtd_core, sim_bridge; '
                         'print(rvmtd_ros.__file__, rvmtd_core.__file__, sim_bridge.__file__)')
    for path in out.split():
        assert pathlib.Path(path).is_relative_to(install.prefix), path


@pytest.mark.parametrize('exe', ['learner', 'recorder', 'simulator'])
def test_ros2_run_executables_exist(install, exe):
    path = install.prefix / 'lib' / 'rvmtd_ros' / exe
    assert path.exists() and os.access(path, os.X_OK)


def test_ros2_run_simulator_starts_and_stops_on_ctrl_c(install):
    exe = install.prefix / 'lib' / 'rvmtd_ros' / 'simulator'
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', 'lockstep:=true'], env=install.env,
                            cwd='/', stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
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
        assert proc.poll() is None
    finally:
        proc.send_signal(2)
        assert proc.wait(timeout=10) == 0


def test_installing_elsewhere_leaves_this_environment_alone(install):
    here = pathlib.Path(VENV_BIN)
    for exe in ('rvmtd-simulator', 'rvmtd-learner', 'rvmtd-recorder', 'rvmtd-train',
                'rvmtd-plot', 'rvmtd-experiment', 'rvmtd-worldgen'):
        assert (here / exe).exists(), exe
