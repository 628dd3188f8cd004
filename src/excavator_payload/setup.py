"""ament_python package definition: `colcon build` and `pip install` both use it.

The console scripts go to lib/excavator_payload (setup.cfg), where `ros2 run` looks;
bin/excavator-payload calls the CLI from there, so that it is on PATH once the workspace
is sourced. The reference bags (about 20 MB) are installed into share only when
EXCAVATOR_PAYLOAD_INSTALL_BAGS=1 is set for the build; `excavator-payload demo` also finds
them in the source tree (see commands/demo.py).
"""
import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'excavator_payload'


def tree(src: str, dst: str) -> list[tuple[str, list[str]]]:
    """data_files entries that install every file below src under dst, keeping folders."""
    entries = []
    for folder, _, files in sorted(os.walk(src)):
        if files:
            rel = os.path.relpath(folder, src)
            target = dst if rel == '.' else os.path.join(dst, rel)
            entries.append((target, sorted(os.path.join(folder, f) for f in files)))
    return entries


def flag(name: str) -> bool:
    """Whether the environment variable `name` is set to a true value (1, true, yes, on)."""
    return os.environ.get(name, '').strip().lower() in ('1', 'true', 'yes', 'on')


share = os.path.join('share', package_name)
bags = tree('bags', os.path.join(share, 'bags')) if flag('EXCAVATOR_PAYLOAD_INSTALL_BAGS') else []
setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        (share, ['package.xml']),
        (os.path.join(share, 'config'), sorted(glob('config/*.yaml'))),
        (os.path.join(share, 'launch'), sorted(glob('launch/*.launch.py'))),
        *bags,
        *tree('security', os.path.join(share, 'security')),
        (os.path.join('lib', package_name), ['tools/make_keystore']),
        ('bin', ['scripts/excavator-payload']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='excavator_payload developers',
    maintainer_email='dev@example.com',
    description='Onboard payload weighing for hydraulic excavators (ROS 2 Jazzy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'excavator-payload = excavator_payload.cli:main',
            'sensor_ingest = excavator_payload.nodes.sensor_ingest:main',
            'torque_computation = excavator_payload.nodes.torque_computation:main',
            'payload_estimator = excavator_payload.nodes.payload_estimator:main',
            'payload_pipeline = excavator_payload.nodes.pipeline:main',
        ],
    },
)
