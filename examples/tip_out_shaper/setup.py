"""Build script of the tip_out_shaper example package (ament_python)."""

from setuptools import find_packages, setup

package_name = 'tip_out_shaper'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='rattle_sim maintainers',
    maintainer_email='dev@rattle-sim.invalid',
    description='An example controller tested against rattle_sim',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={'console_scripts': ['tip_out_shaper = tip_out_shaper.shaper:main']},
)
