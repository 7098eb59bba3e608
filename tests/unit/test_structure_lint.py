"""tools/structure_lint.py, the house rules of the packages' structure (issue 29, item 4):
each rule on a small source tree written by the test, the pending list's ratchet, and the
project's own tree."""
from __future__ import annotations

import importlib.util
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location('structure_lint', ROOT / 'tools' / 'structure_lint.py')
structure_lint = importlib.util.module_from_spec(_spec)
sys.modules['structure_lint'] = structure_lint     # its dataclass looks its module up by name
_spec.loader.exec_module(structure_lint)


def tree(tmp_path: Path, files: dict[str, str]) -> Path:
    """A src tree: ``{'pkg/a.py': source}`` is written to ``SRC/pkg/pkg/a.py``."""
    src = tmp_path / 'src'
    for name, text in files.items():
        package = name.split('/')[0]
        path = src / package / name
        path.parent.mkdir(parents=True, exist_ok=True)
        for parent in path.relative_to(src / package).parents:
            init = src / package / parent / '__init__.py'
            if parent != Path('.') and not init.exists():
                init.write_text('')
        path.write_text(textwrap.dedent(text))
    return src


@pytest.fixture
def rules(monkeypatch):
    """The lint with rules of the test's own (the project's are for the project's tree)."""
    monkeypatch.setattr(structure_lint, 'LAYERS', {'pkg': ('core', 'upper')})
    monkeypatch.setattr(structure_lint, 'APART', {'pkg.lib': ('pkg.cmd',)})
    monkeypatch.setattr(structure_lint, 'SEALED', {'pkg.suite': ('pkg.cmd.main',)})
    monkeypatch.setattr(structure_lint, 'PENDING', {})
    return structure_lint


def test_a_cycle_through_an_import_inside_a_function_is_found(tmp_path, rules):
    src = tree(tmp_path, {'pkg/a.py': 'import pkg.b\n',
                          'pkg/b.py': 'def f():\n    from pkg import a  # deferred: hides the cycle\n'})
    assert rules.check(src) == ['import cycle: pkg.a -> pkg.b']


def test_a_cycle_under_type_checking_and_by_relative_import_is_found(tmp_path, rules):
    src = tree(tmp_path, {'pkg/a.py': 'from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .b import B\n',
                          'pkg/b.py': 'from .a import x\n', 'pkg/c.py': 'from . import a\n'})
    assert rules.check(src) == ['import cycle: pkg.a -> pkg.b']


def test_no_cycle_no_finding(tmp_path, rules):
    src = tree(tmp_path, {'pkg/a.py': 'import os\nimport pkg.b\n', 'pkg/b.py': 'import json\n'})
    assert rules.check(src) == []


def test_a_layer_that_imports_a_later_one_is_found_and_the_other_way_is_not(tmp_path, rules):
    src = tree(tmp_path, {'pkg/core/rules.py': 'from pkg.upper.node import N\n',
                          'pkg/upper/node.py': 'from pkg.core import other\n', 'pkg/core/other.py': ''})
    problems = rules.check(src)
    assert len(problems) == 1 and 'pkg.core.rules (layer core) imports pkg.upper.node (layer upper' in problems[0]


def test_the_package_init_is_of_the_first_layer(tmp_path, rules):
    src = tree(tmp_path, {'pkg/__init__.py': 'from pkg.upper import node\n', 'pkg/upper/node.py': ''})
    assert len(rules.check(src)) == 1


def test_a_library_module_that_imports_a_command_is_found(tmp_path, rules):
    src = tree(tmp_path, {'pkg/lib/engine.py': 'def f():\n    from pkg.cmd import run  # deferred: x\n',
                          'pkg/cmd/run.py': ''})
    problems = rules.check(src)
    assert len(problems) == 1 and 'pkg.lib imports nothing of pkg.cmd' in problems[0]


def test_a_sealed_package_is_imported_only_by_the_named_module(tmp_path, rules):
    src = tree(tmp_path, {'pkg/suite/case.py': 'from pkg.suite import other\n', 'pkg/suite/other.py': '',
                          'pkg/cmd/main.py': 'from pkg.suite import case\n',
                          'pkg/cmd/other.py': 'import pkg.suite.case\n'})
    problems = rules.check(src)
    assert len(problems) == 1 and 'pkg.cmd.other imports pkg.suite.case: only pkg.cmd.main import' in problems[0]


def test_an_import_inside_a_function_needs_its_reason(tmp_path, rules):
    src = tree(tmp_path, {'pkg/a.py': '''
        def f():
            import json
            # deferred: heavy, only for this command
            import decimal
            import fractions  # deferred: optional
            return json, decimal, fractions
        '''})
    problems = rules.check(src)
    assert len(problems) == 1 and 'import json inside f' in problems[0]


def test_a_built_in_error_needs_its_reason_and_a_project_error_none(tmp_path, rules):
    src = tree(tmp_path, {'pkg/a.py': '''
        class PkgError(Exception):
            pass

        def f(x):
            if x == 1:
                raise ValueError(f'x = {x}: refused')
            if x == 2:
                # builtin: a call out of order by the code itself
                raise RuntimeError('out of order')
            if x == 3:
                raise TypeError('no')  # builtin: as above
            if x == 4:
                raise PkgError('a project error')
            raise NotImplementedError
        '''})
    problems = rules.check(src)
    assert len(problems) == 1 and 'raise ValueError: a project error' in problems[0], problems


def test_long_files_and_functions_are_found(tmp_path, rules):
    body = ''.join(f'    x{i} = {i}\n' for i in range(80))
    src = tree(tmp_path, {'pkg/a.py': f'def short():\n    pass\n\n\ndef long():\n{body}',
                          'pkg/b.py': '\n' * (rules.MAX_FILE_LINES + 1)})
    problems = rules.check(src)
    assert any('long: 81 lines (at most 80)' in p for p in problems), problems
    assert any(f'{rules.MAX_FILE_LINES + 1} lines (at most {rules.MAX_FILE_LINES})' in p for p in problems)
    assert len(problems) == 2


def test_pending_counts_may_not_grow_and_must_be_lowered_when_they_shrink(tmp_path, rules, monkeypatch):
    body = ''.join(f'    x{i} = {i}\n' for i in range(85))
    src = tree(tmp_path, {'pkg/a.py': f'def long():\n{body}'})
    key = ('pkg/pkg/a.py', 'function long')
    monkeypatch.setattr(rules, 'PENDING', {key: 86})
    assert rules.check(src) == []
    monkeypatch.setattr(rules, 'PENDING', {key: 80})
    assert 'where 80 are pending' in rules.check(src)[0]
    monkeypatch.setattr(rules, 'PENDING', {key: 90})
    assert 'lower it to 86' in rules.check(src)[0]


def test_the_project_keeps_the_rules():
    assert structure_lint.check(ROOT / 'src') == []


def test_the_project_rules_name_real_modules():
    """A rule about a prefix that no module has would pass whatever the code does."""
    modules = structure_lint.load(ROOT / 'src')
    prefixes = [*structure_lint.APART, *(p for v in structure_lint.APART.values() for p in v),
                *structure_lint.SEALED, *(p for v in structure_lint.SEALED.values() for p in v),
                *(f'{package}.{layer}' for package, layers in structure_lint.LAYERS.items() for layer in layers)]
    for prefix in prefixes:
        assert any(structure_lint._under(name, prefix) for name in modules), prefix
