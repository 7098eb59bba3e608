"""A message's values taken at publish, and its CDR bytes written elsewhere.

The in-process recorder (:mod:`.tap`) must not serialise on the control thread: rclpy's
serialiser costs about 15 us a message there, seven messages a sample, in a sample that
already takes 0.7 ms of its 1 ms. What must happen at publish is only to *keep* the
message's values, because a publisher may fill the same message again for the next sample
(:func:`pmlsm_msgs_py.runtime.intra.reusable`). This module compiles, once per message class, two
functions from its rosidl definition (``SLOT_TYPES``):

* :func:`snapshot_of` gives ``snapshot(msg) -> tuple``: the message's values, read from its
  slots and nothing else (numbers and strings as they are, arrays of numbers as their raw
  bytes, nested messages flattened in place, sequences of messages as tuples of tuples);
  about 1-2 us, and the tuple pickles cheaply.
* :func:`encoder_of` gives ``encode(snapshot) -> bytes``: the CDR encoding (XCDR1, little
  endian, the 4-byte encapsulation header first) that a DDS writer puts on the wire, run in
  the bag writer's process on the other core.

The two are generated as Python source and compiled, so neither walks the type tree per
message. Types they cannot take (wide strings, ``long double``, bounded strings: none of the
graph's) raise :class:`UnsupportedType` when compiled; the recorder then serialises those with
rclpy as before; :func:`wire_bytes_of` then cuts rclpy's bytes to where the data ends (as the
outside recorder does with the bytes it takes off the wire). Padding bytes are zeros (rclpy
leaves them uninitialised); the encoding ends where the data ends, and equals rclpy's in
length and in every value, which ``tests/unit/test_cdr.py`` checks with rclpy's deserialiser
and with rosbags' independent one.
"""
from __future__ import annotations

import importlib
import struct
from collections.abc import Callable
from typing import Any

from rclpy.serialization import deserialize_message
from rosidl_parser import definition as d

from pmlsm_msgs_py.core.errors import PmlsmError

__all__ = ['UnsupportedType', 'cdr_end', 'encoder_of', 'plan_of', 'snapshot_of', 'wire_bytes', 'wire_bytes_of']

ENCAPSULATION = b'\x00\x01\x00\x00'        # CDR, little endian, no options

# rosidl primitive type -> (struct code, size in bytes)
_PRIMITIVES = {'boolean': ('?', 1), 'uint8': ('B', 1), 'int8': ('b', 1), 'uint16': ('H', 2), 'int16': ('h', 2),
               'uint32': ('I', 4), 'int32': ('i', 4), 'uint64': ('Q', 8), 'int64': ('q', 8), 'float': ('f', 4),
               'double': ('d', 8)}
_OCTETS = ('octet', 'byte')                 # rclpy holds these as bytes of length 1

_SNAPSHOTS: dict[type, Callable[[Any], tuple]] = {}
_ENCODERS: dict[type, Callable[[tuple], bytes]] = {}


class UnsupportedType(PmlsmError, TypeError):
    """A field type that the generated snapshot and encoder do not take."""


def _message_class(kind: Any) -> type:
    return getattr(importlib.import_module('.'.join(kind.namespaces)), kind.name)


def _slots(cls: type) -> list[tuple[str, Any]]:
    """(slot name, rosidl type) of every field of ``cls``, in declaration order."""
    return list(zip(cls.__slots__, cls.SLOT_TYPES))


def _primitive(kind: Any) -> str:
    if isinstance(kind, d.BasicType):
        if kind.typename in _PRIMITIVES or kind.typename in _OCTETS:
            return kind.typename
        raise UnsupportedType(f'CDR snapshot: primitive type {kind.typename!r} is not supported')
    return ''


def _compiled(source: str, name: str, cls: type, namespace: dict[str, Any]) -> Callable:
    """The function ``name`` defined by generated ``source`` for ``cls``; source that does
    not compile is a type this module does not take (:class:`UnsupportedType`)."""
    try:
        exec(compile(source, f'<{name} {cls.__module__}.{cls.__name__}>', 'exec'), namespace)  # noqa: S102
    except SyntaxError as exc:
        raise UnsupportedType(f'CDR {name}: {cls.__name__} is not supported ({exc})') from exc
    return namespace[name]


# -- snapshot: an expression per field ----------------------------------------------------------

