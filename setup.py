"""ament_python package rvmtd_ros: RVMTD learners, the simulator and the ROS 2 nodes."""

import glob

from setuptools import find_packages, setup

PACKAGE = 'rvmtd_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['rvmtd_core', 'rvmtd_core.*', 'rvmtd_ros', 'rvmtd_ros.*',
                                    'sim_bridge', 'sim_bridge.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        # `ros2 run` looks in lib/<package>/; pip puts console scripts in bin/, so small
        # forwarders are shipped there as data.
        ('lib/' + PACKAGE, sorted(glob.glob('ros2_forwarders/*'))),
        ('share/' + PACKAGE + '/launch', ['launch/train.launch.py']),
        ('share/' + PACKAGE + '/maps', sorted(glob.glob('maps/*.yaml') + glob.glob('maps/*.pgm'))),
        ('share/' + PACKAGE + '/maps/generated', sorted(glob.glob('maps/generated/*.yaml')
                                                       + glob.glob('maps/generated/*.pgm'))),
    ],
    # The ROS 2 wheels are deliberately absent: users of an apt-installed Jazzy bring their
    # own rclpy; requirements-ros.txt pins the PyPI wheels for a venv.
    install_requires=['numpy', 'scipy', 'gymnasium', 'matplotlib', 'tqdm', 'pymunk', 'PyYAML',
                      'pillow', 'rosbags', 'threadpoolctl'],
    zip_safe=True,
    maintainer='rvmtd_ros maintainers',
    maintainer_email='maintainers@rvmtd-ros.invalid',
    description='Sparse Bayesian reinforcement learning (RVMTD) for robot navigation.',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'rvmtd-experiment = rvmtd_ros.experiment:main',
            'rvmtd-simulator = sim_bridge.simulator_node:main',
            'rvmtd-learner = rvmtd_ros.learner_node:main',
            'rvmtd-recorder = rvmtd_ros.recorder_node:main',
            'rvmtd-train = rvmtd_ros.train:main',
            'rvmtd-plot = rvmtd_ros.plot:main',
            'rvmtd-worldgen = rvmtd_ros.worlds:main',
        ],
    },
)
