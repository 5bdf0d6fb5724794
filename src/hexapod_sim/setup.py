import os

from setuptools import find_packages, setup

PACKAGE = 'hexapod_sim'
HERE = os.path.dirname(os.path.realpath(__file__))


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='hexapod developers',
    maintainer_email='hexapod@example.org',
    description=(
        'The simulated 6-UPS plant (integrators, friction, saturation, end stops, sensors) on '
        'the machine model of hexapod_kinematics, the machine as built and a pose tracker, MCAP '
        'recorder, replay, report, recover and kinematic calibration; nodes plant, replay.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant = hexapod_sim.nodes.plant:main',
            'replay = hexapod_sim.nodes.replay:main',
            'report = hexapod_sim.report:main',
            'recover = hexapod_sim.mcap_log.recover:main',
            'calibrate = hexapod_sim.calibration.cli:calibrate_main',
            'calibration-poses = hexapod_sim.calibration.cli:poses_main',
            'perturb-preset = hexapod_sim.calibration.cli:perturb_main',
        ],
    },
)
