"""The ``reference.*`` parameters, declared the same way by every node that builds r(t).

The coordinator samples the reference for its setpoints; each axis node keeps its own copy
for when the coordinator is lost (it then follows the plain r uncoupled). Both declare the
same read-only parameters with the same ranges here, so they cannot drift apart.
"""
from __future__ import annotations

from rclpy.node import Node

from pmlsm_msgs_py.runtime import declare

from .reference import REFERENCE_KINDS, Reference, make_reference


def declare_reference(node: Node, purpose: str = '') -> Reference:
    """Declare ``reference.kind``, ``.amplitude_m``, ``.frequency_hz``, ``.move_time_s`` and
    ``.time_s`` on ``node`` (read-only, with their ranges) and build the reference they
    describe; ``purpose`` prefixes the kind's description (e.g. what the node uses it for)."""
    kind = declare(node, 'reference.kind', 'square', f'{purpose}one of {", ".join(REFERENCE_KINDS)}', read_only=True)
    values = {
        'amplitude_m': declare(node, 'reference.amplitude_m', 0.03, 'amplitude, m', read_only=True,
                               low=-10.0, high=10.0),
        'frequency_hz': declare(node, 'reference.frequency_hz', 0.2, 'square-wave frequency, Hz', read_only=True,
                                low=1e-3, high=100.0),
        'move_time_s': declare(node, 'reference.move_time_s', 0.2, 'p2p move time, s', read_only=True,
                               low=1e-3, high=1e3),
        'time_s': declare(node, 'reference.time_s', 0.0, 'step time, s', read_only=True, low=0.0, high=1e6)}
    return make_reference(kind, values)
