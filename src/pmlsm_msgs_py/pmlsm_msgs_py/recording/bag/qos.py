"""Offered QoS profiles as rosbag2 dumps them (the channels' ``offered_qos_profiles``)."""
from __future__ import annotations

from typing import Sequence

import yaml

from pmlsm_msgs_py.recording.bag.errors import BagError
from pmlsm_msgs_py.recording.bag.schema import INFINITE_NS, INFINITE_S

# --------------------------------------------------------------------------------------------
# QoS profiles as rosbag2 (Jazzy, metadata version 9) serializes them
# --------------------------------------------------------------------------------------------

def _duration(value_ns: int | None) -> dict[str, int]:
    if value_ns is None or value_ns < 0 or value_ns >= INFINITE_S * 1_000_000_000 + INFINITE_NS:
        return {'sec': INFINITE_S, 'nsec': INFINITE_NS}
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


def parse_qos_yaml(qos_yaml: str) -> list:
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
