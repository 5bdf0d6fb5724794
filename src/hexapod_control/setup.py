import os

from setuptools import find_packages, setup

PACKAGE = 'hexapod_control'
HERE = os.path.dirname(os.path.realpath(__file__))


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/launch', ['launch/hexapod.launch.py']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='hexapod developers',
    maintainer_email='hexapod@example.org',
    description=(
        'Trajectory generation (Ruckig) and computed-torque control of the 6-UPS; nodes '
        'trajectory, controller, foxglove (the live view); the bringup (launcher and ROS '
        'launch file).'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'trajectory = hexapod_control.nodes.trajectory:main',
            'controller = hexapod_control.nodes.controller:main',
            'foxglove = hexapod_control.nodes.foxglove:main',
            'bringup = hexapod_control.bringup:main',
            'hexapod = hexapod_control.nodes.cli:main',
        ],
    },
)
