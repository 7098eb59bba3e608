"""The house rules of the compiled loop's contract (issue 28, item 2), checked on the source.

    python tools/contract_lint.py [ROOT ...]      (default: src; `make lint` runs it)

Three rules, each on the syntax tree of every ``.py`` file:

* **No reading another object's private attributes**: ``x._name`` where ``x`` is not
  ``self`` or ``cls`` (dunders aside), ``getattr(x, '_name')`` and its kin, and
  ``x.__dict__``. A piece offers what others need as public attributes
  or named records (``AxisController.parameters``, ``MoverIdentifier.state``) and takes results
  back through its methods (``AxisController.account``).
* **No private imports across modules**: ``from module import _name``, and imports of
  another package's private module (``import a._b``, ``from a._b import c``; a package's
  own, ``from ._checks import c``, is its business).
* **No kernel with more than** :data:`MAX_KERNEL_ARGS` **arguments**: a function decorated
  with numba's ``njit``/``jit`` groups its inputs in records.

A line that must break a rule for a reason outside this project (a private name of the
standard library or of rclpy) says so with ``# contract: <reason>``. What is not yet brought
under the rules is listed in :data:`PENDING` with its count: the check fails if a count
grows, and also if it shrinks without the list being lowered, so the list only ever gets
shorter and always says what is left. Exit status 1 with one line per finding, 0 when clean.
"""
from __future__ import annotations

import ast
import sys
from collections import Counter
from pathlib import Path

MAX_KERNEL_ARGS = 12
PRAGMA = '# contract:'

#: What is left to bring under the rules, per file and rule (nothing since 2026-12-24:
#: every kernel takes its arrays in named records).
PENDING: dict[tuple[str, str], int] = {}


def _is_kernel(node: ast.FunctionDef) -> bool:
    for deco in node.decorator_list:
        target = deco.func if isinstance(deco, ast.Call) else deco
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, 'id', '')
        if name in ('njit', 'jit'):
            return True
    return False


#: Public despite the underscore: a NamedTuple's documented methods (the records' API).
NAMEDTUPLE_API = {'_replace', '_fields', '_asdict', '_make', '_field_defaults'}


def _private(name: str) -> bool:
    return (name.startswith('_') and not (name.startswith('__') and name.endswith('__'))
            and name not in NAMEDTUPLE_API)


def findings(source: str) -> list[tuple[int, str, str]]:
    """(line, rule key, text) of every break of the rules in ``source`` (a module's text).
    Rule keys: 'private attribute', 'private import', 'kernel NAME' (the argument count is
    the text's first word)."""
    lines = source.splitlines()
    out: list[tuple[int, str, str]] = []

    def excused(lineno: int) -> bool:
        return PRAGMA in lines[lineno - 1] if 0 < lineno <= len(lines) else False

    def own(base: ast.expr) -> bool:
        return isinstance(base, ast.Name) and base.id in ('self', 'cls')

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and (_private(node.attr) or node.attr == '__dict__'):
            if not own(node.value) and not excused(node.lineno):
                what = 'the attribute dictionary' if node.attr == '__dict__' else 'a private attribute'
                out.append((node.lineno, 'private attribute', f'{ast.unparse(node)}: {what} of another object '
                            '(offer what is needed as a public attribute or a record)'))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and \
                node.func.id in ('getattr', 'hasattr', 'setattr', 'delattr') and len(node.args) >= 2 and \
                isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str) and \
                _private(node.args[1].value) and not own(node.args[0]) and not excused(node.lineno):
            out.append((node.lineno, 'private attribute', f'{ast.unparse(node)}: a private attribute of another '
                        'object, by name'))
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ''
            # a private module of one's own package (``from ._checks import x``) is the package's
            foreign_module = node.level == 0 and any(_private(part) for part in module.split('.'))
            for alias in node.names:
                if (_private(alias.name) or foreign_module) and not excused(node.lineno):
                    out.append((node.lineno, 'private import', f'from {"." * node.level}{module} import '
                                f'{alias.name}: a private name of another module'))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if any(_private(part) for part in alias.name.split('.')) and not excused(node.lineno):
                    out.append((node.lineno, 'private import', f'import {alias.name}: a private module'))
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and _is_kernel(node):
            n = len(node.args.posonlyargs) + len(node.args.args) + len(node.args.kwonlyargs)
            if n > MAX_KERNEL_ARGS and not excused(node.lineno):
                out.append((node.lineno, f'kernel {node.name}', f'{n} arguments: kernel {node.name} takes more than '
                            f'{MAX_KERNEL_ARGS} (group them in records)'))
    return out


def ratchet(counts: Counter[tuple[str, str]], where: dict[tuple[str, str], list[str]],
            pending: dict[tuple[str, str], int], owner: str) -> list[str]:
    """The findings a pending list does not cover: every (file, rule) whose count is above its
    entry in ``pending`` (the new findings listed), or below it (the entry to lower, so the
    list only ever shrinks); ``owner`` names the file that holds the list."""
    problems: list[str] = []
    for key in sorted(set(counts) | set(pending)):
        have, allowed = counts.get(key, 0), pending.get(key, 0)
        if have > allowed:
            problems.extend(where[key] if allowed == 0 else
                            [f'{key[0]}: {key[1]}: {have} where {allowed} are pending (PENDING in '
                             f'{owner}); the new one(s):'] + where[key])
        elif have < allowed:
            problems.append(f'{key[0]}: {key[1]}: {have} left where PENDING in {owner} says '
                            f'{allowed}: lower it to {have}' + (' (remove the entry)' if have == 0 else ''))
    return problems


def check(roots: list[Path]) -> list[str]:
    """The problems in the ``.py`` files under ``roots``, as lines (none: clean)."""
    counts: Counter[tuple[str, str]] = Counter()
    where: dict[tuple[str, str], list[str]] = {}
    for root in roots:
        for path in sorted(root.rglob('*.py')):
            parts = path.relative_to(root).parts
            key_file = '/'.join(parts[1:] if len(parts) > 2 and parts[0] == parts[1] else parts)  # pkg/pkg/x -> pkg/x
            for lineno, rule, text in findings(path.read_text(encoding='utf-8')):
                key = (key_file, rule)
                weight = int(text.split()[0]) if rule.startswith('kernel ') else 1
                counts[key] += weight
                where.setdefault(key, []).append(f'{path}:{lineno}: {text}')
    return ratchet(counts, where, PENDING, 'tools/contract_lint.py')


def main(argv: list[str] | None = None) -> int:
    roots = [Path(a) for a in (sys.argv[1:] if argv is None else argv)] or [Path('src')]
    problems = check(roots)
    for line in problems:
        print(line)
    return 1 if problems else 0


if __name__ == '__main__':
    raise SystemExit(main())
