"""Message definitions as rosbag2 stores them: the ``ros2msg`` schema text and the type hash."""
from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path
from typing import Iterable, Sequence

from pmlsm_msgs_py.recording.bag.errors import BagError, DefinitionNotFoundError, TypeNameError

METADATA_VERSION = 9
"""rosbag2 bagfile_information version written (Jazzy's; readers such as rosbags accept <= 9)."""

DELIMITER = '=' * 80
"""The 80 ``=`` line that rosbag2 puts before each dependency's ``MSG: pkg/Type`` line."""

MAX_RECURSION_DEPTH = 50
"""Same guard as rosbag2_cpp's ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH."""

INFINITE_S = 9223372036
INFINITE_NS = 854775807
"""RMW_DURATION_INFINITE as (sec, nsec), as rosbag2 dumps infinite QoS durations."""


# --------------------------------------------------------------------------------------------
# Message definitions
# --------------------------------------------------------------------------------------------

# The first token of each non-comment line of a .msg file, with an optional array suffix
# ("pkg/Type[]", "Type[<=5]", "float64[3]"), followed by whitespace: the same pattern as
# rosbag2_cpp's MSG_FIELD_TYPE_REGEX, applied the same way (non-overlapping, left to right).
_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)

# rosbag2_cpp's PRIMITIVE_TYPES plus 'wstring' (a primitive that rosbag2 forgets, which makes
# it fall back to IDL for the whole type; no type of this bench uses wstring).
_PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})

_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_RE = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$', re.ASCII)


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/Type`` or ``pkg/msg/Type`` into ``(pkg, 'msg', Type)``.

    :raises TypeNameError: for anything else (empty parts, extra slashes, bad characters).
    """
    match = _TYPE_RE.match(type_name)
    if not match:
        raise TypeNameError(f'message type name not understood: {type_name!r}')
    pkg, namespace, name = match.groups()
    return pkg, namespace or 'msg', name


def schema_name(type_name: str) -> str:
    """The MCAP schema name rosbag2 uses for a type: ``pkg/msg/Type``."""
    pkg, namespace, name = split_type_name(type_name)
    return f'{pkg}/{namespace}/{name}'


def default_share_dirs() -> list[Path]:
    """Where .msg files are looked for: ``<prefix>/share`` for each AMENT_PREFIX_PATH entry,
    then ``<sys.prefix>/share`` (the venv, where the PyPI ROS wheels put them)."""
    dirs: list[Path] = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share')
    dirs.append(Path(sys.prefix) / 'share')
    unique: list[Path] = []
    for d in dirs:
        if d not in unique:
            unique.append(d)
    return unique


def share_dir_list(share_dirs: str | os.PathLike | Iterable[str | os.PathLike] | None) -> list[Path]:
    if share_dirs is None:
        return default_share_dirs()
    if isinstance(share_dirs, (str, os.PathLike)):
        return [Path(share_dirs)]
    return [Path(d) for d in share_dirs]


def _find_definition_file(pkg: str, namespace: str, name: str, ext: str,
                          share_dirs: Sequence[Path]) -> Path | None:
    for share in share_dirs:
        candidate = share / pkg / namespace / f'{name}{ext}'
        if candidate.is_file():
            return candidate
    return None


def _msg_dependencies(text: str, package_context: str) -> list[str]:
    """Non-primitive field types of a .msg text as ``pkg/Type``, sorted, without duplicates.

    Short names (``Type``) resolve to ``package_context/Type``, exactly as rosbag2 does; so a
    bare ``Header`` inside package ``foo`` means ``foo/Header`` (ROS 2 .msg files spell the
    standard header ``std_msgs/Header``).
    """
    deps: set[str] = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        type_name = match.group(1)
        if type_name in _PRIMITIVE_TYPES:
            continue
        deps.add(type_name if '/' in type_name else f'{package_context}/{type_name}')
    return sorted(deps)


def schema_text(type_name: str,
                share_dirs: str | os.PathLike | Iterable[str | os.PathLike] | None = None) -> str:
    r"""rosbag2's ``ros2msg`` concatenated message definition of ``type_name``.

    The root type's .msg text verbatim; then, depth first, for each dependency in sorted
    order (``std::set`` order of the ``pkg/Type`` strings) that has not appeared anywhere in
    the tree yet: ``"\n" + "=" * 80 + "\n" + "MSG: pkg/Type\n"`` followed by that type's own
    text and, recursively, its own not-yet-seen dependencies. Dependencies are written
    without ``/msg/``, as they are spelled in the .msg files.

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    :param share_dirs: directories holding ``<pkg>/msg/<Type>.msg`` (default:
        :func:`default_share_dirs`).
    :raises DefinitionNotFoundError: a .msg file of the tree is missing.
    :raises TypeNameError: a type name is malformed.
    :raises BagError: the dependency tree is deeper than :data:`MAX_RECURSION_DEPTH`.
    """
    dirs = share_dir_list(share_dirs)
    cache: dict[str, tuple[str, list[str]]] = {}

    def load(name: str) -> tuple[str, list[str]]:
        pkg, namespace, short = split_type_name(name)
        key = f'{pkg}/{namespace}/{short}'
        if key not in cache:
            path = _find_definition_file(pkg, namespace, short, '.msg', dirs)
            if path is None:
                raise DefinitionNotFoundError(
                    f'no .msg definition for {name!r} under {[str(d) for d in dirs]}')
            text = path.read_bytes().decode('utf-8')
            cache[key] = (text, _msg_dependencies(text, pkg))
        return cache[key]

    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'reached max recursion depth resolving definition of {type_name}')
        text, deps = load(name)
        parts = [text]
        for dep in deps:
            dep_key = schema_name(dep)
            if dep_key in seen:
                continue
            seen.add(dep_key)
            parts.append(f'\n{DELIMITER}\nMSG: {dep}\n')
            parts.append(append(dep, depth - 1))
        return ''.join(parts)

    return append(type_name, MAX_RECURSION_DEPTH)


def type_description_hash(type_name: str,
              share_dirs: str | os.PathLike | Iterable[str | os.PathLike] | None = None) -> str:
    """The type's RIHS01 type description hash from ``share/<pkg>/msg/<Type>.json``, or ''.

    rosbag2 (Jazzy) records it as ``topic_type_hash`` / ``type_description_hash``; readers
    compare it only when both sides have one, so '' is always safe.
    """
    pkg, namespace, short = split_type_name(type_name)
    path = _find_definition_file(pkg, namespace, short, '.json', share_dir_list(share_dirs))
    if path is None:
        return ''
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
        full = f'{pkg}/{namespace}/{short}'
        for entry in data.get('type_hashes', []):
            if entry.get('type_name') == full:
                return str(entry.get('hash_string', ''))
    except (OSError, ValueError, AttributeError):
        return ''
    return ''
