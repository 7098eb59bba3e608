"""ament_python package pmlsm_coordinator: Reference, adjacent cross-coupled synergistic
errors, fixed and fuzzy-scheduled coupling gains, metrics."""
from setuptools import find_packages, setup

package_name = 'pmlsm_coordinator'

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
    description=('Reference, adjacent cross-coupled synergistic errors, fixed and fuzzy-scheduled coupling gains, '
                 'metrics.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'coordinator_node = pmlsm_coordinator.coordinator_node:main'
        ],
    },
)
