"""ament_python package definition for wheelchair_control."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'wheelchair_control'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.eds')),
        ('share/' + PACKAGE + '/config/paths', glob('config/paths/*.yaml')),
    ],
    package_data={PACKAGE: ['data/*.yaml', 'data/*.eds']},
    install_requires=['setuptools'],
    extras_require={'test': ['pytest', 'pytest-timeout', 'hypothesis', 'mypy']},
    zip_safe=True,
    maintainer='wheelchair_control developers',
    maintainer_email='wheelchair-control@example.org',
    description='Adaptive trajectory tracking (ITC/KTC + MRAC) for a rear-driven powered '
                'wheelchair, with simulation, a CiA 402 CAN bridge and offline bag tools.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            # ROS 2 node executables (ros2 run wheelchair_control <exe>)
            'trajectory_publisher = wheelchair_control.nodes.trajectory_publisher:main',
            'controller = wheelchair_control.nodes.controller:main',
            'sim_platform = wheelchair_control.nodes.sim_platform:main',
            'can_bridge = wheelchair_control.nodes.can_bridge:main',
            'sim_drives = wheelchair_control.can.sim_drives:main',
            # controller, can_bridge and trajectory_publisher in one process (less CPU)
            'chair_stack = wheelchair_control.nodes.chair_stack:main',
            # tools
            'wheelchair-sim = wheelchair_control.cli.sim:main',
            'wheelchair-bringup = wheelchair_control.nodes.bringup:main',
            'wheelchair-replay = wheelchair_control.cli.replay:main',
            'wheelchair-identify = wheelchair_control.cli.identify:main',
            'wheelchair-tune = wheelchair_control.cli.tune:main',
            'wheelchair-faults = wheelchair_control.cli.faults:main',
        ],
    },
)
