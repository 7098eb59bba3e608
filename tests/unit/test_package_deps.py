"""Every package declares what it imports, under a rosdep key that resolves.

For each of the five packages: every module outside the standard library and the project
that its sources import (the ``import`` statements, also those inside functions) must be a
dependency in its ``package.xml``, under the key :data:`KEYS` gives it; and every key a
``package.xml`` names must be a ROS package of the install (importable), a rosdistro key
(:data:`ROSDISTRO_KEYS`, checked by hand against ros/rosdistro 8468e88ccd of 2026-08-22,
``rosdep/python.yaml``: CI has no network to look again; likewise :data:`JAZZY_ONLY`), or a
key of the project's own
``rosdep/pmlsm.yaml`` whose pip packages are in requirements.txt. Before (issue 29),
``rosdep install --from-paths src`` failed on python3-dask, python3-distributed,
python3-optuna, python3-mcap and python3-mcap-ros2-support, and foxglove-sdk, which the
viewer imports, was not declared."""
from __future__ import annotations

import ast
import importlib.util
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ('pmlsm_msgs_py', 'pmlsm_sim', 'pmlsm_axis', 'pmlsm_identification', 'pmlsm_coordinator')

#: The rosdep key of each third-party module the sources import.
KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'numba': 'python3-numba', 'yaml': 'python3-yaml',
        'matplotlib': 'python3-matplotlib', 'mcap_ros2': 'mcap-ros2-support', 'mcap': 'python3-mcap-pip',
        'dask': 'python3-dask-pip', 'distributed': 'python3-distributed-pip', 'optuna': 'python3-optuna-pip',
        'foxglove': 'python3-foxglove-sdk-pip', 'can': 'python3-can', 'canopen': 'python3-canopen-pip'}
#: Keys of rosdistro's rosdep/python.yaml this project uses (see the module docstring).
ROSDISTRO_KEYS = {'python3-numpy', 'python3-scipy', 'python3-numba', 'python3-yaml', 'python3-matplotlib',
                  'python3-pytest', 'python3-hypothesis', 'mcap-ros2-support', 'python3-can'}
#: ROS Jazzy packages the pip install does not carry (not importable here), checked by hand
#: against ros/rosdistro 8468e88ccd, jazzy/distribution.yaml: the launch file's and the CDR
#: plan's.
JAZZY_ONLY = {'launch', 'launch_ros', 'rosidl_runtime_py'}


def _depends(package: str) -> dict[str, set[str]]:
    root = ET.parse(ROOT / 'src' / package / 'package.xml').getroot()
    out: dict[str, set[str]] = {}
    for element in root:
        if element.tag.endswith('depend'):
            out.setdefault(element.tag, set()).add(element.text.strip())
    return out


def _imports(package: str) -> set[str]:
    """Top-level modules the package's sources import (absolute imports only)."""
    found: set[str] = set()
    # setup.py imports setuptools, the build tool of ament_python (build_type), not a dependency
    sources = [p for p in (ROOT / 'src' / package).rglob('*.py') if 'build' not in p.parts and p.name != 'setup.py']
    for path in sources:
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                found.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split('.')[0])
    return found


def _own_keys() -> dict[str, list[str]]:
    rules = yaml.safe_load((ROOT / 'rosdep' / 'pmlsm.yaml').read_text())
    return {key: rule['*']['pip']['packages'] for key, rule in rules.items()}


def _required_pip() -> set[str]:
    names = set()
    for name in ('requirements.txt', 'requirements-test.txt'):
        for line in (ROOT / name).read_text().splitlines():
            match = re.match(r'\s*([A-Za-z0-9_.\-\[\]]+)\s*==', line)
            if match:
                names.add(match.group(1).split('[')[0].lower())
    return names


@pytest.mark.parametrize('package', PACKAGES)
def test_every_third_party_import_is_declared_under_its_key(package):
    declared = set().union(*_depends(package).values())
    third_party = {m for m in _imports(package) - set(sys.stdlib_module_names) - set(PACKAGES)}
    missing = []
    for module in sorted(third_party):
        key = KEYS.get(module, module)      # a ROS package's key is its name
        if key not in declared:
            missing.append(f'{module} (key {key})')
    assert not missing, f'{package}/package.xml does not declare: {", ".join(missing)}'


@pytest.mark.parametrize('package', PACKAGES)
def test_every_declared_key_resolves(package):
    own = _own_keys()
    unknown = []
    for key in sorted(set().union(*_depends(package).values())):
        if key in PACKAGES or key in ROSDISTRO_KEYS or key in own or key in JAZZY_ONLY:
            continue
        if importlib.util.find_spec(key) is None:   # a ROS package of the install is importable by its name
            unknown.append(key)
    assert not unknown, f'{package}/package.xml: keys no rosdep source resolves: {unknown}'


def test_the_projects_own_keys_install_what_requirements_pin():
    pinned = _required_pip()
    for key, packages in _own_keys().items():
        assert key.startswith('python3-') and key.endswith('-pip'), key
        assert {p.lower() for p in packages} <= pinned, (key, packages)


def test_every_test_module_belongs_to_one_package_and_each_package_runs_its_own():
    """``colcon test`` runs, for each package, its modules of the shared suite
    (tests/packages.py): every test module is some package's, exactly one's, and each
    package's setup.cfg points pytest at the suite with its own name."""
    import configparser

    from packages import OWNERS
    found = sorted(p.relative_to(ROOT / 'tests').as_posix() for p in (ROOT / 'tests').rglob('test_*.py'))
    owned = [m for modules in OWNERS.values() for m in modules]
    assert sorted(owned) == found, (sorted(set(found) - set(owned)), sorted(set(owned) - set(found)))
    assert len(owned) == len(set(owned))
    assert set(OWNERS) == set(PACKAGES)
    for package in PACKAGES:
        cfg = configparser.ConfigParser()
        cfg.read(ROOT / 'src' / package / 'setup.cfg')
        assert cfg['tool:pytest']['testpaths'].split() == ['../../tests'], package
        assert cfg['tool:pytest']['addopts'].split() == [f'--package={package}'], package
