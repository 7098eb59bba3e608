"""A message's values taken at publish, and its CDR bytes written elsewhere.

The in-process recorder (:mod:`.tap`) must not serialise on the control thread: rclpy's
serialiser costs about 15 us a message there, seven messages a sample, in a sample that
already takes 0.7 ms of its 1 ms. What must happen at publish is only to *keep* the
message's values, because a publisher may fill the same message again for the next sample
(:func:`pmlsm_msgs_py.intra.reusable`). This module compiles, once per message class, two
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
rclpy as before. Padding bytes are zeros (rclpy leaves them uninitialised); the encoding
ends where the data ends, equals rclpy's in length and in every value, which ``tests/unit/test_cdr.py`` checks with
rclpy's deserialiser and with rosbags' independent one.
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

__all__ = ['UnsupportedType', 'encoder_of', 'snapshot_of']

ENCAPSULATION = b'\x00\x01\x00\x00'        # CDR, little endian, no options

# rosidl primitive type -> (struct code, size in bytes)
_PRIMITIVES = {'boolean': ('?', 1), 'uint8': ('B', 1), 'int8': ('b', 1), 'uint16': ('H', 2), 'int16': ('h', 2),
               'uint32': ('I', 4), 'int32': ('i', 4), 'uint64': ('Q', 8), 'int64': ('q', 8), 'float': ('f', 4),
               'double': ('d', 8)}
_OCTETS = ('octet', 'byte')                 # rclpy holds these as bytes of length 1

_SNAPSHOTS: dict[type, Callable[[Any], tuple]] = {}
_ENCODERS: dict[type, Callable[[tuple], bytes]] = {}


class UnsupportedType(TypeError):
    """A field type that the generated snapshot and encoder do not take."""


def _definition():
    from rosidl_parser import definition
    return definition


def _message_class(kind: Any) -> type:
    import importlib
    return getattr(importlib.import_module('.'.join(kind.namespaces)), kind.name)


def _slots(cls: type) -> list[tuple[str, Any]]:
    """(slot name, rosidl type) of every field of ``cls``, in declaration order."""
    return list(zip(cls.__slots__, cls.SLOT_TYPES))


def _primitive(kind: Any) -> str:
    d = _definition()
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
    d = _definition()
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
    d = _definition()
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
    d = _definition()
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
    d = _definition()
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
