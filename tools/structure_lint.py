"""The house rules of the packages' structure (issue 29, item 4), checked on the source.

    python tools/structure_lint.py [SRC]      (default: src; `make lint` runs it)

Each rule on the syntax trees of every module under ``SRC/<package>/<package>/``:

* **No import cycle** between the project's modules, counting every import: at the top,
  inside functions and under ``TYPE_CHECKING``. A cycle is reported with the modules on it.
* **Layers in order**: a module of a layered package imports only its own layer and the
  layers before it (:data:`LAYERS`; the package's ``__init__`` belongs to its first layer).
* **Apart**: the modules under a prefix import none under the prefixes :data:`APART` names
  (the bench library no command, no fault case, no viewer).
* **Sealed**: a package that only the modules :data:`SEALED` names (and its own) import
  (the fault suite, whose one entry is ``pmlsm faults``).
* **An import inside a function only where it is deferred on purpose**, with a comment
  ``# deferred: <why>`` on its line or the line before (a heavy or optional import that a
  command must not pay for at start, or a module that needs ROS in a module that must not).
* **Files of at most** :data:`MAX_FILE_LINES` **lines, functions of at most**
  :data:`MAX_FUNCTION_LINES` **lines** (a function's lines from its ``def`` to its last
  statement, its nested functions included).

What is not yet brought under a rule is listed in :data:`PENDING` with its count (lines for
a long file or function, imports for a file's undeferred imports): the check fails if a
count grows, and also if it shrinks without the list being lowered, so the list only ever
gets shorter and always says what is left (the pattern of ``tools/contract_lint.py``).
Exit status 1 with one line per finding, 0 when clean.
"""
from __future__ import annotations

import ast
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))       # the lints beside this one
from contract_lint import ratchet  # noqa: E402  (the pending list's rule, written once there)

MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 80
DEFERRED = '# deferred:'
#: Built-in error classes a project module raises only with a reason on the line (or the one
#: before): every error the project raises for a caller derives from PmlsmError
#: (pmlsm_msgs_py.core.errors); a built-in one is for a broken invariant of the code itself.
BUILTIN = '# builtin:'
BUILTIN_ERRORS = frozenset({'Exception', 'ValueError', 'RuntimeError', 'TypeError', 'KeyError', 'IndexError',
                            'LookupError', 'OSError', 'AttributeError', 'AssertionError'})

#: Layered packages: the subpackages in order; a module may import its own layer and those before it.
LAYERS: dict[str, tuple[str, ...]] = {
    'pmlsm_msgs_py': ('core', 'contract', 'runtime', 'recording', 'cli'),
}
#: Modules under the key import nothing under the prefixes of the value.
APART: dict[str, tuple[str, ...]] = {
    'pmlsm_sim.bench': ('pmlsm_sim.commands', 'pmlsm_sim.faults', 'pmlsm_sim.view'),
}
#: Packages only the listed modules (and the package's own) may import.
SEALED: dict[str, tuple[str, ...]] = {
    'pmlsm_sim.faults': ('pmlsm_sim.commands.cli',),
}

#: What is left to bring under the rules: (file under SRC, rule) -> count (lines). On
#: 2026-12-25 every import cycle, layer break and undeferred import inside a function was
#: gone; these long files and functions were left.
PENDING: dict[tuple[str, str], int] = {
}


@dataclass
class Module:
    name: str                   # dotted, e.g. pmlsm_sim.bench.engine
    path: Path
    is_package: bool
    tree: ast.Module
    lines: list[str]
    imports: list[tuple[int, str]] = field(default_factory=list)   # (line, project module imported)


def module_name(src: Path, path: Path) -> tuple[str, bool]:
    """The dotted name of ``SRC/<pkg>/<pkg>/a/b.py`` (``pkg.a.b``) and whether it is a package."""
    parts = list(path.relative_to(src).parts[1:])
    is_package = parts[-1] == '__init__.py'
    parts = parts[:-1] if is_package else [*parts[:-1], parts[-1][:-3]]
    return '.'.join(parts), is_package


def load(src: Path) -> dict[str, Module]:
    """Every module of the packages under ``src``, parsed, with its imports of project modules."""
    modules: dict[str, Module] = {}
    for path in sorted(src.glob('*/*/**/*.py')):
        if path.relative_to(src).parts[0] != path.relative_to(src).parts[1]:
            continue                                    # setup.py, launch files, tests of a package
        name, is_package = module_name(src, path)
        text = path.read_text(encoding='utf-8')
        modules[name] = Module(name, path, is_package, ast.parse(text), text.splitlines())
    for module in modules.values():
        module.imports = _project_imports(module, modules)
    return modules


