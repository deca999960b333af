"""The MCAP writer of a rosbag2 bag (storage plugin ``mcap``), as rosbag2 Jazzy lays it out.

One schema per message type, named by the type, encoding ``ros2msg`` (see
:func:`~.definitions.message_definition`); one channel per topic, message encoding ``cdr``, channel
metadata ``offered_qos_profiles`` (YAML text) and ``topic_type_hash``; messages carry the CDR
bytes untouched, ``log_time`` the receive time and ``publish_time`` the send time; on close a
metadata record ``rosbag2`` holds ``serialized_metadata``, then the summary and ``metadata.yaml``.
Chunk compression is the storage plugin's (``--storage-preset-profile zstd_fast``), so
``compression_format`` and ``compression_mode`` stay empty.
"""
from __future__ import annotations

import errno
import fcntl
import os
import threading
import warnings
from importlib.metadata import PackageNotFoundError, version as _pkg_version
from pathlib import Path
from typing import Any, Mapping

from mcap.writer import CompressionType, Writer

from .definitions import message_definition, normalize_type, type_hash as _type_hash
from .errors import BagError
from .fileio import _Sink, _os_reason, _write_file_atomic
from .metadata import (
    MESSAGE_ENCODING, METADATA_FILENAME, _bag_metadata, _default_distro, dump_yaml)
from .qos import _normalize_profiles

MCAP_PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'

try:
    _MCAP_VERSION = _pkg_version('mcap')
except PackageNotFoundError:  # pragma: no cover
    _MCAP_VERSION = '?'
LIBRARY = f'finger_common.bag (mcap-python {_MCAP_VERSION})'

_COMPRESSION = {None: CompressionType.NONE, '': CompressionType.NONE,
                'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                'lz4': CompressionType.LZ4}


def _compression_type(compression: str | None) -> CompressionType:
    key = compression.lower() if isinstance(compression, str) else compression
    if key not in _COMPRESSION:
        raise BagError(f"compression {compression!r}: expected 'zstd', 'lz4' or None")
    return _COMPRESSION[key]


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
        self.restored = 0
        """Times the file was deleted under the writer and put back whole (see _restore_if_deleted)."""
        self._lock = threading.RLock()  # callbacks of a multi-threaded executor may interleave

        created_dir = self._make_folder()
        try:
            self._fd = os.open(self.mcap_path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)  # read: see _restore_if_deleted
        except OSError as exc:
            self._remove_partial(created_dir)
            raise BagError(
                f'cannot create bag file {self.mcap_path}: {_os_reason(exc)}') from None
        # held while this writer lives (the kernel drops it when the process dies): repair refuses a
        # file someone is still writing
        fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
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
            f'run `finger bag repair {self.path}`')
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
                metadata={'offered_qos_profiles': dump_yaml(profiles),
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

    def set_custom_data(self, key: str, value: str) -> None:
        """One entry of ``custom_data`` (metadata.yaml and the ``rosbag2`` record), written at close."""
        self._custom_data[str(key)] = str(value)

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
            self._restore_if_deleted()
        except OSError as exc:
            raise self._fail(exc, 'flushing') from None

    def _restore_if_deleted(self) -> None:
        """If the file was deleted under the writer (its folder removed mid-run), put it back: the
        folder re-created, the bytes so far copied from the still-open descriptor, writing goes on
        in the new file. Nothing recorded is lost; ``restored`` says so."""
        if os.fstat(self._fd).st_nlink > 0:
            return
        self.path.mkdir(parents=True, exist_ok=True)
        new = os.open(self.mcap_path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            size, offset = self._sink.position, 0
            while offset < size:
                data = os.pread(self._fd, min(1 << 20, size - offset), offset)
                if not data:
                    raise OSError(errno.EIO, f'the deleted bag file ended at {offset} of {size} bytes')
                offset += os.pwrite(new, data, offset)
            os.lseek(new, size, os.SEEK_SET)
            os.fsync(new)
            fcntl.flock(new, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BaseException:
            os.close(new)
            raise
        os.close(self._fd)
        self._fd = self._sink.fd = new
        self.restored += 1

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
            self._restore_if_deleted()
            self._writer.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(meta)})
            self._writer.finish()
            os.fsync(self._fd)
        except OSError as exc:
            raise self._fail(exc, 'finishing the MCAP file') from None
        os.close(self._fd)
        self._fd = None
        try:
            _write_file_atomic(self.path / METADATA_FILENAME,
                               dump_yaml({'rosbag2_bagfile_information': meta}))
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
                          f'unfinished (`finger bag repair {self.path}` recovers it)',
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
