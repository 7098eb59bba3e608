"""Reading the bench's YAML files (scenarios, ROS parameter files) with file-level checks.

A file is refused, with its path and what is wrong, when it is larger than
:data:`MAX_BYTES`, not UTF-8 text, not valid YAML, nested deeper than :data:`MAX_DEPTH`,
expands (through aliases) to more than :data:`MAX_NODES` values, or repeats a key in one
mapping (YAML's "last one wins" would silently drop the first value).

Numbers are read as YAML 1.2 reads them: ``1e6`` and ``1.0e-3`` are floats, as a user
writes them, not strings (PyYAML follows YAML 1.1, which needs ``1.0e+6``).
"""
from __future__ import annotations

import re
import stat
from pathlib import Path

import yaml

from pmlsm_sim.bench.errors import InputError

MAX_BYTES = 1 << 20        # 1 MiB: a scenario is a few hundred bytes
MAX_DEPTH = 32             # nesting levels of mappings and lists
MAX_NODES = 100_000        # values after alias expansion ("billion laughs")


class _Loader(yaml.SafeLoader):
    """SafeLoader reading plain scalars as YAML 1.2's core schema does, refusing duplicate keys."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[object, yaml.Node] = {}
        for key_node, _ in node.value:                   # the mapping's own keys (a merge may override)
            if key_node.tag == 'tag:yaml.org,2002:merge':
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, f'unhashable key {key!r}', key_node.start_mark) from None
            if duplicate:
                first = seen[key].start_mark
                raise InputError(f'duplicate key {key!r} at line {key_node.start_mark.line + 1} '
                                 f'(first at line {first.line + 1}); each key may appear once')
            seen[key] = key_node
        return super().construct_mapping(node, deep)     # merges (<<) first, then the own keys


# YAML 1.2's core schema for plain scalars, instead of PyYAML's YAML 1.1 (where `on` and
# `yes` are true, `1:30` is 90 and `1_0` is 10, and `1e6` is a string).
_Loader.yaml_implicit_resolvers = {}
for _tag, _pattern, _first in (
        ('tag:yaml.org,2002:bool', r'^(?:true|True|TRUE|false|False|FALSE)$', 'tTfF'),
        ('tag:yaml.org,2002:int', r'^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$', '-+0123456789'),
        ('tag:yaml.org,2002:float', r'^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?'
                                    r'|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$', '-+0123456789.'),
        ('tag:yaml.org,2002:null', r'^(?:~|null|Null|NULL|)$', ['~', 'n', 'N', '']),
        ('tag:yaml.org,2002:merge', r'^<<$', '<')):
    _Loader.add_implicit_resolver(_tag, re.compile(_pattern), list(_first))


def _construct_int(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int:
    text = loader.construct_scalar(node)
    if text.startswith('0o'):
        return int(text[2:], 8)
    return int(text, 16) if text.startswith('0x') else int(text, 10)


_Loader.add_constructor('tag:yaml.org,2002:int', _construct_int)


def _measure(node: yaml.Node) -> tuple[int, int]:
    """(depth, number of values after alias expansion) of a composed node graph, each
    shared node measured once (aliases make the graph a DAG, not a tree).

    :raises InputError: an alias refers to a node that contains it (``x: &x [*x]``), which
        no reader can expand.
    """
    memo: dict[int, tuple[int, int]] = {}
    open_nodes: set[int] = set()                 # on the current path: seen again means a cycle
    stack: list[tuple[yaml.Node, bool]] = [(node, False)]
    while stack:
        current, children_done = stack.pop()
        if id(current) in memo:
            continue
        if not children_done and id(current) in open_nodes:
            mark = current.start_mark
            raise InputError(f'an alias at line {mark.line + 1} refers to a value that contains it (a cycle)')
        if isinstance(current, yaml.ScalarNode):
            memo[id(current)] = (0, 1)
            continue
        children = [v for pair in current.value for v in pair] if isinstance(current, yaml.MappingNode) \
            else list(current.value)
        if not children_done:
            open_nodes.add(id(current))
            stack.append((current, True))
            for child in children:
                if id(child) in open_nodes:
                    mark = child.start_mark
                    raise InputError(f'an alias at line {mark.line + 1} refers to a value that contains it '
                                     '(a cycle)')
                if id(child) not in memo:
                    stack.append((child, False))
            continue
        open_nodes.discard(id(current))
        depth = 1 + max((memo[id(c)][0] for c in children), default=0)
        count = 1 + sum(memo[id(c)][1] for c in children)
        memo[id(current)] = (depth, min(count, MAX_NODES + 1))
    return memo[id(node)]


def parse_yaml(text: str, where: str, error: type[InputError] = InputError) -> object:
    """The document in ``text`` (``where`` names it in errors), with the checks above;
    a refusal raises ``error``."""
    try:
        node = yaml.compose(text, Loader=_Loader)
    except RecursionError:
        raise error(f'{where}: nested too deeply (more than {MAX_DEPTH} levels)') from None
    except yaml.YAMLError as exc:
        raise error(f'{where}: not valid YAML: {_one_line(exc)}') from None
    if node is None:
        return None
    try:
        depth, count = _measure(node)
    except InputError as exc:
        raise error(f'{where}: {exc}') from None
    if depth > MAX_DEPTH:
        raise error(f'{where}: nested too deeply ({depth} levels; at most {MAX_DEPTH})')
    if count > MAX_NODES:
        raise error(f'{where}: too many values once aliases are expanded (more than {MAX_NODES})')
    loader = _Loader(text)
    try:
        return loader.construct_document(node)
    except InputError as exc:
        raise error(f'{where}: {exc}') from None
    except yaml.YAMLError as exc:
        raise error(f'{where}: not valid YAML: {_one_line(exc)}') from None
    finally:
        loader.dispose()


def read_yaml(path: Path, what: str = 'file', error: type[InputError] = InputError) -> object:
    """Read and parse the YAML file ``path`` (``what`` it is, for errors: 'scenario', ...);
    a refusal raises ``error``."""
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            # a device (/dev/zero reads without end), a FIFO (blocks), a directory
            raise error(f'{what} {path}: not a regular file; a {what} is a YAML text file')
        if info.st_size > MAX_BYTES:
            raise error(f'{what} {path}: {info.st_size} bytes is too large (at most {MAX_BYTES})')
        with path.open('rb') as f:
            raw = f.read(MAX_BYTES + 1)           # bounded, even if the file grows meanwhile
    except OSError as exc:
        raise error(f'{what} {path}: cannot be read: {exc.strerror or exc}') from None
    if len(raw) > MAX_BYTES:
        raise error(f'{what} {path}: too large (at most {MAX_BYTES} bytes)')
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise error(f'{what} {path}: not UTF-8 text (byte {exc.start} is 0x{raw[exc.start]:02x}); '
                         f'a {what} is a YAML text file') from None
    if '\x00' in text:
        raise error(f'{what} {path}: not a text file (it holds NUL bytes); a {what} is a YAML text file')
    return parse_yaml(text, f'{what} {path}', error)


def _one_line(exc: yaml.YAMLError) -> str:
    text = ' '.join(str(exc).split())
    return text if len(text) <= 300 else text[:297] + '...'
