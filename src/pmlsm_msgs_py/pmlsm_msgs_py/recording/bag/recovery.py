"""Recovery of a bag whose writer was killed, and the check of what a file is."""
from __future__ import annotations

import io
import mmap
import os
import shutil
import stat
import struct
from collections.abc import Callable
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from pmlsm_msgs_py.recording.bag.errors import BagError
from pmlsm_msgs_py.recording.bag.writer import BagWriter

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
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):      # a FIFO would block the open, a device never end
            raise BagError(f'{path}: not a regular file, not an MCAP recording')
        size = info.st_size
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


#: MCAP's record opcodes (Header 0x01 ... DataEnd 0x0F) and the chunk's.
OPCODES = frozenset(range(0x01, 0x10))
CHUNK = 0x06


def _records_of(data: bytes | mmap.mmap, pos: int, end: int) -> list:
    """The records of the one top-level MCAP record at ``data[pos:end]`` (a chunk's, its
    contents), CRCs checked; raises McapError, ValueError, ... where it is damaged."""
    records: list = []
    try:
        for record in StreamReader(io.BytesIO(data[pos:end]), skip_magic=True, validate_crcs=True).records:
            records.append(record)
    except EndOfFile:
        pass                              # the end of the one record it was given: all of it read
    return records


def _framing(data: bytes | mmap.mmap, pos: int) -> int | None:
    """Where the record at ``pos`` ends, if its framing is sound (a known opcode, a length
    that stays inside the file), else None."""
    if pos + 9 > len(data) or data[pos] not in OPCODES:
        return None
    end = pos + 9 + struct.unpack_from('<Q', data, pos + 1)[0]
    return end if end <= len(data) else None


def _next_chunk(data: bytes | mmap.mmap, start: int) -> int | None:
    """The offset of the next chunk at or after ``start`` whose framing is sound, that is
    followed by a record or the closing magic, and whose CRC checks: where reading resumes
    after a record whose framing was damaged. None if there is none."""
    p = data.find(bytes([CHUNK]), start)
    while p != -1:
        end = _framing(data, p)
        if end is not None and (end == len(data) or data[end] in OPCODES or data[end:end + 8] == MCAP_MAGIC):
            try:
                _records_of(data, p, end)
                return p
            except (McapError, EOFError, ValueError, KeyError, struct.error):
                pass
        p = data.find(bytes([CHUNK]), p + 1)
    return None


def _scan(path: Path, data: mmap.mmap, keep: Callable[[object], None], damaged: list[dict] | None) -> None:
    """Every sound record of one mapped .mcap file to ``keep``, in order; what is left out
    is said in ``damaged`` (see :func:`recover`)."""
    pos = len(MCAP_MAGIC)
    while pos + 9 <= len(data):
        end = _framing(data, pos)
        if end is None:           # the file ends inside this record, or its framing is damaged
            resume = _next_chunk(data, pos + 1)
            if resume is None:
                break             # a recorder killed mid-write: keep what came before
            if damaged is not None:
                damaged.append({'file': str(path), 'offset': pos, 'length': resume - pos,
                                'opcode': data[pos], 'why': 'damaged record framing; resumed at the '
                                f'next sound chunk, byte {resume}'})
            pos = resume
            continue
        try:
            records = _records_of(data, pos, end)   # a damaged chunk costs its own messages only
        except (McapError, EOFError, ValueError, KeyError, struct.error) as exc:
            if damaged is not None:
                damaged.append({'file': str(path), 'offset': pos, 'length': end - pos,
                                'opcode': data[pos], 'why': f'{type(exc).__name__}: {exc}'})
            pos = end
            continue
        for record in records:
            keep(record)
        pos = end


def recover(path_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None,
            damaged: list[dict] | None = None) -> dict[str, int]:
    """Rewrite a bag whose recorder died (no summary, no metadata.yaml), or whose file took
    damage, into a complete one.

    Reads the bag's .mcap record by record: every record that is complete and whose chunk
    CRC checks is kept, a chunk that fails its CRC (or cannot be read) is left out and the
    reading goes on with the next record; a record whose framing is damaged (its opcode or
    length) is skipped up to the next sound chunk (:func:`_next_chunk`), and the file's end
    inside a record (a recorder killed mid-write) ends it. Schemas, channels (with their metadata) and messages go to a
    new bag at ``out_dir`` (default: ``<path_dir>_recovered``). Returns the recovered message
    counts per topic; ``damaged``, if given, receives one entry per record left out (file,
    byte offset, length, opcode, why).

    :raises BagError: no .mcap file in ``path_dir``, a file that is not MCAP (empty, other
        bytes), or ``out_dir`` is not empty.
    """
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

    def keep(record: object) -> None:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                return
            schema = schemas.get(channel.schema_id)
            if channel.topic not in writer.topics:
                if schema is None:
                    return
                writer.add_topic(channel.topic, schema.name, channel.metadata.get('offered_qos_profiles', ''),
                                 serialization_format=channel.message_encoding,
                                 type_hash=channel.metadata.get('topic_type_hash', ''),
                                 definition=schema.data.decode('utf-8'))
            writer.write(channel.topic, record.data, record.log_time, record.publish_time, record.sequence)

    try:
        for path in files:
            with open(path, 'rb') as stream, mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as data:
                _scan(path, data, keep, damaged)
    finally:
        writer.close()
    if not writer.message_count:
        shutil.rmtree(out, ignore_errors=True)
        sizes = ', '.join(f'{p} ({p.stat().st_size} bytes)' for p in files)
        raise BagError(f'nothing to recover: no complete message in {sizes}')
    return writer.counts
