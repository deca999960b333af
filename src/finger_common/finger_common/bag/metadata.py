"""The bag's metadata (``metadata.yaml`` and the ``rosbag2`` MCAP record), keys in rosbag2's order."""
from __future__ import annotations

import json
import os
import re
from typing import Any, Mapping

import yaml

METADATA_VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
MESSAGE_ENCODING = 'cdr'
METADATA_FILENAME = 'metadata.yaml'
#: rosbag2 writes std::chrono::nanoseconds::max() as the starting time of a bag without messages.
_NO_MESSAGE_START = 2**63 - 1


_PLAIN = re.compile(r'[A-Za-z0-9_/.][A-Za-z0-9_/.+-]*')


def _yaml_scalar(value: Any) -> str:
    if value is None:
        return '~'
    if value is True:
        return 'true'
    if value is False:
        return 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    if _PLAIN.fullmatch(text):
        try:
            if yaml.safe_load(text) == text:
                return text
        except yaml.YAMLError:
            pass
    return json.dumps(text, ensure_ascii=False)  # a valid YAML double-quoted scalar


def _yaml_lines(node: Any, indent: int, out: list[str]) -> None:
    pad = ' ' * indent
    if isinstance(node, Mapping):
        for key, value in node.items():
            key_text = _yaml_scalar(key)
            if isinstance(value, Mapping) and value:
                out.append(f'{pad}{key_text}:')
                _yaml_lines(value, indent + 2, out)
            elif isinstance(value, (list, tuple)):
                out.append(f'{pad}{key_text}:')
                if value:
                    _yaml_lines(value, indent + 2, out)
                else:
                    out.append(f'{pad}  []')
            else:
                out.append(f'{pad}{key_text}: {_yaml_scalar(None if value == {} else value)}')
    elif isinstance(node, (list, tuple)):
        for item in node:
            if (isinstance(item, Mapping) or isinstance(item, (list, tuple))) and item:
                sub: list[str] = []
                _yaml_lines(item, indent + 2, sub)
                sub[0] = pad + '- ' + sub[0][indent + 2:]
                out.extend(sub)
            elif isinstance(item, (list, tuple)):
                out.append(f'{pad}- []')
            else:
                out.append(f'{pad}- {_yaml_scalar(None if item == {} else item)}')
    else:
        out.append(pad + _yaml_scalar(node))


def dump_yaml(node: Any) -> str:
    if isinstance(node, (list, tuple)) and not node:
        return '[]'
    if isinstance(node, Mapping) and not node:
        return '~'
    lines: list[str] = []
    _yaml_lines(node, 0, lines)
    return '\n'.join(lines)


def _bag_metadata(*, file_name: str, topics: list[dict[str, Any]], start: int | None,
                  end: int | None, custom_data: Mapping[str, str] | None,
                  ros_distro: str, files: list[dict[str, Any]] | None = None,
                  compression_format: str = '', compression_mode: str = '') -> dict[str, Any]:
    """The BagMetadata map (what ``serialized_metadata`` holds), keys in rosbag2's order."""
    count = sum(t['message_count'] for t in topics)
    starting = _NO_MESSAGE_START if start is None else start
    duration = 0 if start is None or end is None else end - start
    if files is None:
        files = [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': starting},
                  'duration': {'nanoseconds': duration}, 'message_count': count}]
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': starting},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t['name'],
                'type': t['type'],
                'serialization_format': t.get('serialization_format', MESSAGE_ENCODING),
                'offered_qos_profiles': t['offered_qos_profiles'],
                'type_description_hash': t['type_description_hash'],
            }, 'message_count': t['message_count']}
            for t in topics],
        'compression_format': compression_format,
        'compression_mode': compression_mode,
        'relative_file_paths': [f['path'] for f in files],
        'files': files,
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ros_distro,
    }


def _default_distro() -> str:
    return os.environ.get('ROS_DISTRO') or 'jazzy'

