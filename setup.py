"""Install the hydro_backstepping ament_python package (colcon build, or pip for development)."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'hydro_backstepping'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'benchmarks']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')
         + glob('config/*.json')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='hydro_backstepping maintainers',
    maintainer_email='maintainers@hydro-backstepping.org',
    description='Integrator backstepping control of a proportional valve and hydraulic cylinder.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = hydro_backstepping.nodes.plant_node:main',
            'controller_node = hydro_backstepping.nodes.controller_node:main',
            'recorder = hydro_backstepping.tools.recorder:main',
            'report = hydro_backstepping.tools.report:main',
            'trial = hydro_backstepping.tools.trial:main',
            'identify = hydro_backstepping.tools.identify:main',
            'tune = hydro_backstepping.tools.tune:main',
        ],
    },
)
