"""rosbag2-compatible bags without rosbag2: an MCAP writer and a repair tool (no rclpy here).

A bag is a directory holding ``metadata.yaml`` and ``<name>_0.mcap``, laid out as rosbag2 Jazzy
(``rosbag2_storage_mcap``) writes them, so that ``ros2 bag info/play``, the ``rosbags`` package,
Foxglove and the ``mcap`` tools read it:

* MCAP profile ``ros2``; one schema per message type, named by the type
  (``sensor_msgs/msg/FluidPressure``), encoding ``ros2msg``, whose data is the full concatenated
  ``.msg`` text (see :func:`message_definition`); one channel per topic, message encoding ``cdr``,
  channel metadata ``offered_qos_profiles`` (YAML text) and ``topic_type_hash`` (``RIHS01_...``).
* messages carry the serialized CDR bytes untouched; ``log_time`` is the receive time and
  ``publish_time`` the send time.
* on close an MCAP metadata record named ``rosbag2`` holds ``serialized_metadata`` (the same YAML
  as ``metadata.yaml`` without its ``rosbag2_bagfile_information`` wrapper), then the summary.
* ``metadata.yaml`` version 9 (QoS policies as names, ``offered_qos_profiles`` as a YAML list).

Chunk compression (``compression='zstd'|'lz4'``) is the storage plugin's compression, as with
``ros2 bag record --storage-preset-profile zstd_fast``: rosbag2 then writes ``compression_format``
and ``compression_mode`` as empty strings (those two name rosbag2's own file/message compression,
which wraps the whole file and is not used here).

:func:`repair` turns the MCAP file of a recorder that was killed (no summary, no footer, maybe a
cut last chunk, no ``metadata.yaml``) back into a valid bag.
"""
from __future__ import annotations

import errno as _errno
import io
import json
import os
import re
import sys
import threading
import warnings
from importlib.metadata import PackageNotFoundError, version as _pkg_version
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml
from mcap.data_stream import ReadDataStream
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

__all__ = [
    'BagError',
    'BagWriter',
    'INFINITE_DURATION',
    'message_definition',
    'normalize_type',
    'qos_dict',
    'qos_profiles_yaml',
    'repair',
    'type_hash',
]

METADATA_VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
MCAP_PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
METADATA_FILENAME = 'metadata.yaml'
MCAP_MAGIC = b'\x89MCAP0\r\n'
SEPARATOR = '=' * 80

try:
    _MCAP_VERSION = _pkg_version('mcap')
except PackageNotFoundError:  # pragma: no cover
    _MCAP_VERSION = '?'
LIBRARY = f'finger_common.bag (mcap-python {_MCAP_VERSION})'

#: rmw's RMW_DURATION_INFINITE ({9223372036, 854775807}); what Fast DDS and Cyclone DDS report
#: for an unset deadline, lifespan or lease duration of a discovered publisher.
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}
_UNSPECIFIED_DURATION = {'sec': 0, 'nsec': 0}
#: rosbag2 writes std::chrono::nanoseconds::max() as the starting time of a bag without messages.
_NO_MESSAGE_START = 2**63 - 1


class BagError(ValueError):
    """A bag cannot be written, read or repaired; the message says which and why."""


# --------------------------------------------------------------------------------------------
# message definitions and type hashes
# --------------------------------------------------------------------------------------------

# "pkg/Name", "pkg/msg/Name" (the names rosbag2 understands).
_TYPENAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')
# A field type at the start of a line of a .msg file: "std_msgs/Header" in "std_msgs/Header[] h".
# Same semantics as rosbag2's scanner (``^`` is the start of the text only; ``\s`` ASCII), so that
# the dependencies found, and thus the text, are the same.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)
# rosbag2's list, plus wstring: rosbag2 would look for a type "<pkg>/wstring", fail, and fall back
# to an IDL definition; no message of this project uses wstring.
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
_MAX_DEPTH = 50


