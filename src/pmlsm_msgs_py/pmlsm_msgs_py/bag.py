"""Write rosbag2-compatible MCAP bags without rosbag2 (pure Python, no rclpy).

PyPI has no rosbag2 wheels, so the bench writes what ``ros2 bag record -s mcap`` writes:

* a bag *directory* holding ``<dirname>_0.mcap`` and a ``metadata.yaml``
  (``rosbag2_bagfile_information``, version 9, storage identifier ``mcap``);
* in the MCAP file: profile ``ros2``; one schema per message type, named ``pkg/msg/Type``,
  encoding ``ros2msg``, whose data is the concatenated message definition built exactly as
  rosbag2_cpp's ``LocalMessageDefinitionSource`` builds it (see :func:`schema_text`); one
  channel per topic with message encoding ``cdr`` and the metadata ``offered_qos_profiles``
  (YAML text as rosbag2 dumps it) and ``topic_type_hash``; a ``rosbag2`` metadata record
  with the serialized bag information, as rosbag2's mcap plugin writes on close.

Crash safety: messages are grouped into chunks (each with a CRC of its uncompressed data)
of at most ``chunk_size`` bytes, and each finished chunk is handed to the operating system at
once (the file is written through, not buffered in the process). A chunk is also closed when
``flush_interval_s`` has passed since the last one, so a SIGKILL loses at most the chunk in
progress, i.e. at most ``chunk_size`` bytes or ``flush_interval_s`` seconds of messages. The
summary, indexes and metadata.yaml are written by :meth:`BagWriter.close`; a file cut short
by a crash still reads front to back with ``mcap.stream_reader.StreamReader`` up to its last
complete chunk, and :func:`recover` rewrites such a bag into a complete one.

Times are integer nanoseconds throughout (``log_time_ns``: when the recorder received the
message; ``publish_time_ns``: the publisher's source timestamp).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import struct
import sys
import time
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Iterable, Sequence

import yaml
from mcap.writer import CompressionType, Writer

__all__ = [
    'BagError', 'DefinitionNotFoundError', 'TypeNameError', 'BagWriter', 'TopicInfo',
    'schema_text', 'schema_name', 'split_type_name', 'default_share_dirs', 'type_description_hash',
    'qos_profile_dict', 'qos_profiles_yaml', 'recover', 'METADATA_VERSION', 'DELIMITER',
    'MAX_RECURSION_DEPTH',
]

METADATA_VERSION = 9
"""rosbag2 bagfile_information version written (Jazzy's; readers such as rosbags accept <= 9)."""

DELIMITER = '=' * 80
"""The 80 ``=`` line that rosbag2 puts before each dependency's ``MSG: pkg/Type`` line."""

MAX_RECURSION_DEPTH = 50
"""Same guard as rosbag2_cpp's ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH."""

_INFINITE_S = 9223372036
_INFINITE_NS = 854775807
"""RMW_DURATION_INFINITE as (sec, nsec), as rosbag2 dumps infinite QoS durations."""


class BagError(RuntimeError):
    """A bag cannot be written or recovered (bad path, unknown topic, closed writer...)."""


class TypeNameError(BagError, ValueError):
    """A message type name is not ``pkg/Type`` or ``pkg/msg/Type``."""


class DefinitionNotFoundError(BagError, FileNotFoundError):
    """No ``.msg`` file for a type (or one of its dependencies) in any share directory."""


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


def _share_dirs(share_dirs: str | os.PathLike | Iterable[str | os.PathLike] | None) -> list[Path]:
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
    """rosbag2's ``ros2msg`` concatenated message definition of ``type_name``.

    The root type's .msg text verbatim; then, depth first, for each dependency in sorted
    order (``std::set`` order of the ``pkg/Type`` strings) that has not appeared anywhere in
    the tree yet: ``"\\n" + "=" * 80 + "\\n" + "MSG: pkg/Type\\n"`` followed by that type's own
    text and, recursively, its own not-yet-seen dependencies. Dependencies are written
    without ``/msg/``, as they are spelled in the .msg files.

    :param type_name: ``pkg/msg/Type`` or ``pkg/Type``.
    :param share_dirs: directories holding ``<pkg>/msg/<Type>.msg`` (default:
        :func:`default_share_dirs`).
    :raises DefinitionNotFoundError: a .msg file of the tree is missing.
    :raises TypeNameError: a type name is malformed.
    :raises BagError: the dependency tree is deeper than :data:`MAX_RECURSION_DEPTH`.
    """
    dirs = _share_dirs(share_dirs)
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
    path = _find_definition_file(pkg, namespace, short, '.json', _share_dirs(share_dirs))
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


# --------------------------------------------------------------------------------------------
# QoS profiles as rosbag2 (Jazzy, metadata version 9) serializes them
# --------------------------------------------------------------------------------------------

def _duration(value_ns: int | None) -> dict[str, int]:
    if value_ns is None or value_ns < 0 or value_ns >= _INFINITE_S * 1_000_000_000 + _INFINITE_NS:
        return {'sec': _INFINITE_S, 'nsec': _INFINITE_NS}
    return {'sec': int(value_ns // 1_000_000_000), 'nsec': int(value_ns % 1_000_000_000)}


def qos_profile_dict(history: str = 'keep_last', depth: int = 10, reliability: str = 'reliable',
                     durability: str = 'volatile', deadline_ns: int | None = None,
                     lifespan_ns: int | None = None, liveliness: str = 'automatic',
                     liveliness_lease_duration_ns: int | None = None,
                     avoid_ros_namespace_conventions: bool = False) -> dict:
    """One offered QoS profile in rosbag2's v9 form (policy names as strings, durations as
    ``{sec, nsec}``). Durations in ns; None (or a negative value) means infinite."""
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': _duration(deadline_ns),
        'lifespan': _duration(lifespan_ns),
        'liveliness': liveliness,
        'liveliness_lease_duration': _duration(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def _yaml_scalar(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    return yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip().removesuffix('\n...').strip()


def qos_profiles_yaml(profiles: Sequence[dict]) -> str:
    """Dump QoS profile dicts as the YAML text rosbag2 stores in the channel metadata
    (yaml-cpp block style, keys in rmw order, no trailing newline); '' for no profile."""
    lines: list[str] = []
    for profile in profiles:
        first = True
        for key, value in profile.items():
            prefix = '- ' if first else '  '
            first = False
            if isinstance(value, dict):
                lines.append(f'{prefix}{key}:')
                for sub_key, sub_value in value.items():
                    lines.append(f'    {sub_key}: {_yaml_scalar(sub_value)}')
            else:
                lines.append(f'{prefix}{key}: {_yaml_scalar(value)}')
    return '\n'.join(lines)


def _parse_qos_yaml(qos_yaml: str) -> list:
    if not qos_yaml or not qos_yaml.strip():
        return []
    try:
        parsed = yaml.safe_load(qos_yaml)
    except yaml.YAMLError as exc:
        raise BagError(f'offered_qos_profiles is not valid YAML: {exc}') from None
    if parsed is None:
        return []
    if not isinstance(parsed, list):
        raise BagError('offered_qos_profiles must be a YAML sequence of profiles')
    return parsed


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------

class _WriteThrough:
    """File wrapper that hands every write straight to the OS (no user-space buffer).

    The MCAP writer builds each record (a whole chunk, an index...) in memory and writes it
    in one call, so writing through costs nothing and means a killed process leaves every
    completed chunk in the file. ``fsync`` additionally forces it to the disk on flush.
    """

    def __init__(self, path: Path, fsync: bool = False):
        self._file = open(path, 'xb', buffering=0)
        self._fsync = fsync

    def write(self, data: bytes | memoryview) -> int:
        view = memoryview(data)
        total = 0
        while total < len(view):
            total += self._file.write(view[total:])
        return total

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed


@dataclass
class TopicInfo:
    """What the writer knows about one topic (channel)."""

    name: str
    type: str
    qos_yaml: str
    serialization_format: str
    type_hash: str
    channel_id: int
    message_count: int = 0
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None


_COMPRESSION = {'none': CompressionType.NONE, '': CompressionType.NONE,
                'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}


def _library_string() -> str:
    try:
        mcap_version = version('mcap')
    except PackageNotFoundError:  # pragma: no cover - mcap is a dependency
        mcap_version = '?'
    return f'pmlsm_msgs_py.bag (rosbag2-compatible); mcap-python {mcap_version}'


@dataclass
class _Schema:
    schema_id: int
    text: str
    topics: list[str] = field(default_factory=list)


class BagWriter:
    """Write a rosbag2-style bag directory with one MCAP file.

    :param path_dir: bag directory to create (it must not exist, or be empty).
    :param chunk_size: bytes of messages per chunk before it is closed and written, bytes
        (default 256 KiB; at most this much is lost to a SIGKILL, besides ``flush_interval_s``).
    :param compression: 'none' (default), 'zstd' or 'lz4' chunk compression; the last two
        need the ``zstandard`` / ``lz4`` module and raise :class:`BagError` without it.
    :param flush_interval_s: close the chunk in progress once this many seconds have passed
        since the last one (checked on each write and in :meth:`flush_if_due`), s; None: never.
    :param share_dirs: where .msg files are looked for (default :func:`default_share_dirs`).
    :param fsync: also fsync the file whenever a chunk is written.
    :param ros_distro: written into metadata.yaml.
    """

    def __init__(self, path_dir: str | os.PathLike, *, chunk_size: int = 256 * 1024,
                 compression: str = 'none', flush_interval_s: float | None = 1.0,
                 share_dirs: str | os.PathLike | Iterable[str | os.PathLike] | None = None,
                 fsync: bool = False, ros_distro: str = 'jazzy'):
        self.path = Path(path_dir)
        if compression not in _COMPRESSION:
            raise BagError(f'compression must be none, zstd or lz4, not {compression!r}')
        if chunk_size <= 0:
            raise BagError('chunk_size must be positive')
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'bag directory {self.path} exists and is not empty')
        self.path.mkdir(parents=True, exist_ok=True)
        self.file_name = f'{self.path.resolve().name}_0.mcap'
        self.file_path = self.path / self.file_name
        self.compression = '' if compression == 'none' else compression
        self._share_dirs = _share_dirs(share_dirs)
        self._ros_distro = ros_distro
        self._flush_interval_ns = None if flush_interval_s is None else int(flush_interval_s * 1e9)
        self._stream = _WriteThrough(self.file_path, fsync=fsync)
        try:
            self._writer = Writer(self._stream, chunk_size=chunk_size,
                                  compression=_COMPRESSION[compression], enable_crcs=True)
        except Exception as exc:  # UnsupportedCompressionError
            self._stream.close()
            self.file_path.unlink(missing_ok=True)
            raise BagError(f'cannot write {compression} chunks: {exc}') from exc
        self._writer.start(profile='ros2', library=_library_string())
        self._schemas: dict[str, _Schema] = {}
        self._topics: dict[str, TopicInfo] = {}
        self._pending = 0
        self._last_flush_ns = time.monotonic_ns()
        self._closed = False

    # -- topics ---------------------------------------------------------------------------------

    def add_topic(self, name: str, type: str, qos_yaml: str = '', *,  # noqa: A002 - rosbag2 name
                  serialization_format: str = 'cdr', type_hash: str | None = None,
                  definition: str | None = None) -> int:
        """Register a topic (MCAP channel); return its channel id.

        :param name: topic name, e.g. ``/pmlsm/drive/state``.
        :param type: ``pkg/msg/Type`` (``pkg/Type`` is accepted and normalized).
        :param qos_yaml: the offered QoS profiles as YAML text (see :func:`qos_profiles_yaml`),
            stored verbatim in the channel metadata and, parsed, in metadata.yaml.
        :param type_hash: RIHS01 hash; None looks it up in the type's .json (or '').
        :param definition: the ``ros2msg`` schema text to store; None builds it with
            :func:`schema_text` from the share directories.
        Registering the same topic again with the same type returns the same id.
        :raises BagError: the topic exists with another type, or the writer is closed.
        :raises DefinitionNotFoundError: the type's .msg tree is not installed.
        """
        self._check_open()
        full_type = schema_name(type)
        if name in self._topics:
            info = self._topics[name]
            if info.type != full_type:
                raise BagError(f'topic {name} already recorded as {info.type}, not {full_type}')
            return info.channel_id
        _parse_qos_yaml(qos_yaml)  # refuse what readers would not parse
        schema = self._schemas.get(full_type)
        if schema is None:
            text = definition if definition is not None else schema_text(full_type, self._share_dirs)
            schema_id = self._writer.register_schema(full_type, 'ros2msg', text.encode('utf-8'))
            schema = self._schemas[full_type] = _Schema(schema_id, text)
        if type_hash is None:
            type_hash = type_description_hash(full_type, self._share_dirs)
        channel_id = self._writer.register_channel(
            topic=name, message_encoding=serialization_format, schema_id=schema.schema_id,
            metadata={'offered_qos_profiles': qos_yaml, 'topic_type_hash': type_hash})
        schema.topics.append(name)
        self._topics[name] = TopicInfo(name, full_type, qos_yaml, serialization_format,
                                       type_hash, channel_id)
        return channel_id

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Registered topics by name (live objects; do not modify)."""
        return self._topics

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        return {name: info.message_count for name, info in self._topics.items()}

    @property
    def message_count(self) -> int:
        """Messages written so far on all topics."""
        return sum(info.message_count for info in self._topics.values())

    @property
    def closed(self) -> bool:
        return self._closed

    # -- messages -------------------------------------------------------------------------------

    def write(self, topic: str, cdr_bytes: bytes | bytearray | memoryview, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized (CDR) message.

        :param topic: a topic registered with :meth:`add_topic`.
        :param log_time_ns: receive time, ns (the bag's timeline; rosbag2's ``recv_timestamp``).
        :param publish_time_ns: the publisher's source timestamp, ns (default: log time).
        :raises BagError: unknown topic or closed writer.
        """
        self._check_open()
        info = self._topics.get(topic)
        if info is None:
            raise BagError(f'topic {topic} was not added to the bag')
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        data = bytes(cdr_bytes)
        self._writer.add_message(info.channel_id, log_time=log_time_ns, data=data,
                                 publish_time=publish_time_ns, sequence=sequence & 0xFFFFFFFF)
        info.message_count += 1
        if info.first_log_time_ns is None or log_time_ns < info.first_log_time_ns:
            info.first_log_time_ns = log_time_ns
        if info.last_log_time_ns is None or log_time_ns > info.last_log_time_ns:
            info.last_log_time_ns = log_time_ns
        self._pending += 1
        self.flush_if_due()

    def flush(self) -> None:
        """Close the chunk in progress (if it holds messages) and hand it to the OS."""
        self._check_open()
        if self._pending:
            self._writer.flush()
            self._pending = 0
        self._last_flush_ns = time.monotonic_ns()

    def flush_if_due(self) -> bool:
        """:meth:`flush` if ``flush_interval_s`` has passed since the last flush; True if it did."""
        if self._closed or not self._pending or self._flush_interval_ns is None:
            return False
        if time.monotonic_ns() - self._last_flush_ns < self._flush_interval_ns:
            return False
        self.flush()
        return True

    # -- closing --------------------------------------------------------------------------------

    def bagfile_information(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping as it stands (what close() writes)."""
        firsts = [t.first_log_time_ns for t in self._topics.values() if t.first_log_time_ns is not None]
        lasts = [t.last_log_time_ns for t in self._topics.values() if t.last_log_time_ns is not None]
        start = min(firsts) if firsts else 0
        duration = (max(lasts) - start) if lasts else 0
        total = self.message_count
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': total,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.type,
                        'serialization_format': t.serialization_format,
                        'offered_qos_profiles': _parse_qos_yaml(t.qos_yaml),
                        'type_description_hash': t.type_hash,
                    },
                    'message_count': t.message_count,
                }
                for t in self._topics.values()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [{
                'path': self.file_name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': total,
            }],
            'custom_data': {},
            'ros_distro': self._ros_distro,
        }

    def close(self) -> dict[str, int]:
        """Finish the MCAP file (last chunk, summary, indexes, footer) and write metadata.yaml.

        Safe to call twice. Returns the per-topic message counts.
        """
        if self._closed:
            return self.counts
        self._closed = True
        info = self.bagfile_information()
        try:
            self._writer.add_metadata('rosbag2', {
                'serialized_metadata': yaml.safe_dump(info, sort_keys=False).strip()})
            self._writer.finish()
        finally:
            self._stream.flush()
            self._stream.close()
        text = yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False,
                              default_flow_style=False)
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(text, encoding='utf-8')
        os.replace(tmp, self.path / 'metadata.yaml')
        return self.counts

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.path} is closed')

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# Recovery of a bag whose writer was killed
# --------------------------------------------------------------------------------------------

MCAP_MAGIC = b'\x89MCAP0\r\n'


def check_mcap(path: str | os.PathLike) -> bool:
    """Say what is wrong with a file that should be an MCAP recording, or return whether it
    is complete (True: it ends with the footer and closing magic, False: truncated).

    :raises BagError: the file is missing, empty, or does not start with the MCAP magic.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, 'rb') as stream:
            head = stream.read(len(MCAP_MAGIC))
            stream.seek(max(size - len(MCAP_MAGIC), 0))
            tail = stream.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagError(f'{path}: cannot be read: {exc.strerror or exc}') from None
    if size == 0:
        raise BagError(f'{path}: empty file (0 bytes), not an MCAP recording')
    if head != MCAP_MAGIC[:len(head)] or len(head) < len(MCAP_MAGIC):
        raise BagError(f'{path}: not an MCAP file (it does not start with the MCAP magic bytes)')
    return size >= 2 * len(MCAP_MAGIC) and tail == MCAP_MAGIC


def recover(path_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None) -> dict[str, int]:
    """Rewrite a bag whose recorder died (no summary, no metadata.yaml) into a complete one.

    Reads the bag's .mcap front to back, keeping every record up to the last one that is
    complete and whose chunk CRC checks, and writes schemas, channels (with their metadata)
    and messages to a new bag at ``out_dir`` (default: ``<path_dir>_recovered``).
    Returns the recovered message counts per topic.

    :raises BagError: no .mcap file in ``path_dir``, a file that is not MCAP (empty, other
        bytes), or ``out_dir`` is not empty.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    src = Path(path_dir)
    files = sorted(src.glob('*.mcap')) if src.is_dir() else [src]
    if not files or not files[0].is_file():
        raise BagError(f'no .mcap file in {src}')
    for path in files:
        check_mcap(path)
    out = Path(out_dir) if out_dir is not None else src.with_name(src.name + '_recovered')
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    writer = BagWriter(out, flush_interval_s=None)
    try:
        for path in files:
            with open(path, 'rb') as stream:
                reader = StreamReader(stream, skip_magic=False, validate_crcs=True)
                try:
                    for record in reader.records:
                        if isinstance(record, Schema):
                            schemas[record.id] = record
                        elif isinstance(record, Channel):
                            channels[record.id] = record
                        elif isinstance(record, Message):
                            channel = channels.get(record.channel_id)
                            if channel is None:
                                continue
                            schema = schemas.get(channel.schema_id)
                            if channel.topic not in writer.topics:
                                if schema is None:
                                    continue
                                writer.add_topic(
                                    channel.topic, schema.name,
                                    channel.metadata.get('offered_qos_profiles', ''),
                                    serialization_format=channel.message_encoding,
                                    type_hash=channel.metadata.get('topic_type_hash', ''),
                                    definition=schema.data.decode('utf-8'))
                            writer.write(channel.topic, record.data, record.log_time,
                                         record.publish_time, record.sequence)
                except (McapError, EOFError, ValueError, struct.error):
                    pass  # the file ends inside a record: keep what came before
    finally:
        writer.close()
    if not writer.message_count:
        shutil.rmtree(out, ignore_errors=True)
        sizes = ', '.join(f'{p} ({p.stat().st_size} bytes)' for p in files)
        raise BagError(f'nothing to recover: no complete message in {sizes}')
    return writer.counts
