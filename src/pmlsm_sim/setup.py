"""ament_python package pmlsm_sim: Simulated drives and PMLSMs (dq model, 20 kHz PI current
loop, loads, 1 um encoder), the in-process engine and the pmlsm command."""
from setuptools import find_packages, setup

package_name = 'pmlsm_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'pmlsm_sim': ['scenarios/*.yaml', 'view/*.json'], 'pmlsm_sim.canopen': ['*.eds']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', ['launch/bench.launch.py']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},      # colcon test runs pytest (setup.cfg: the shared suite)
    zip_safe=True,
    maintainer='PMLSM bench maintainers',
    maintainer_email='pmlsm-bench@example.org',
    description=('Simulated drives and PMLSMs (dq model, 20 kHz PI current loop, loads, 1 um encoder), '
                 'the in-process engine and the pmlsm command.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'pmlsm = pmlsm_sim.commands.entry:main',
            'sim_node = pmlsm_sim.sim_node:main',
            'drive_bridge = pmlsm_sim.canopen.bridge_node:main',
            'composed = pmlsm_sim.composed:main',
            'viewer = pmlsm_sim.view.outside:cli'
        ],
    },
)