def _share_dirs(share_dirs: Iterable[os.PathLike | str] | None) -> list[Path]:
    if share_dirs is not None:
        return [Path(d) for d in share_dirs]
    dirs = [Path(sys.prefix) / 'share']
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share')
    unique: list[Path] = []
    for d in dirs:
        if d not in unique:
            unique.append(d)
    return unique


def _split_type(type_name: str) -> tuple[str, str]:
    match = _TYPENAME.match(type_name)
    if not match:
        raise BagError(
            f'message type {type_name!r} not understood: expected "package/msg/Name"')
    return match.group(1), match.group(2)


def normalize_type(type_name: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` -> ``pkg/msg/Name``."""
    package, name = _split_type(type_name)
    return f'{package}/msg/{name}'


def _find_interface_file(type_name: str, suffix: str, dirs: list[Path]) -> Path:
    package, name = _split_type(type_name)
    for share in dirs:
        candidate = share / package / 'msg' / f'{name}{suffix}'
        if candidate.is_file():
            return candidate
    searched = ', '.join(str(d) for d in dirs) or '(none)'
    raise BagError(
        f'message type {type_name!r}: no {package}/msg/{name}{suffix} in the share '
        f'directories searched: {searched}')


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)  # rosbag2 keeps them in a std::set: byte order


def message_definition(type_name: str,
                       share_dirs: list[Path] | None = None) -> str:
    """The ``ros2msg`` schema text rosbag2 stores for ``type_name``.

    The root ``.msg`` text verbatim; then, depth first and in sorted order at each level, every
    non-primitive field type once, each as ``\\n`` + 80 ``=`` + ``\\nMSG: <type as written in the
    .msg>\\n`` + that type's ``.msg`` text verbatim. A field type without a package is taken from
    the package of the message that uses it (``MSG: visualization_msgs/UVCoordinate``).
    """
    dirs = _share_dirs(share_dirs)
    seen: set[str] = set()

    def text_of(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'message type {type_name!r}: definitions nest too deeply')
        path = _find_interface_file(name, '.msg', dirs)
        try:
            text = path.read_bytes().decode('utf-8')
        except (OSError, UnicodeDecodeError) as exc:
            raise BagError(f'message type {name!r}: cannot read {path}: {exc}') from None
        package, _ = _split_type(name)
        parts = [text]
        for dep in _msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            try:
                dep_text = text_of(dep, depth - 1)
            except BagError as exc:
                if name == type_name:
                    raise BagError(f'{exc} (needed by {type_name})') from None
                raise
            parts.append(f'\n{SEPARATOR}\nMSG: {dep}\n{dep_text}')
        return ''.join(parts)

    _split_type(type_name)
    return text_of(type_name, _MAX_DEPTH)


def type_hash(type_name: str, share_dirs: list[Path] | None = None) -> str:
    """The ``RIHS01_...`` type description hash of ``type_name`` (from the package's ``.json``)."""
    dirs = _share_dirs(share_dirs)
    path = _find_interface_file(type_name, '.json', dirs)
    full = normalize_type(type_name)
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError) as exc:
        raise BagError(f'message type {full!r}: cannot read {path}: {exc}') from None
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == full:
            return str(entry['hash_string'])
    raise BagError(f'message type {full!r}: no type_hashes entry for it in {path}')


_type_hash = type_hash


# --------------------------------------------------------------------------------------------
# QoS profiles
# --------------------------------------------------------------------------------------------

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
    return _emit_yaml(_normalize_profiles(profiles))


# --------------------------------------------------------------------------------------------
# YAML in yaml-cpp's block style (what rosbag2's files look like)
# --------------------------------------------------------------------------------------------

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


def _emit_yaml(node: Any) -> str:
    if isinstance(node, (list, tuple)) and not node:
        return '[]'
    if isinstance(node, Mapping) and not node:
        return '~'
    lines: list[str] = []
    _yaml_lines(node, 0, lines)
    return '\n'.join(lines)


# --------------------------------------------------------------------------------------------
# bag metadata
# --------------------------------------------------------------------------------------------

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


def _os_write(fd: int, data: memoryview) -> int:
    """The one place that writes to disk (tests replace it to simulate a full disk)."""
    return os.write(fd, data)


def _write_all(fd: int, data: bytes | bytearray | memoryview) -> int:
    view = memoryview(data).cast('B')
    written = 0
    while written < len(view):
        n = _os_write(fd, view[written:])
        if n <= 0:
            raise OSError(_errno.EIO, 'write returned 0')
        written += n
    return written


def _os_reason(exc: OSError) -> str:
    if exc.errno is not None:
        return f'{os.strerror(exc.errno)} (errno {_errno.errorcode.get(exc.errno, exc.errno)})'
    return str(exc)


def _write_file_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f'.{path.name}.tmp')
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        try:
            _write_all(fd, text.encode('utf-8'))
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class _Sink:
    """The output stream mcap's Writer writes to: unbuffered, every byte goes through
    :func:`_os_write`, so a failure is seen at once and the file holds exactly what was
    accepted."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.position = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        n = len(memoryview(data).cast('B'))
        if n:
            try:
                _write_all(self.fd, data)
            finally:
                self.position = os.lseek(self.fd, 0, os.SEEK_CUR)
        return n

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        pass


_COMPRESSION = {None: CompressionType.NONE, '': CompressionType.NONE,
                'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                'lz4': CompressionType.LZ4}


def _compression_type(compression: str | None) -> CompressionType:
    key = compression.lower() if isinstance(compression, str) else compression
    if key not in _COMPRESSION:
        raise BagError(f"compression {compression!r}: expected 'zstd', 'lz4' or None")
    return _COMPRESSION[key]


# --------------------------------------------------------------------------------------------
# writer
# --------------------------------------------------------------------------------------------

class BagWriter:
    """Writes a rosbag2 (MCAP storage) bag directory.

    ``BagWriter(path)`` creates the directory (or takes an empty one) and ``<name>_0.mcap`` in
    it. :meth:`add_topic` before the first :meth:`write` on a topic; :meth:`close` (or leaving
    the ``with`` block) writes the summary and ``metadata.yaml``. Every failure to write is a
    :class:`BagError` naming the bag and the OS reason; after a failure during recording the
    writer refuses more work, no ``metadata.yaml`` is written (so no reader takes the bag for
    complete), and :func:`repair` recovers what reached the disk.
    """

    def __init__(self, path: os.PathLike | str, *, compression: str | None = None,
                 chunk_size: int = 1024 * 1024, custom_data: Mapping[str, str] | None = None,
                 metadata: Mapping[str, Mapping[str, str]] | None = None,
                 share_dirs: list[Path] | None = None) -> None:
        self.path = Path(path)
        self._compression = _compression_type(compression)
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise BagError(f'chunk_size {chunk_size!r}: expected a positive number of bytes')
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._share_dirs = share_dirs
        name = self.path.name or self.path.resolve().name
        self.file_name = f'{name}_0.mcap'
        self.mcap_path = self.path / self.file_name
        self._topics: dict[str, dict[str, Any]] = {}
        self._schemas: dict[str, int] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._closed = False
        self._failed: str | None = None
        self._fd: int | None = None
        self._lock = threading.RLock()  # callbacks of a multi-threaded executor may interleave

        created_dir = self._make_folder()
        try:
            self._fd = os.open(self.mcap_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except OSError as exc:
            self._remove_partial(created_dir)
            raise BagError(
                f'cannot create bag file {self.mcap_path}: {_os_reason(exc)}') from None
        self._sink = _Sink(self._fd)
        self._writer = Writer(self._sink, chunk_size=chunk_size, compression=self._compression)
        try:
            self._writer.start(profile=MCAP_PROFILE, library=LIBRARY)
            for record_name, data in (metadata or {}).items():
                self._writer.add_metadata(str(record_name),
                                          {str(k): str(v) for k, v in data.items()})
        except BaseException as exc:
            os.close(self._fd)
            self._fd = None
            self._remove_partial(created_dir)
            if isinstance(exc, OSError):
                raise BagError(f'cannot write bag {self.path}: {_os_reason(exc)}; '
                               'nothing was kept') from None
            raise

    # -- folder handling ---------------------------------------------------------------------
    def _make_folder(self) -> bool:
        path = self.path
        try:
            if path.exists() or path.is_symlink():
                if not path.is_dir():
                    raise BagError(f'cannot create bag folder {path}: it exists and is not a '
                                   'folder')
                if any(path.iterdir()):
                    raise BagError(f'cannot create bag folder {path}: it exists and is not '
                                   'empty')
                return False
            path.mkdir(parents=True)
            return True
        except OSError as exc:
            raise BagError(f'cannot create bag folder {path}: {_os_reason(exc)}') from None

    def _remove_partial(self, created_dir: bool) -> None:
        try:
            self.mcap_path.unlink()
        except OSError:
            pass
        if created_dir:
            try:
                self.path.rmdir()
            except OSError:
                pass

    def _fail(self, exc: OSError, doing: str) -> BagError:
        reason = _os_reason(exc)
        count = sum(t['message_count'] for t in self._topics.values())
        self._failed = (
            f'cannot write bag {self.path} ({doing}): {reason}; the bag is incomplete '
            f'({count} messages accepted, no metadata.yaml): free space or fix the folder, then '
            f'run finger_common.bag.repair({str(self.path)!r})')
        if self._fd is not None:
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._fd = None
        return BagError(self._failed)

    def _check_open(self) -> None:
        if self._failed:
            raise BagError(self._failed)
        if self._closed:
            raise BagError(f'bag {self.path} is closed')

    # -- API -----------------------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, *, qos_profiles: list[dict] | None = None,
                  definition: str | None = None, type_hash: str | None = None) -> None:
        """Register a topic: its schema (once per type) and its channel."""
        with self._lock:
            return self._add_topic_locked(name, type_name, qos_profiles, definition, type_hash)

    def _add_topic_locked(self, name: str, type_name: str, qos_profiles: list[dict] | None,
                          definition: str | None, type_hash: str | None) -> None:
        self._check_open()
        full_type = normalize_type(type_name)
        if name in self._topics:
            if self._topics[name]['type'] != full_type:
                raise BagError(f'topic {name!r} already added with type '
                               f'{self._topics[name]["type"]}, not {full_type}')
            return
        profiles = _normalize_profiles(qos_profiles)
        if definition is None:
            definition = message_definition(full_type, self._share_dirs)
        if type_hash is None:
            try:
                type_hash = _type_hash(full_type, self._share_dirs)
            except BagError:
                type_hash = ''  # what rosbag2 records when the hash is unknown
        try:
            schema_id = self._schemas.get(full_type)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=full_type, encoding=SCHEMA_ENCODING, data=definition.encode('utf-8'))
                self._schemas[full_type] = schema_id
            channel_id = self._writer.register_channel(
                topic=name, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
                metadata={'offered_qos_profiles': _emit_yaml(profiles),
                          'topic_type_hash': type_hash})
        except OSError as exc:
            raise self._fail(exc, f'adding topic {name}') from None
        self._topics[name] = {'name': name, 'type': full_type, 'channel_id': channel_id,
                              'offered_qos_profiles': profiles,
                              'type_description_hash': type_hash, 'message_count': 0,
                              'sequence': 0}

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Write one serialized (CDR) message, untouched; ``log_time_ns`` is the receive time."""
        with self._lock:
            return self._write_locked(topic, data, log_time_ns, publish_time_ns)

    def _write_locked(self, topic: str, data: bytes, log_time_ns: int,
                      publish_time_ns: int | None) -> None:
        self._check_open()
        info = self._topics.get(topic)
        if info is None:
            raise BagError(f'bag {self.path}: topic {topic!r} was not added')
        log_time = int(log_time_ns)
        publish_time = log_time if publish_time_ns is None else int(publish_time_ns)
        if log_time < 0 or publish_time < 0:
            raise BagError(f'bag {self.path}: negative timestamp on {topic}')
        try:
            self._writer.add_message(channel_id=info['channel_id'], log_time=log_time,
                                     data=bytes(data), publish_time=publish_time,
                                     sequence=info['sequence'] & 0xFFFFFFFF)
        except OSError as exc:
            raise self._fail(exc, f'writing a message on {topic}') from None
        info['sequence'] += 1
        info['message_count'] += 1
        self._start = log_time if self._start is None else min(self._start, log_time)
        self._end = log_time if self._end is None else max(self._end, log_time)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an MCAP metadata record (``rosbag2`` is reserved for the bag's metadata)."""
        with self._lock:
            return self._add_metadata_locked(name, data)

    def _add_metadata_locked(self, name: str, data: Mapping[str, str]) -> None:
        self._check_open()
        if name == 'rosbag2':
            raise BagError("metadata record name 'rosbag2' is written by close()")
        try:
            self._writer.add_metadata(str(name), {str(k): str(v) for k, v in data.items()})
        except OSError as exc:
            raise self._fail(exc, f'writing metadata {name}') from None

    def flush(self) -> None:
        """Write the chunk in progress to the file and fsync it: a crash after this loses
        nothing written before (at some cost in compression)."""
        with self._lock:
            return self._flush_locked()

    def _flush_locked(self) -> None:
        self._check_open()
        try:
            self._writer.flush()
            os.fsync(self._fd)
        except OSError as exc:
            raise self._fail(exc, 'flushing') from None

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        with self._lock:
            return {name: t['message_count'] for name, t in self._topics.items()}

    counts = message_counts

    def metadata(self) -> dict[str, Any]:
        """The bag metadata as it would be written now."""
        return _bag_metadata(
            file_name=self.file_name, topics=list(self._topics.values()), start=self._start,
            end=self._end, custom_data=self._custom_data, ros_distro=_default_distro())

    def close(self) -> None:
        """Finish the MCAP (``rosbag2`` metadata record, summary, footer) and write
        ``metadata.yaml``."""
        with self._lock:
            return self._close_locked()

    def _close_locked(self) -> None:
        if self._failed:
            raise BagError(self._failed)
        if self._closed:
            return
        meta = self.metadata()
        try:
            self._writer.add_metadata('rosbag2', {'serialized_metadata': _emit_yaml(meta)})
            self._writer.finish()
            os.fsync(self._fd)
        except OSError as exc:
            raise self._fail(exc, 'finishing the MCAP file') from None
        os.close(self._fd)
        self._fd = None
        try:
            _write_file_atomic(self.path / METADATA_FILENAME,
                               _emit_yaml({'rosbag2_bagfile_information': meta}))
        except OSError as exc:
            raise self._fail(exc, f'writing {METADATA_FILENAME}') from None
        self._closed = True

    def abort(self) -> None:
        """Stop without finishing: the file stays as a killed recorder would leave it."""
        with self._lock:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
            self._closed = True

    def __del__(self) -> None:
        fd = getattr(self, '_fd', None)
        if fd is not None:
            warnings.warn(f'BagWriter({str(self.path)!r}) was never closed: the bag is '
                          'unfinished (finger_common.bag.repair can recover it)',
                          ResourceWarning, stacklevel=1)
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._failed:
            if exc_type is None:
                raise BagError(self._failed)
            return
        # An error in the caller's code still leaves a complete bag of what was written.
        self.close()


# --------------------------------------------------------------------------------------------
# repair
# --------------------------------------------------------------------------------------------

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = (
    0x06, 0x07, 0x09, 0x0C, 0x0F)


class _Scan:
    """What a sequential read of one MCAP file found."""

    def __init__(self) -> None:
        self.header: Header | None = None
        self.good_end = 0                  # end offset of the last complete, sound record
        self.size = 0
        self.complete = False              # footer and closing magic present
        self.problem = ''
        self.compression = ''
        self.chunk_size = 0


def _scan_mcap(path: Path, on_record: Any = None) -> _Scan:
    """Read ``path`` front to back without seeking and hand every data record (Schema, Channel,
    Message, Metadata, Attachment; a chunk's records all at once or not at all) to
    ``on_record``, up to the first record that is cut or damaged. Indexes and the summary are
    not passed on: a rewrite rebuilds them."""
    scan = _Scan()
    try:
        scan.size = path.stat().st_size
        stream = open(path, 'rb')
    except OSError as exc:
        raise BagError(f'cannot read {path}: {_os_reason(exc)}') from None
    if scan.size == 0:
        stream.close()
        raise BagError(f'{path} is empty: the recorder stopped before writing anything')
    with stream:
        if stream.read(8) != MCAP_MAGIC:
            raise BagError(f'{path} is not an MCAP file (it does not start with the MCAP magic)')
        offset = scan.good_end = 8
        in_summary = False
        while True:
            head = stream.read(9)
            if not head:
                scan.problem = f'file ends at byte {offset} without a footer'
                break
            left = scan.size - offset - 9
            if len(head) < 9:
                scan.problem = f'record header cut at byte {offset}'
                break
            opcode, length = head[0], int.from_bytes(head[1:], 'little')
            if length > left:
                scan.problem = (f'record (opcode 0x{opcode:02x}) at byte {offset} is cut: '
                                f'{length} bytes announced, {left} present')
                break
            body = stream.read(length)
            if len(body) != length:
                scan.problem = f'record at byte {offset} is cut'
                break
            try:
                records = _parse_record(opcode, body, scan, in_summary)
            except Exception as exc:  # any decoding failure ends the usable part of the file
                scan.problem = (f'record (opcode 0x{opcode:02x}) at byte {offset} is damaged: '
                                f'{type(exc).__name__}: {exc}')
                break
            if on_record is not None:
                for record in records:
                    on_record(record)
            in_summary = in_summary or opcode == _OP_DATA_END
            offset = scan.good_end = offset + 9 + length
            if opcode == _OP_FOOTER:
                if stream.read(8) == MCAP_MAGIC:
                    scan.complete = True
                    scan.good_end = offset + 8
                else:
                    scan.problem = 'footer not followed by the closing magic'
                break
    if scan.header is None:
        raise BagError(f'{path}: MCAP file without a complete header record, nothing to '
                       f'recover ({scan.problem})')
    return scan


def _parse_record(opcode: int, body: bytes, scan: _Scan, in_summary: bool) -> list[Any]:
    """Parse one record (raising if it is damaged); return the data records to keep."""
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == _OP_HEADER:
        if scan.header is not None:
            raise ValueError('second header record')
        scan.header = Header.read(stream)
        return []
    if scan.header is None:
        raise ValueError('first record is not a header')
    if opcode == _OP_FOOTER:
        Footer.read(stream)
        return []
    if in_summary:
        return []  # rebuilt; its schemas and channels repeat those of the data section
    if opcode == _OP_SCHEMA:
        return [Schema.read(stream)]
    if opcode == _OP_CHANNEL:
        return [Channel.read(stream)]
    if opcode == _OP_MESSAGE:
        return [Message.read(stream, len(body))]
    if opcode == _OP_CHUNK:
        chunk = Chunk.read(stream)
        records = breakup_chunk(chunk, validate_crc=True)
        scan.compression = chunk.compression
        scan.chunk_size = max(scan.chunk_size, chunk.uncompressed_size)
        return records
    if opcode == _OP_METADATA:
        return [Metadata.read(stream)]
    if opcode == _OP_ATTACHMENT:
        return [Attachment.read(stream)]
    return []  # message indexes, data end, unknown records


def _mcap_files(folder: Path) -> list[Path]:
    def index(p: Path) -> tuple[int, str]:
        match = re.search(r'_(\d+)\.mcap$', p.name)
        return (int(match.group(1)) if match else -1, p.name)
    return sorted((p for p in folder.glob('*.mcap') if p.is_file()), key=index)


def _free_name(path: Path) -> Path:
    if not path.exists():
        return path
    i = 1
    while path.with_name(f'{path.name}.{i}').exists():
        i += 1
    return path.with_name(f'{path.name}.{i}')


def _parse_qos_text(text: str) -> list[dict[str, Any]]:
    try:
        items = yaml.safe_load(text) if text else []
        return _normalize_profiles(items or [])
    except (yaml.YAMLError, BagError, TypeError):
        return []


class _Tally:
    """First pass over one file: topics, counts and times (no message data kept)."""

    def __init__(self, topics: dict[str, dict[str, Any]]) -> None:
        self.topics = topics  # shared by the files of a bag
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[str, int] = {}
        self.start: int | None = None
        self.end: int | None = None
        self.rosbag2: dict[str, Any] = {}

    def __call__(self, rec: Any) -> None:
        if isinstance(rec, Schema):
            self.schemas.setdefault(rec.id, rec)
        elif isinstance(rec, Channel):
            self.channels.setdefault(rec.id, rec)
            schema = self.schemas.get(rec.schema_id)
            self.topics.setdefault(rec.topic, {
                'name': rec.topic,
                'type': schema.name if schema else '',
                'serialization_format': rec.message_encoding,
                'offered_qos_profiles': _parse_qos_text(
                    rec.metadata.get('offered_qos_profiles', '')),
                'type_description_hash': rec.metadata.get('topic_type_hash', ''),
                'message_count': 0})
        elif isinstance(rec, Message):
            channel = self.channels.get(rec.channel_id)
            if channel is None:
                return
            self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1
            self.topics[channel.topic]['message_count'] += 1
            self.start = rec.log_time if self.start is None else min(self.start, rec.log_time)
            self.end = rec.log_time if self.end is None else max(self.end, rec.log_time)
        elif isinstance(rec, Metadata) and rec.name == 'rosbag2':
            try:
                loaded = yaml.safe_load(rec.metadata.get('serialized_metadata', ''))
            except yaml.YAMLError:
                return
            if isinstance(loaded, dict):
                self.rosbag2 = loaded


class _Copy:
    """Second pass over one file: every record kept goes into a new MCAP writer."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schema_ids: dict[int, int] = {0: 0}
        self.channel_ids: dict[int, int] = {}

    def __call__(self, rec: Any) -> None:
        w = self.writer
        if isinstance(rec, Schema):
            if rec.id not in self.schema_ids:
                self.schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
        elif isinstance(rec, Channel):
            if rec.id not in self.channel_ids and rec.schema_id in self.schema_ids:
                self.channel_ids[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, self.schema_ids[rec.schema_id],
                    dict(rec.metadata))
        elif isinstance(rec, Message):
            if rec.channel_id in self.channel_ids:
                w.add_message(self.channel_ids[rec.channel_id], rec.log_time, rec.data,
                              rec.publish_time, rec.sequence)
        elif isinstance(rec, Metadata):
            if rec.name != 'rosbag2':  # written anew, with the counts of what was kept
                w.add_metadata(rec.name, dict(rec.metadata))
        elif isinstance(rec, Attachment):
            w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)


def repair(path: os.PathLike | str) -> dict[str, Any]:
    """Make a bag whose recorder was killed readable again.

    ``path`` is the bag folder (or one MCAP file in it). Each MCAP file is read front to back
    without seeking; every record up to the last complete chunk (or complete unchunked
    message) is kept, and a file that was not closed properly is rewritten as a valid MCAP with
    the same header profile, schemas, channels, messages (bytes, times and sequence numbers),
    metadata records and attachments, fresh indexes and summary, and a new ``rosbag2``
    metadata record. The original is kept beside it as ``<file>.mcap.damaged``. Then
    ``metadata.yaml`` is written (an existing one is kept as ``metadata.yaml.old``). Do not run
    it on a bag that is still being recorded.

    Returns ``{'path', 'files': [{'file', 'repaired', 'damaged_copy', 'bytes_discarded',
    'problem', 'messages'}], 'messages': {topic: count}, 'message_count', 'bytes_discarded'}``.
    """
    path = Path(path)
    if path.is_file():
        folder, files = path.parent, [path]
    elif path.is_dir():
        folder, files = path, _mcap_files(path)
        if not files:
            others = sorted(p.name for p in path.iterdir())
            raise BagError(f'{path}: no .mcap file in this folder (found: '
                           f'{", ".join(others) if others else "nothing"})')
    else:
        raise BagError(f'{path}: no such bag folder')

    topics: dict[str, dict[str, Any]] = {}
    old_meta: dict[str, Any] = {}
    file_infos: list[dict[str, Any]] = []
    reports: list[dict[str, Any]] = []
    scans: list[_Scan] = []
    starts, ends = [], []
    for mcap_path in files:
        tally = _Tally(topics)
        scan = _scan_mcap(mcap_path, tally)
        scans.append(scan)
        old_meta = tally.rosbag2 or old_meta
        count = sum(tally.counts.values())
        if tally.start is not None:
            starts.append(tally.start)
            ends.append(tally.end)
        file_infos.append({
            'path': mcap_path.name,
            'starting_time': {'nanoseconds_since_epoch': (
                _NO_MESSAGE_START if tally.start is None else tally.start)},
            'duration': {'nanoseconds': 0 if tally.start is None else tally.end - tally.start},
            'message_count': count})
        reports.append({'file': mcap_path.name, 'repaired': not scan.complete,
                        'damaged_copy': None,
                        'bytes_discarded': 0 if scan.complete else scan.size - scan.good_end,
                        'problem': scan.problem, 'messages': tally.counts})

    custom = old_meta.get('custom_data')
    meta = _bag_metadata(
        file_name=files[0].name, topics=list(topics.values()),
        start=min(starts) if starts else None, end=max(ends) if ends else None,
        custom_data=custom if isinstance(custom, dict) else None,
        ros_distro=str(old_meta.get('ros_distro') or _default_distro()), files=file_infos,
        compression_format=str(old_meta.get('compression_format') or ''),
        compression_mode=str(old_meta.get('compression_mode') or ''))
    serialized = _emit_yaml(meta)

    for mcap_path, scan, report in zip(files, scans, reports):
        if scan.complete:
            continue
        tmp = mcap_path.with_name(f'.{mcap_path.name}.repairing')
        try:
            _rewrite(tmp, mcap_path, scan, serialized)
            damaged = _free_name(mcap_path.with_name(mcap_path.name + '.damaged'))
            os.replace(mcap_path, damaged)
            os.replace(tmp, mcap_path)
            _fsync_dir(folder)
        except (OSError, BagError) as exc:
            try:
                tmp.unlink()
            except OSError:
                pass
            if isinstance(exc, BagError):
                raise
            raise BagError(f'cannot repair {mcap_path}: {_os_reason(exc)}; the original is '
                           'unchanged') from None
        report['damaged_copy'] = damaged.name

    meta_path = folder / METADATA_FILENAME
    try:
        if meta_path.exists():
            os.replace(meta_path, _free_name(folder / (METADATA_FILENAME + '.old')))
        _write_file_atomic(meta_path, _emit_yaml({'rosbag2_bagfile_information': meta}))
    except OSError as exc:
        raise BagError(f'cannot write {meta_path}: {_os_reason(exc)}') from None

    messages = {t['name']: t['message_count'] for t in topics.values()}
    return {'path': str(folder), 'files': reports, 'messages': messages,
            'message_count': sum(messages.values()),
            'bytes_discarded': sum(r['bytes_discarded'] for r in reports)}


def _rewrite(target: Path, source: Path, scan: _Scan, serialized_metadata: str) -> None:
    """Copy what :func:`_scan_mcap` keeps of ``source`` into a complete MCAP at ``target``."""
    compression = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}.get(
        scan.compression, CompressionType.NONE)
    fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        writer = Writer(_Sink(fd), chunk_size=scan.chunk_size or 1024 * 1024,
                        compression=compression)
        library = scan.header.library
        if 'repaired by' not in library:
            library = f'{library}; repaired by {LIBRARY}' if library else f'repaired by {LIBRARY}'
        writer.start(profile=scan.header.profile, library=library)
        again = _scan_mcap(source, _Copy(writer))
        if again.good_end != scan.good_end:
            raise BagError(f'cannot repair {source}: it changed while it was being read '
                           '(is it still being recorded?)')
        writer.add_metadata('rosbag2', {'serialized_metadata': serialized_metadata})
        writer.finish()
        os.fsync(fd)
    finally:
        os.close(fd)
