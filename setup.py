"""ament_python package ``peltier_chamber`` (the layout is in the README)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'peltier_chamber'

# Console scripts: one per node executable (each added with the node it runs) and the CLI.
CONSOLE_SCRIPTS = [
    'peltier-chamber = peltier_chamber.cli:main',
    'reference_player = peltier_chamber.nodes.reference_player:main',
    'air_loop = peltier_chamber.nodes.air_loop:main',
    'face_loop = peltier_chamber.nodes.face_loop:main',
    'plant_sim = peltier_chamber.nodes.plant_sim:main',
    'chamber_bringup = peltier_chamber.nodes.bringup:main',
    'recorder = peltier_chamber.nodes.recorder:main',
    'hardware_interface = peltier_chamber.nodes.hardware_interface:main',
    'alarm_node = peltier_chamber.nodes.alarm_node:main',
    'live_view = peltier_chamber.nodes.live_view:main',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/profiles', glob('config/profiles/*.csv')),
        ('share/' + PACKAGE + '/config/foxglove', glob('config/foxglove/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='peltier_chamber maintainers',
    maintainer_email='maintainers@peltier-chamber.org',
    description='Cascade control of a Peltier climate chamber replaying cold-chain traces.',
    license='Apache-2.0',
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
