"""ament_python package pmlsm_identification: Online recursive least squares of each mover's
ARX model and its exact map to mass M and viscous friction B."""
from setuptools import find_packages, setup

package_name = 'pmlsm_identification'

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
    description=("Online recursive least squares of each mover's ARX model and its exact map to mass M and viscous "
                 "friction B."),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'identifier_node = pmlsm_identification.identifier_node:main'
        ],
    },
)
