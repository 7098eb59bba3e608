"""The bag writer: a rosbag2 bag directory with one MCAP file and metadata.yaml."""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Iterable

import yaml
from mcap.writer import CompressionType, Writer

from pmlsm_msgs_py.recording.bag.errors import BagError
from pmlsm_msgs_py.recording.bag.qos import parse_qos_yaml
from pmlsm_msgs_py.recording.bag.schema import (METADATA_VERSION, schema_name, schema_text, share_dir_list,
                                                type_description_hash)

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
    return f'pmlsm_msgs_py.recording.bag (rosbag2-compatible); mcap-python {mcap_version}'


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
        self._share_dirs = share_dir_list(share_dirs)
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
        parse_qos_yaml(qos_yaml)  # refuse what readers would not parse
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
                        'offered_qos_profiles': parse_qos_yaml(t.qos_yaml),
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
