"""launch/train.launch.py against the nodes it starts.

ROS 2's ``launch`` packages are not on PyPI, so the file is loaded with small stand-ins
for the few ``launch`` / ``launch_ros`` names it uses; what is checked is the file's own
content: the executables exist in lib/rvmtd_ros, every parameter it sets is one the node
declares, and every launch argument it reads is declared.
"""

import importlib.util
import pathlib
import sys
import types

import pytest
from rvmtd_ros.learner_node import PARAMS as LEARNER_PARAMS
from rvmtd_ros.recorder_node import PARAMS as RECORDER_PARAMS
from sim_bridge.simulator_node import PARAMS as SIMULATOR_PARAMS

ROOT = pathlib.Path(__file__).resolve().parents[2]


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class LaunchConfiguration(_Recorded):
    pass


class DeclareLaunchArgument(_Recorded):
    pass


class Node(_Recorded):
    pass


@pytest.fixture
def description(monkeypatch):
    fakes = {
        'launch': types.ModuleType('launch'),
        'launch.actions': types.ModuleType('launch.actions'),
        'launch.substitutions': types.ModuleType('launch.substitutions'),
        'launch_ros': types.ModuleType('launch_ros'),
        'launch_ros.actions': types.ModuleType('launch_ros.actions'),
    }
    fakes['launch'].LaunchDescription = lambda actions: actions
    fakes['launch.actions'].DeclareLaunchArgument = DeclareLaunchArgument
    fakes['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
    fakes['launch.substitutions'].PathJoinSubstitution = _Recorded
    fakes['launch_ros.actions'].Node = Node
    for name, module in fakes.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('train_launch', ROOT / 'launch' /
                                                  'train.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate_launch_description()


def _configurations(value):
    """The launch-argument names a parameter value reads, through nested substitutions."""
    if isinstance(value, LaunchConfiguration):
        return {value.args[0]}
    if isinstance(value, _Recorded):
        found = set()
        for v in list(value.args) + list(value.kwargs.values()):
            found |= _configurations(v)
        return found
    if isinstance(value, (list, tuple)):
        return set().union(*(_configurations(v) for v in value)) if value else set()
    return set()


def test_the_launch_file_starts_the_three_nodes_with_parameters_they_declare(description):
    nodes = [a for a in description if isinstance(a, Node)]
    declared = {a.args[0] for a in description if isinstance(a, DeclareLaunchArgument)}
    known = {'simulator': {p.name for p in SIMULATOR_PARAMS},
             'learner': {p.name for p in LEARNER_PARAMS},
             'recorder': {p.name for p in RECORDER_PARAMS}}
    assert sorted(n.kwargs['executable'] for n in nodes) == ['learner', 'recorder',
                                                             'simulator']
    used = set()
    for n in nodes:
        exe = n.kwargs['executable']
        assert n.kwargs['package'] == 'rvmtd_ros'
        assert (ROOT / 'ros2_forwarders' / exe).exists(), exe
        for params in n.kwargs.get('parameters', []):
            unknown = set(params) - known[exe]
            assert not unknown, f'{exe} does not declare {sorted(unknown)}'
            used |= _configurations(list(params.values()))
    assert used and used <= declared, f'launch arguments read but not declared: {used - declared}'
    # the simulator runs in lockstep, as rvmtd-train starts it
    sim = next(n for n in nodes if n.kwargs['executable'] == 'simulator')
    assert sim.kwargs['parameters'][0]['lockstep'] is True
    # one robot count for all three, so that their topic names agree
    robots = {n.kwargs['executable']: n.kwargs['parameters'][0]['robots'].args[0]
              for n in nodes}
    assert robots == dict.fromkeys(('simulator', 'learner', 'recorder'), 'robots')