def _snapshot_exprs(cls: type, obj: str, depth: int) -> list[str]:
    """Expressions of the flat snapshot of message ``obj`` (a Python expression) of ``cls``."""
    exprs: list[str] = []
    for slot, kind in _slots(cls):
        ref = f'{obj}.{slot}'
        if _primitive(kind) or isinstance(kind, d.UnboundedString):
            exprs.append(ref)
        elif isinstance(kind, d.NamespacedType):
            exprs.extend(_snapshot_exprs(_message_class(kind), ref, depth + 1))
        elif isinstance(kind, d.AbstractNestedType):
            exprs.append(_sequence_snapshot(kind, ref, depth))
        else:
            raise UnsupportedType(f'CDR snapshot: field {cls.__name__}.{slot[1:]} of type {kind!r} is not supported')
    return exprs


def _sequence_snapshot(kind: Any, ref: str, depth: int) -> str:
    element = kind.value_type
    name = _primitive(element)
    if name in _OCTETS:
        return f"b''.join({ref})"
    if name:
        return f'bytes({ref})' if name != 'boolean' else f'bytes(map(bool, {ref}))'
    if isinstance(element, d.UnboundedString):
        return f'tuple({ref})'
    if isinstance(element, d.NamespacedType):
        item = f'_x{depth}'
        inner = _snapshot_exprs(_message_class(element), item, depth + 1) or ['0']   # no fields: a placeholder
        return f'tuple(({", ".join(inner)},) for {item} in {ref})'
    raise UnsupportedType(f'CDR snapshot: sequence of {element!r} is not supported')


def snapshot_of(cls: type) -> Callable[[Any], tuple]:
    """``snapshot(msg) -> tuple`` for messages of ``cls`` (compiled once, cached).

    :raises UnsupportedType: a field type it does not take.
    """
    fn = _SNAPSHOTS.get(cls)
    if fn is None:
        exprs = _snapshot_exprs(cls, 'm', 0)
        source = f'def snapshot(m):\n    return ({", ".join(exprs)}{"," if exprs else ""})\n'
        fn = _SNAPSHOTS[cls] = _compiled(source, 'snapshot', cls, {})
    return fn


# -- encoder: statements per field --------------------------------------------------------------

