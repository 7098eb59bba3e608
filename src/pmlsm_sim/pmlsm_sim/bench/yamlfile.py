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
from pathlib import Path

import yaml

from .errors import InputError

MAX_BYTES = 1 << 20        # 1 MiB: a scenario is a few hundred bytes
MAX_DEPTH = 32             # nesting levels of mappings and lists
MAX_NODES = 100_000        # values after alias expansion ("billion laughs")


class _Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 floats and refused duplicate keys."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[object, yaml.Node] = {}
        for key_node, _ in node.value:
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
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver('tag:yaml.org,2002:float',
                              re.compile(r'^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$'),
                              list('-+0123456789.'))


def _measure(node: yaml.Node) -> tuple[int, int]:
    """(depth, number of values after alias expansion) of a composed node graph, each
    shared node measured once (aliases make the graph a DAG, not a tree)."""
    memo: dict[int, tuple[int, int]] = {}
    stack: list[tuple[yaml.Node, bool]] = [(node, False)]
    while stack:
        current, children_done = stack.pop()
        if id(current) in memo:
            continue
        if isinstance(current, yaml.ScalarNode):
            memo[id(current)] = (0, 1)
            continue
        children = [v for pair in current.value for v in pair] if isinstance(current, yaml.MappingNode) \
            else list(current.value)
        if not children_done:
            stack.append((current, True))
            stack.extend((c, False) for c in children if id(c) not in memo)
            continue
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
    depth, count = _measure(node)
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
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise error(f'{what} {path}: {size} bytes is too large for a {what} file (at most {MAX_BYTES})')
        raw = path.read_bytes()
    except OSError as exc:
        raise error(f'{what} {path}: cannot be read: {exc.strerror or exc}') from None
    if len(raw) > MAX_BYTES:
        raise error(f'{what} {path}: too large for a {what} file (at most {MAX_BYTES} bytes)')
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
