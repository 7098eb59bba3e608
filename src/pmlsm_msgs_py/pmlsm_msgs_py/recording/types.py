"""The message types and QoS a recording names: a message class from its type name, a QoS
profile in rosbag2's form, and the subscription QoS that connects to every publisher of a
topic (rosbag2's rule). Shared by the recorder (:mod:`.recorder`), the tap (:mod:`.tap`),
``pmlsm topic`` and the viewer."""
from __future__ import annotations

import importlib
from typing import Sequence

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pmlsm_msgs_py.core.errors import PmlsmError
from pmlsm_msgs_py.recording.bag import qos_profile_dict

__all__ = ['RecorderError', 'adapt_qos_to_publishers', 'message_class', 'qos_to_dict']


class RecorderError(PmlsmError, RuntimeError):
    """The recorder cannot start (bad arguments, bag directory not usable...)."""


def message_class(type_name: str) -> type:
    """The Python message class of ``pkg/msg/Type`` (e.g. ``sensor_msgs/msg/JointState``).

    :raises RecorderError: the type's Python package is not installed or has no such type.
    """
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise RecorderError(f'message type name not understood: {type_name!r}')
    pkg, namespace, name = parts
    # msg, and the srv / action namespaces of the types ROS gives hidden topics (service
    # events, action feedback and status)
    if namespace not in ('msg', 'srv', 'action') or not all(p.isidentifier() for p in parts) or \
            not name[:1].isupper():
        raise RecorderError(f'message type name not understood: {type_name!r} (expected pkg/msg/Type, e.g. '
                            'sensor_msgs/msg/JointState)')
    try:
        module = importlib.import_module(f'{pkg}.{namespace}')
        cls = getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise RecorderError(f'message type {type_name} is not installed: {exc}') from None
    if not (isinstance(cls, type) and hasattr(cls, 'get_fields_and_field_types') and hasattr(cls, '_TYPE_SUPPORT')):
        raise RecorderError(f'{type_name} is not a ROS message type')
    return cls


def _duration_ns(duration: object) -> int | None:
    ns = getattr(duration, 'nanoseconds', None)
    if ns is None:
        return None
    ns = int(ns)
    # rmw reports "infinite" as 0 (unspecified) or as a huge value; both mean no limit.
    if ns <= 0 or ns >= 9223372036854775807:
        return None
    return ns


def qos_to_dict(qos: QoSProfile) -> dict:
    """An rclpy QoS profile in rosbag2's v9 form (see :func:`pmlsm_msgs_py.recording.bag.qos_profile_dict`)."""
    def name(policy: object, default: str) -> str:
        n = getattr(policy, 'name', None)
        return n.lower() if n else default

    return qos_profile_dict(
        history=name(qos.history, 'unknown'), depth=int(qos.depth),
        reliability=name(qos.reliability, 'unknown'),
        durability=name(qos.durability, 'unknown'),
        deadline_ns=_duration_ns(qos.deadline), lifespan_ns=_duration_ns(qos.lifespan),
        liveliness=name(qos.liveliness, 'unknown'),
        liveliness_lease_duration_ns=_duration_ns(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))


def adapt_qos_to_publishers(endpoints: Sequence[object], depth: int = 1000, keep_all: bool = False) -> QoSProfile:
    """A subscription QoS that connects to every publisher in ``endpoints`` (rosbag2's rule).

    Reliable if all publishers are reliable, else best effort; transient local if all are
    transient local, else volatile. With ``keep_all`` (the recorder) a reliable
    subscription keeps *all* samples until they are taken (with :data:`PROFILE`'s unlimited
    reader resources): DDS acknowledges a sample when it arrives, not when the application
    takes it, so a keep-last reader whose Python thread falls behind drops the oldest though
    the writer saw them acknowledged. Otherwise (``topic echo``, ``hz``: the newest matter)
    and on best-effort topics it keeps the last ``depth``.
    """
    profiles = [e.qos_profile for e in endpoints]
    reliable = bool(profiles) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = bool(profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable and keep_all else HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
