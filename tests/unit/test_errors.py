"""Every error the project defines derives from the one base, ``pmlsm_msgs_py.core.errors.PmlsmError``
(issue 29), and keeps the built-in class its callers catch; checked on what a fresh
interpreter finds when it imports every module of the five packages."""
from __future__ import annotations

import json
import subprocess
import sys

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.contract.views import ContractError
from pmlsm_sim.bench.errors import InputError, ScenarioError

PACKAGES = ('pmlsm_axis', 'pmlsm_coordinator', 'pmlsm_identification', 'pmlsm_sim', 'pmlsm_msgs_py')

_FIND = r'''
import importlib, inspect, json, pkgutil, sys
from pmlsm_msgs_py.core.errors import PmlsmError
found, outside = [], []
for package in sys.argv[1:]:
    root = importlib.import_module(package)
    for info in pkgutil.walk_packages(root.__path__, package + '.'):
        if info.name.rsplit('.', 1)[-1] == '__main__':
            continue
        module = importlib.import_module(info.name)
        for name, cls in vars(module).items():
            # errors: Exception's subclasses (a KeyboardInterrupt of the project's, such as the
            # launcher's SIGTERM, is a stop, not an error, and must pass `except Exception`)
            if inspect.isclass(cls) and issubclass(cls, Exception) and cls.__module__ == info.name:
                found.append(f'{info.name}.{name}')
                if not issubclass(cls, PmlsmError):
                    outside.append(f'{info.name}.{name}')
print(json.dumps({'found': found, 'outside': outside}))
'''


def test_every_error_class_of_the_five_packages_derives_from_the_one_base():
    out = subprocess.run([sys.executable, '-c', _FIND, *PACKAGES], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result['outside'] == [], result['outside']
    assert len(result['found']) >= 25, result['found']      # the walk saw the packages' errors


def test_an_error_is_still_the_built_in_class_its_callers_catch():
    for cls, builtin in ((ContractError, ValueError), (InputError, ValueError), (ScenarioError, ValueError)):
        assert issubclass(cls, PmlsmError) and issubclass(cls, builtin)
    try:
        raise ScenarioError('scenario x.yaml: field y: allowed 1-2')
    except PmlsmError as exc:
        assert str(exc) == 'scenario x.yaml: field y: allowed 1-2'
