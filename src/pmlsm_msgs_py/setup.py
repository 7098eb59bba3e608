"""ament_python package pmlsm_msgs_py: The contract of the PMLSM bench: topic names, QoS
profiles and typed views over common_interfaces messages."""
from setuptools import find_packages, setup

package_name = 'pmlsm_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name + '.core': ['recorder_profile.xml', 'recorded_writer_profile.xml',
                                           'composed_profile.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},      # colcon test runs pytest (setup.cfg: the shared suite)
    zip_safe=True,
    maintainer='PMLSM bench maintainers',
    maintainer_email='pmlsm-bench@example.org',
    description=('The contract of the PMLSM bench: topic names, QoS profiles and typed views over common_interfaces '
                 'messages.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = pmlsm_msgs_py.recording.recorder:main',
            'pmlsm-topic = pmlsm_msgs_py.cli.topic:main',
            'pmlsm-lifecycle = pmlsm_msgs_py.runtime.lifecycle:main',
        ],
    },
)