def _project_imports(module: Module, modules: dict[str, Module]) -> list[tuple[int, str]]:
    found: list[tuple[int, str]] = []
    for node in ast.walk(module.tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                package = module.name.split('.') if module.is_package else module.name.split('.')[:-1]
                package = package[:len(package) - (node.level - 1)]
                base = '.'.join([*package, base] if base else package)
            # ``from a import b``: the module a.b if there is one, else a (b is a name in it)
            targets = [f'{base}.{alias.name}' if f'{base}.{alias.name}' in modules else base for alias in node.names]
        else:
            continue
        resolved = set()
        for target in targets:
            # ``import a.b.c`` loads a, a.b and a.b.c; the edge that matters is the deepest module
            while target and target not in modules:
                target = target.rpartition('.')[0]
            if target and target != module.name and target not in resolved:
                resolved.add(target)
                found.append((node.lineno, target))
    return found


def cycles(modules: dict[str, Module]) -> list[list[str]]:
    """The import cycles: each strongly connected component of more than one module, sorted."""
    edges = {name: sorted({t for _, t in m.imports}) for name, m in modules.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in sorted(edges):                          # iterative Tarjan: no recursion limit
        if root in index:
            continue
        work = [(root, iter(edges[root]))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges[child])))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return sorted(out)


def _layer(name: str) -> tuple[str, int] | None:
    package, _, rest = name.partition('.')
    layers = LAYERS.get(package)
    if layers is None:
        return None
    sub = rest.partition('.')[0]
    return package, layers.index(sub) if sub in layers else 0


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + '.')


def import_findings(modules: dict[str, Module]) -> list[tuple[Path, int, str, str]]:
    """(path, line, rule key, text) of every import that breaks the layers, APART or SEALED."""
    out = []
    for module in modules.values():
        mine = _layer(module.name)
        for lineno, target in module.imports:
            theirs = _layer(target)
            if mine and theirs and mine[0] == theirs[0] and theirs[1] > mine[1]:
                layers = LAYERS[mine[0]]
                out.append((module.path, lineno, 'layer', f'{module.name} (layer {layers[mine[1]]}) imports '
                            f'{target} (layer {layers[theirs[1]]}, a later one)'))
            for prefix, banned in APART.items():
                if _under(module.name, prefix):
                    for other in banned:
                        if _under(target, other):
                            out.append((module.path, lineno, 'apart', f'{module.name} imports {target}: '
                                        f'{prefix} imports nothing of {other}'))
            for sealed, allowed in SEALED.items():
                if _under(target, sealed) and not _under(module.name, sealed) and module.name not in allowed:
                    out.append((module.path, lineno, 'sealed', f'{module.name} imports {target}: only '
                                f'{", ".join(allowed)} import {sealed}'))
    return out


def _end(node: ast.AST) -> int:
    return max(getattr(n, 'end_lineno', 0) or 0 for n in ast.walk(node))


def module_findings(module: Module) -> list[tuple[int, str, str, int]]:
    """(line, rule key, text, weight) of a module's long file, long functions and undeferred
    imports inside functions. The weight is what PENDING counts (lines, or 1 an import)."""
    out = []
    if len(module.lines) > MAX_FILE_LINES:
        out.append((1, 'file lines', f'{len(module.lines)} lines (at most {MAX_FILE_LINES})', len(module.lines)))

    def marked(lineno: int, mark: str) -> bool:
        return any(mark in module.lines[i - 1] for i in (lineno, lineno - 1) if 0 < i <= len(module.lines))

    def deferred(lineno: int) -> bool:
        return marked(lineno, DEFERRED)

    for node in ast.walk(module.tree):
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and isinstance(node.exc.func, ast.Name) \
                and node.exc.func.id in BUILTIN_ERRORS and not marked(node.lineno, BUILTIN):
            out.append((node.lineno, 'built-in error', f'raise {node.exc.func.id}: a project error (one that derives '
                        f'from PmlsmError), or say why it is built-in ({BUILTIN} ...)', 1))
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            length = _end(node) - first + 1
            if length > MAX_FUNCTION_LINES:
                out.append((node.lineno, f'function {node.name}', f'{node.name}: {length} lines (at most '
                            f'{MAX_FUNCTION_LINES})', length))
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)) and not deferred(sub.lineno):
                    out.append((sub.lineno, 'import in a function', f'{ast.unparse(sub)} inside {node.name}: at '
                                f'the top, or say why it waits ({DEFERRED} ...)', 1))
    # an import in a nested function is found once per enclosing function: count it once
    seen: set[tuple[int, str]] = set()
    unique = []
    for item in out:
        key = (item[0], item[1])
        if key not in seen:
            seen.add(key)
            unique.append(item)
    return unique


def check(src: Path) -> list[str]:
    """The problems of the packages under ``src``, as lines (none: clean)."""
    modules = load(src)
    problems = [f'import cycle: {" -> ".join(c)}' for c in cycles(modules)]
    problems += [f'{path}:{line}: {text}' for path, line, _, text in import_findings(modules)]
    counts: Counter[tuple[str, str]] = Counter()
    where: dict[tuple[str, str], list[str]] = {}
    for module in modules.values():
        key_file = str(module.path.relative_to(src))
        for lineno, rule, text, weight in module_findings(module):
            key = (key_file, rule)
            counts[key] += weight
            where.setdefault(key, []).append(f'{module.path}:{lineno}: {text}')
    return problems + ratchet(counts, where, PENDING, 'tools/structure_lint.py')


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    problems = check(Path(args[0]) if args else Path('src'))
    for line in problems:
        print(line)
    return 1 if problems else 0


if __name__ == '__main__':
    raise SystemExit(main())
