"""The ament_python package metadata others rely on."""

import ast
import configparser
import pathlib
import xml.etree.ElementTree as ET

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_package_xml_is_format_3_ament_python_with_the_runtime_dependencies():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == 'rvmtd_ros'
    assert root.find('export/build_type').text == 'ament_python'
    deps = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'std_msgs', 'std_srvs', 'geometry_msgs', 'sensor_msgs', 'nav_msgs',
            'visualization_msgs', 'python3-numpy', 'python3-scipy'} <= deps


def test_scripts_install_where_ros2_run_looks():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / 'setup.cfg')
    assert cfg['install']['install_scripts'] == '$base/lib/rvmtd_ros'
    assert (ROOT / 'resource' / 'rvmtd_ros').exists()


def test_ros_wheels_stay_out_of_install_requires():
    text = (ROOT / 'setup.py').read_text()
    assert 'install_requires' in text and 'rclpy' not in text.split('install_requires')[1][:200]


def _install_requires():
    for node in ast.walk(ast.parse((ROOT / 'setup.py').read_text())):
        if isinstance(node, ast.keyword) and node.arg == 'install_requires':
            return {ast.literal_eval(e).lower() for e in node.value.elts}
    raise AssertionError('setup.py has no install_requires')


def test_every_pinned_runtime_requirement_is_also_an_install_requirement():
    # a pip install of the package alone must bring what the nodes import
    pinned = {line.split('==')[0].strip().lower()
              for line in (ROOT / 'requirements.txt').read_text().splitlines()
              if line.strip() and not line.startswith('#')}
    assert pinned and pinned == _install_requires()
