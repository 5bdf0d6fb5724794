import os

from setuptools import find_packages, setup

PACKAGE = 'hexapod_kinematics'
HERE = os.path.dirname(os.path.realpath(__file__))


def _config_files():
    """Install the repository's config/ (presets, node parameters, demo programs) as share data.

    The package directory may be reached through the ros2_ws/src symlink: resolve paths first.
    """
    config = os.path.join(os.path.dirname(os.path.dirname(HERE)), 'config')
    out = []
    for folder, _, files in os.walk(config):
        rel = os.path.relpath(folder, config)
        target = os.path.normpath(os.path.join('share', PACKAGE, 'config', rel))
        out.append(
            (target, [os.path.relpath(os.path.join(folder, f), HERE) for f in sorted(files)])
        )
    return out


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        *_config_files(),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='hexapod developers',
    maintainer_email='hexapod@example.org',
    description=(
        'The model of a 6-UPS Gough-Stewart platform and the base of the other packages: '
        'kinematics, certified direct kinematics, singularity and workspace guard, the dynamic '
        'model, compiled primitives; the shared ROS plumbing (ros/); nodes ik, dk_observer, '
        'guard.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'ik = hexapod_kinematics.nodes.ik:main',
            'dk_observer = hexapod_kinematics.nodes.dk_observer:main',
            'guard = hexapod_kinematics.nodes.guard:main',
            'assembly_modes = hexapod_kinematics.assembly_modes_cli:main',
        ],
    },
)
