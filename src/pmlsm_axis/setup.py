"""ament_python package pmlsm_axis: One PMLSM axis: integral sliding-mode position control
(PID baseline) and the q-axis current command."""
from setuptools import find_packages, setup

package_name = 'pmlsm_axis'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},      # colcon test runs pytest (setup.cfg: the shared suite)
    zip_safe=True,
    maintainer='PMLSM bench maintainers',
    maintainer_email='pmlsm-bench@example.org',
    description='One PMLSM axis: integral sliding-mode position control (PID baseline) and the q-axis current command.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'axis_node = pmlsm_axis.axis_node:main'
        ],
    },
)
