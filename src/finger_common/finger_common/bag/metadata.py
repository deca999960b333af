"""The bag's metadata (``metadata.yaml`` and the ``rosbag2`` MCAP record), keys in rosbag2's order."""
from __future__ import annotations

import os
from typing import Any, Mapping

import yaml

METADATA_VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
MESSAGE_ENCODING = 'cdr'
METADATA_FILENAME = 'metadata.yaml'
#: rosbag2 writes std::chrono::nanoseconds::max() as the starting time of a bag without messages.
_NO_MESSAGE_START = 2**63 - 1


class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper, writing null as ``~`` like yaml-cpp (what rosbag2's files show), and
    a text with line breaks double-quoted, so that every value stays on one line."""

    def represent_str(self, data: str) -> yaml.ScalarNode:
        if '\n' in data or '\r' in data:
            return self.represent_scalar('tag:yaml.org,2002:str', data, style='"')
        return super().represent_str(data)


_Dumper.add_representer(str, _Dumper.represent_str)
_Dumper.add_representer(type(None), lambda dumper, _: dumper.represent_scalar('tag:yaml.org,2002:null', '~'))


def dump_yaml(node: Any) -> str:
    """Block-style YAML, keys in the order given, lines never folded, no final newline.

    rosbag2 reads it with yaml-cpp, which takes any YAML; only yaml-cpp's missing final newline
    is kept, so that ``serialized_metadata`` equals ``metadata.yaml`` indented under its key.
    """
    text = yaml.dump(node, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=float('inf'))
    return text[:-1] if text.endswith('\n') else text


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

