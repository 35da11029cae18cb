"""Build script for the rattle_sim ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'rattle_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={package_name: ['data/*.yaml', 'data/studies/*.yaml', 'data/targets/*.yaml',
                                'ros/*.xml', 'py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    # sim_node is a plain script, so that it handles signals from its first moments (see it).
    scripts=['scripts/sim_node'],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='rattle_sim maintainers',
    maintainer_email='dev@rattle-sim.invalid',
    description='Driveline gear-rattle simulator (Yoon & Kim 2015) for ROS 2',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'rattle-sim = rattle_sim.cli:main',
            'rattle-analyze = rattle_sim.cli.analyze:main',
            'rattle-replay = rattle_sim.cli.replay:main',
        ],
        # the pytest plugin: any package's tests can use the rattle_sim fixture
        'pytest11': ['rattle_sim = rattle_sim.testing.plugin'],
    },
)
