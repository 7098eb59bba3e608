"""tools/contract_lint.py, the house rules of the compiled loop's contract (issue 28, item 2):
each rule on hand-written snippets, the pending list's ratchet, and the tree itself."""
from __future__ import annotations

import importlib.util
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location('contract_lint', ROOT / 'tools' / 'contract_lint.py')
contract_lint = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(contract_lint)


def rules(source: str) -> list[tuple[int, str]]:
    return [(line, rule) for line, rule, _ in contract_lint.findings(textwrap.dedent(source))]


def test_a_private_attribute_of_another_object_is_found_and_ones_own_are_not():
    assert rules('''
        class A:
            def f(self, other):
                self._mine = other._theirs
                return cls._x, other.__class__, other.public
        ''') == [(4, 'private attribute')]


def test_a_private_import_is_found_and_a_public_one_is_not():
    assert rules('from .engine import Engine, _hidden\nfrom os import path\n') == [(1, 'private import')]


def test_a_private_attribute_by_name_or_through_the_dict_is_found():
    assert rules('''
        getattr(other, '_x', None)
        hasattr(other, 'public')
        setattr(self, '_mine', 1)
        other.__dict__.get('_y')
        self.__dict__
        ''') == [(2, 'private attribute'), (5, 'private attribute')]


def test_another_packages_private_module_is_found_and_ones_own_is_not():
    assert rules('import numba._helperlib\nfrom rclpy._rclpy_pybind11 import Node\nfrom ._checks import check_dt\n') \
        == [(1, 'private import'), (2, 'private import')]


@pytest.mark.parametrize('decorator', ['@numba.njit(cache=True)', '@njit', '@numba.jit(nopython=True)'])
def test_a_kernel_with_more_than_twelve_arguments_is_found(decorator):
    args13 = ', '.join(f'a{i}' for i in range(13))
    args12 = ', '.join(f'a{i}' for i in range(12))
    source = f'{decorator}\ndef big({args13}):\n    pass\n\n{decorator}\ndef fits({args12}):\n    pass\n' \
             f'\ndef plain({args13}):\n    pass\n'
    found = contract_lint.findings(source)
    assert [(rule, text.split()[0]) for _, rule, text in found] == [('kernel big', '13')]


def test_a_line_that_says_why_is_excused():
    assert rules('os._exit(0)  # contract: the standard library\'s\nos._exit(1)\n') == [(2, 'private attribute')]


def test_the_pending_list_can_only_shrink_and_must_be_lowered(tmp_path, monkeypatch):
    pkg = tmp_path / 'pkg' / 'pkg'
    pkg.mkdir(parents=True)
    (pkg / 'm.py').write_text('def f(o):\n    return o._a, o._b\n')
    monkeypatch.setattr(contract_lint, 'PENDING', {('pkg/m.py', 'private attribute'): 2})
    assert contract_lint.check([tmp_path]) == []
    monkeypatch.setattr(contract_lint, 'PENDING', {('pkg/m.py', 'private attribute'): 3})
    (problem,) = contract_lint.check([tmp_path])
    assert 'pkg/m.py: private attribute: 2 left where PENDING' in problem and 'lower it to 2' in problem
    monkeypatch.setattr(contract_lint, 'PENDING', {('pkg/m.py', 'private attribute'): 1})
    problems = contract_lint.check([tmp_path])
    assert '2 where 1 are pending' in problems[0] and len(problems) == 3       # the count, then each line
    monkeypatch.setattr(contract_lint, 'PENDING', {})
    assert [p.split(': ', 1)[0] for p in contract_lint.check([tmp_path])] == [f'{pkg / "m.py"}:2'] * 2


def test_the_source_tree_keeps_the_rules():
    assert contract_lint.check([ROOT / 'src']) == []