class _Source:
    """The body of a generated encoder: ``b`` is the bytearray, alignment is counted from the
    end of the 4-byte encapsulation header."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.names = 0

    def emit(self, indent: int, line: str) -> None:
        self.lines.append('    ' * indent + line)

    def fresh(self, stem: str) -> str:
        self.names += 1
        return f'_{stem}{self.names}'

    def align(self, indent: int, size: int) -> None:
        if size > 1:
            self.emit(indent, f'b += _PAD[(4 - len(b)) % {size}]')


def _encode_fields(src: _Source, cls: type, values: str, index: list[int], indent: int) -> None:
    """Statements that encode ``cls``'s fields from the flat tuple ``values`` from position
    ``index[0]`` on (advanced past what they use)."""
    if not cls.SLOT_TYPES:                    # a message without fields is one placeholder byte
        src.emit(indent, "b += b'\\x00'")
        return
    for slot, kind in _slots(cls):
        if isinstance(kind, d.NamespacedType):
            _encode_fields(src, _message_class(kind), values, index, indent)
            continue
        value = f'{values}[{index[0]}]'
        index[0] += 1
        name = _primitive(kind)
        if name in _OCTETS:
            src.emit(indent, f'b += {value}')
        elif name:
            code, size = _PRIMITIVES[name]
            src.align(indent, size)
            src.emit(indent, f"b += _pack('<{code}', {value})")
        elif isinstance(kind, d.UnboundedString):
            _encode_string(src, value, indent)
        elif isinstance(kind, d.AbstractNestedType):
            _encode_sequence(src, kind, value, indent)
        else:
            raise UnsupportedType(f'CDR encoder: field {cls.__name__}.{slot[1:]} of type {kind!r} is not supported')


def _encode_string(src: _Source, value: str, indent: int) -> None:
    text = src.fresh('s')
    src.emit(indent, f"{text} = {value}.partition('\\x00')[0].encode('utf-8')")   # a C string ends at NUL
    src.align(indent, 4)
    src.emit(indent, f"b += _pack('<I', len({text}) + 1)")
    src.emit(indent, f"b += {text}")
    src.emit(indent, "b += b'\\x00'")


def _encode_sequence(src: _Source, kind: Any, value: str, indent: int) -> None:
    element = kind.value_type
    bounded = isinstance(kind, d.AbstractSequence)
    name = _primitive(element)
    if name:                                  # raw bytes of the elements
        size = 1 if name in _OCTETS else _PRIMITIVES[name][1]
        raw = src.fresh('r')
        src.emit(indent, f'{raw} = {value}')
        if bounded:
            src.align(indent, 4)
            src.emit(indent, f"b += _pack('<I', len({raw}) // {size})")
        if size > 1:                          # an empty sequence takes no alignment
            src.emit(indent, f'if {raw}:')
            src.align(indent + 1, size)
        src.emit(indent, f'b += {raw}')
        return
    items = src.fresh('q')
    src.emit(indent, f'{items} = {value}')
    if bounded:
        src.align(indent, 4)
        src.emit(indent, f"b += _pack('<I', len({items}))")
    item = src.fresh('i')
    src.emit(indent, f'for {item} in {items}:')
    if isinstance(element, d.UnboundedString):
        _encode_string(src, item, indent + 1)
    elif isinstance(element, d.NamespacedType):
        _encode_fields(src, _message_class(element), item, [0], indent + 1)
    else:
        raise UnsupportedType(f'CDR encoder: sequence of {element!r} is not supported')


def encoder_of(cls: type) -> Callable[[tuple], bytes]:
    """``encode(snapshot) -> bytes`` for messages of ``cls``: their CDR bytes, ending where
    the data ends, as rclpy's serialiser ends them (compiled once, cached).

    :raises UnsupportedType: a field type it does not take.
    """
    fn = _ENCODERS.get(cls)
    if fn is None:
        src = _Source()
        _encode_fields(src, cls, 'v', [0], 1)
        body = '\n'.join(src.lines)
        source = f'def encode(v):\n    b = bytearray(_HEADER)\n{body}\n    return bytes(b)\n'
        fn = _ENCODERS[cls] = _compiled(source, 'encode', cls, {'_pack': struct.pack, '_HEADER': ENCAPSULATION,
                                                               '_PAD': [bytes(n) for n in range(8)]})
    return fn


# -- where rclpy's bytes end on the wire (the outside recorder, and types without a snapshot) --
#
# rclpy's serialize_message can return a few bytes more than the data; rosbags refuses more
# than 3 trailing bytes. These find the end: from the message (:func:`cdr_end`) or, faster,
# from the bytes alone (:func:`wire_bytes_of`).

_PRIMITIVE_SIZE = {'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1, 'uint16': 2, 'int16': 2,
                   'wchar': 2, 'uint32': 4, 'int32': 4, 'float': 4, 'uint64': 8, 'int64': 8, 'double': 8,
                   'long double': 16}


def _align(pos: int, size: int) -> int:
    return pos + (-pos) % size


def _value_end(kind: Any, value: Any, pos: int) -> int:
    if isinstance(kind, d.BasicType):
        size = _PRIMITIVE_SIZE[kind.typename]
        return _align(pos, size) + size
    if isinstance(kind, (d.AbstractString, d.AbstractWString)):
        text = value.encode('utf-8') if isinstance(kind, d.AbstractString) else value.encode('utf-16-le')
        return _align(pos, 4) + 4 + len(text) + (1 if isinstance(kind, d.AbstractString) else 2)
    if isinstance(kind, d.NamespacedType):
        return cdr_end(value, pos)
    if isinstance(kind, d.AbstractNestedType):             # sequences (a uint32 count first) and arrays
        if isinstance(kind, d.AbstractSequence):
            pos = _align(pos, 4) + 4
        element = kind.value_type
        if isinstance(element, d.BasicType):
            n = len(value)
            size = _PRIMITIVE_SIZE[element.typename]
            return _align(pos, size) + n * size if n else pos
        for item in value:
            pos = _value_end(element, item, pos)
        return pos
    # builtin: a type kind the codec is not written for (an IDL construct no ROS message of the graph uses)
    raise TypeError(f'CDR size of {kind!r} not known')


def cdr_end(msg: Any, pos: int = 0) -> int:
    """Where the CDR encoding (XCDR1, little endian) of ``msg`` ends when it starts at ``pos``
    bytes after the 4-byte encapsulation header. A message without fields is one placeholder
    byte."""
    if not msg.SLOT_TYPES:
        return pos + 1
    for slot, kind in zip(msg.__slots__, msg.SLOT_TYPES):
        pos = _value_end(kind, getattr(msg, slot), pos)
    return pos


def wire_bytes(data: bytes, msg: Any) -> bytes:
    """``data`` (``rclpy.serialization.serialize_message(msg)``) cut to what a DDS writer puts
    on the wire.

    ``serialize_message`` can return a few bytes more than the data (it reports the size
    estimate, which aligns empty sequences of doubles: the identifier's estimates came out 644
    bytes against 636 on the wire, and rosbags refuses more than 3 trailing bytes); the end is
    computed from the message and the rest cut off (padded to 4 bytes, as on the wire)."""
    if not msg.SLOT_TYPES:                      # no fields: one placeholder byte, kept
        return data
    end = 4 + _align(cdr_end(msg), 4)
    return data[:end] if len(data) > end else data


# -- the wire end from the bytes alone (the bag writer's hot path) -----------------------------
#
# A plan per message type, compiled once from its rosidl definition: the writer then finds
# where the data ends by reading only the lengths of strings and sequences in the CDR bytes,
# instead of deserialising every message to walk it (:func:`cdr_end`), which cost about
# 60 us a message and made the writer process the bottleneck of a recorded lockstep run.

_PRIM, _STRING, _NESTED, _SEQ_PRIM, _SEQ_ITEMS, _ARRAY_PRIM, _ARRAY_ITEMS = range(7)
_PLANS: dict[type, tuple] = {}
_U32 = struct.Struct('<I')


def _element_plan(kind: Any) -> tuple:
    if isinstance(kind, d.BasicType):
        return (_PRIM, _PRIMITIVE_SIZE[kind.typename])
    if isinstance(kind, d.AbstractWString):
        # builtin: as above: no message of the graph has a wide string
        raise TypeError('wide strings: the bytes-only cut is not verified for them')
    if isinstance(kind, d.AbstractString):
        return (_STRING,)
    if isinstance(kind, d.NamespacedType):
        module = importlib.import_module('.'.join(kind.namespaces))
        return (_NESTED, plan_of(getattr(module, kind.name)))
    if isinstance(kind, d.AbstractNestedType):
        element = kind.value_type
        sequence = isinstance(kind, d.AbstractSequence)
        if isinstance(element, d.BasicType):
            size = _PRIMITIVE_SIZE[element.typename]
            return (_SEQ_PRIM, size) if sequence else (_ARRAY_PRIM, size, kind.size)
        inner = _element_plan(element)
        return (_SEQ_ITEMS, inner) if sequence else (_ARRAY_ITEMS, inner, kind.size)
    # builtin: as above
    raise TypeError(f'CDR layout of {kind!r} not known')


def plan_of(cls: type) -> tuple:
    """The CDR layout of message class ``cls`` as a tuple of steps (cached)."""
    plan = _PLANS.get(cls)
    if plan is None:
        plan = _PLANS[cls] = tuple(_element_plan(kind) for kind in cls.SLOT_TYPES)
    return plan


def _walk(plan: tuple, data: bytes, pos: int) -> int:
    if not plan:                                  # a message without fields: one placeholder byte
        return pos + 1
    for step in plan:
        pos = _walk_step(step, data, pos)
    return pos


def _walk_step(step: tuple, data: bytes, pos: int) -> int:
    kind = step[0]
    if kind == _PRIM:
        size = step[1]
        return pos + (-pos) % size + size
    if kind == _STRING:
        pos += (-pos) % 4
        return pos + 4 + _U32.unpack_from(data, 4 + pos)[0]
    if kind == _NESTED:
        return _walk(step[1], data, pos)
    if kind == _SEQ_PRIM:
        pos += (-pos) % 4
        n = _U32.unpack_from(data, 4 + pos)[0]
        pos += 4
        size = step[1]
        return pos + (-pos) % size + n * size if n else pos
    if kind == _ARRAY_PRIM:
        size, n = step[1], step[2]
        return pos + (-pos) % size + n * size if n else pos
    if kind == _SEQ_ITEMS:
        pos += (-pos) % 4
        n = _U32.unpack_from(data, 4 + pos)[0]
        pos += 4
    else:
        n = step[2]
    for _ in range(n):
        pos = _walk_step(step[1], data, pos)
    return pos


def wire_bytes_of(data: bytes, cls: type) -> bytes:
    """:func:`wire_bytes` from the CDR bytes alone (``data`` serialised from a message of
    ``cls``): the same cut, without the message. Types whose layout has no plan (wide
    strings) take the message walk.

    A message without fields (``std_msgs/Empty``) keeps its one placeholder byte: it is
    not cut."""
    try:
        plan = plan_of(cls)
    except TypeError:
        return wire_bytes(data, deserialize_message(data, cls))
    if not plan:
        return data
    end = 4 + _align(_walk(plan, data, 0), 4)
    return data[:end] if len(data) > end else data
