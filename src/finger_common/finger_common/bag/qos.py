"""Offered QoS profiles as rosbag2 Jazzy writes them (metadata version 9: policies by name)."""
from __future__ import annotations

from typing import Any, Iterable, Mapping

import yaml

from .errors import BagError
from .metadata import dump_yaml

#: rmw's RMW_DURATION_INFINITE ({9223372036, 854775807}); what Fast DDS and Cyclone DDS report
#: for an unset deadline, lifespan or lease duration of a discovered publisher.
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}
_UNSPECIFIED_DURATION = {'sec': 0, 'nsec': 0}


# rmw enum order (numeric values, as metadata version <= 8 wrote them) -> names (version 9).
_HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
_RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
_DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
_LIVELINESS = ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
               'best_available')
_QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
             'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')


def _policy(kind: str, names: tuple[str, ...], value: Any) -> str:
    if isinstance(value, bool):
        raise BagError(f'QoS {kind}: {value!r} is not a policy')
    if isinstance(value, int):
        if 0 <= value < len(names):
            name = names[value]
            # rmw has no string for the deprecated manual_by_node: rosbag2 cannot write it.
            return 'unknown' if name == 'manual_by_node' else name
        return 'unknown'
    text = str(getattr(value, 'name', value)).strip().lower()
    if text in names and text != 'manual_by_node':
        return text
    allowed = ', '.join(n for n in names if n != 'manual_by_node')
    raise BagError(f'QoS {kind}: {value!r} is not one of {allowed}')


def _duration(kind: str, value: Any) -> dict[str, int]:
    """None or 'infinite' -> RMW_DURATION_INFINITE; 'unspecified' -> {0, 0};
    {'sec', 'nsec'} or (sec, nsec); an int (or an rclpy Duration) is nanoseconds."""
    if value is None or value == 'infinite':
        return dict(INFINITE_DURATION)
    if value == 'unspecified':
        return dict(_UNSPECIFIED_DURATION)
    if isinstance(value, Mapping):
        try:
            return {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
        except (KeyError, TypeError, ValueError):
            raise BagError(f'QoS {kind}: {value!r} is not {{sec, nsec}}') from None
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return {'sec': int(value[0]), 'nsec': int(value[1])}
    if hasattr(value, 'nanoseconds'):  # rclpy.duration.Duration
        value = int(value.nanoseconds)
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 0:
            return dict(INFINITE_DURATION)
        return {'sec': value // 1_000_000_000, 'nsec': value % 1_000_000_000}
    raise BagError(f'QoS {kind}: {value!r} is not a duration')


def qos_dict(history: str | int = 'keep_last', depth: int = 10,
             reliability: str | int = 'reliable', durability: str | int = 'volatile',
             deadline: Any = None, lifespan: Any = None, liveliness: str | int = 'automatic',
             liveliness_lease_duration: Any = None,
             avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One offered QoS profile as rosbag2 Jazzy writes it (metadata version 9).

    Policies are written by name (``keep_last``, ``reliable``, ``transient_local``,
    ``automatic``, ``unknown`` ...); rmw's numeric enum values (what version 8 wrote) are accepted
    and translated. Durations are ``{'sec', 'nsec'}``; ``None`` means infinite
    (``{sec: 9223372036, nsec: 854775807}``, what the DDS layers report for "not set"). The
    defaults are rclcpp's default publisher QoS (keep_last 10, reliable, volatile).
    """
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 0:
        raise BagError(f'QoS depth: {depth!r} is not a non-negative integer')
    return {
        'history': _policy('history', _HISTORY, history),
        'depth': depth,
        'reliability': _policy('reliability', _RELIABILITY, reliability),
        'durability': _policy('durability', _DURABILITY, durability),
        'deadline': _duration('deadline', deadline),
        'lifespan': _duration('lifespan', lifespan),
        'liveliness': _policy('liveliness', _LIVELINESS, liveliness),
        'liveliness_lease_duration': _duration('liveliness_lease_duration',
                                               liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def _normalize_profiles(profiles: Iterable[Mapping[str, Any]] | None) -> list[dict[str, Any]]:
    out = []
    for profile in profiles or []:
        if not isinstance(profile, Mapping):
            raise BagError(f'QoS profile {profile!r} is not a mapping')
        unknown = set(profile) - set(_QOS_KEYS)
        if unknown:
            raise BagError(f'QoS profile: unknown keys {sorted(unknown)}')
        out.append(qos_dict(**dict(profile)))
    return out


def qos_profiles_yaml(profiles: list[dict]) -> str:
    """The ``offered_qos_profiles`` channel metadata text, as rosbag2 Jazzy writes it.

    A YAML block sequence of the nine policies in rosbag2's order, without a trailing newline
    (yaml-cpp's ``YAML::Dump``); ``[]`` for no profiles.
    """
    return dump_yaml(_normalize_profiles(profiles))


def _parse_qos_text(text: str) -> list[dict[str, Any]]:
    """Channel metadata back to profiles; [] for text that is not a list of profiles."""
    try:
        items = yaml.safe_load(text) if text else []
        return _normalize_profiles(items or [])
    except (yaml.YAMLError, BagError, TypeError):
        return []

