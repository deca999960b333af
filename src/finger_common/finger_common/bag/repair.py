"""Repair of a bag whose recorder was killed: no summary, no footer, maybe a cut last chunk, no
``metadata.yaml``. Each MCAP file is read front to back without seeking and what is sound is
rewritten as a complete file."""
from __future__ import annotations

import fcntl
import io
import os
from pathlib import Path
from typing import Any

import yaml
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from ..files import InputFileError, check_regular
from .errors import BagError
from .fileio import _Sink, _fsync_dir, _os_reason, _write_file_atomic
from .kept import REPAIR_KEY, Kept, kept_of
from .metadata import METADATA_FILENAME, _NO_MESSAGE_START, _bag_metadata, _default_distro, dump_yaml
from .qos import _parse_qos_text
from .reader import mcap_files, read_metadata
from .writer import LIBRARY

MCAP_MAGIC = b'\x89MCAP0\r\n'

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
        self.skipped: list[tuple[int, int, str]] = []  # (offset, bytes, why) of damaged whole records
        self.skipped_spans: list[tuple[int, int]] = []  # (first, last) log time [ns] of damaged chunks
        self.chunk_times: tuple[int, int] | None = None  # of the chunk being parsed

    @property
    def whole(self) -> bool:
        """Closed properly and nothing damaged inside: nothing to repair."""
        return self.complete and not self.skipped

    @property
    def bytes_discarded(self) -> int:
        return (0 if self.complete else self.size - self.good_end) + sum(n for _, n, _ in self.skipped)


def _scan_mcap(path: Path, on_record: Any = None) -> _Scan:
    """Read ``path`` front to back without seeking and hand every data record (Schema, Channel,
    Message, Metadata, Attachment; a chunk's records all at once or not at all) to
    ``on_record``, up to the first record that is cut. A record whose frame is whole but whose
    content is damaged (a chunk failing its CRC) is skipped and the read goes on, so that the
    intact chunks after it are kept. Indexes and the summary are not passed on: a rewrite
    rebuilds them."""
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
            except Exception as exc:  # a damaged record: its neighbours may be sound
                if scan.header is None:
                    scan.problem = f'record at byte {offset} is damaged: {type(exc).__name__}: {exc}'
                    break
                why = f'record (opcode 0x{opcode:02x}) at byte {offset} is damaged: {type(exc).__name__}: {exc}'
                scan.skipped.append((offset, 9 + length, why))
                if opcode == _OP_CHUNK and scan.chunk_times is not None:
                    scan.skipped_spans.append(scan.chunk_times)
                scan.problem = scan.problem or why
                offset = offset + 9 + length
                continue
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
        scan.chunk_times = None
        chunk = Chunk.read(stream)
        scan.chunk_times = (chunk.message_start_time, chunk.message_end_time)
        records = breakup_chunk(chunk, validate_crc=True)
        scan.compression = chunk.compression
        scan.chunk_size = max(scan.chunk_size, chunk.uncompressed_size)
        return records
    if opcode == _OP_METADATA:
        return [Metadata.read(stream)]
    if opcode == _OP_ATTACHMENT:
        return [Attachment.read(stream)]
    return []  # message indexes, data end, unknown records


def _free_name(path: Path) -> Path:
    if not path.exists():
        return path
    i = 1
    while path.with_name(f'{path.name}.{i}').exists():
        i += 1
    return path.with_name(f'{path.name}.{i}')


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


def _refuse_if_recording(path: Path) -> None:
    """BagError if a live writer holds ``path`` (BagWriter locks its file while it records)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError as exc:
        raise BagError(f'cannot read {path}: {_os_reason(exc)}') from None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise BagError(f'{path} is still being recorded (its writer holds the file): stop the recorder '
                       f'first; nothing was changed') from None
    finally:
        os.close(fd)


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
    'problem', 'messages'}], 'messages': {topic: count}, 'message_count', 'bytes_discarded', 'kept'}``;
    ``kept`` (a :class:`Kept`, also written to the metadata's ``custom_data``) says how many messages
    were kept of those the bag's old metadata counted, and the spans lost, so that every reader
    treats a bag that lost messages as partial.
    """
    path = Path(path)
    if path.is_file():
        folder, files = path.parent, [path]
    elif path.is_dir():
        folder, files = path, mcap_files(path)
        if not files:
            others = sorted(p.name for p in path.iterdir())
            raise BagError(f'{path}: no .mcap file in this folder (found: '
                           f'{", ".join(others) if others else "nothing"})')
    elif path.exists():  # /dev/zero, a FIFO: named in one line, never read
        try:
            check_regular(path, 1 << 62, 'bag')
        except InputFileError as exc:
            raise BagError(str(exc)) from None
    else:
        raise BagError(f'{path}: no such bag folder')

    for mcap_path in files:
        _refuse_if_recording(mcap_path)
    before = _old_metadata(folder)
    topics: dict[str, dict[str, Any]] = {}
    old_meta: dict[str, Any] = {}
    file_infos: list[dict[str, Any]] = []
    reports: list[dict[str, Any]] = []
    scans: list[_Scan] = []
    starts, ends = [], []
    tallies: list[_Tally] = []
    for mcap_path in files:
        tally = _Tally(topics)
        scan = _scan_mcap(mcap_path, tally)
        scans.append(scan)
        tallies.append(tally)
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
        reports.append({'file': mcap_path.name, 'repaired': not scan.whole,
                        'damaged_copy': None, 'bytes_discarded': scan.bytes_discarded,
                        'skipped_records': len(scan.skipped),
                        'problem': scan.problem, 'messages': tally.counts})

    if not before and kept_of(old_meta.get('custom_data')) is not None:
        before = old_meta  # metadata.yaml lost after a repair: the rewritten file's record holds it
    custom = before.get('custom_data') if isinstance(before.get('custom_data'), dict) else old_meta.get('custom_data')
    custom = dict(custom) if isinstance(custom, dict) else {}
    record = _what_was_kept(before, kept_of(custom), files, scans, tallies, topics)
    custom[REPAIR_KEY] = record.to_text()
    meta = _bag_metadata(
        file_name=files[0].name, topics=list(topics.values()),
        start=min(starts) if starts else None, end=max(ends) if ends else None,
        custom_data=custom,
        ros_distro=str(before.get('ros_distro') or _default_distro()), files=file_infos,
        compression_format=str(before.get('compression_format') or ''),
        compression_mode=str(before.get('compression_mode') or ''))
    serialized = dump_yaml(meta)

    for mcap_path, scan, report in zip(files, scans, reports):
        if scan.whole:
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
        _write_file_atomic(meta_path, dump_yaml({'rosbag2_bagfile_information': meta}))
    except OSError as exc:
        raise BagError(f'cannot write {meta_path}: {_os_reason(exc)}') from None

    messages = {t['name']: t['message_count'] for t in topics.values()}
    return {'path': str(folder), 'files': reports, 'messages': messages,
            'message_count': sum(messages.values()),
            'bytes_discarded': sum(r['bytes_discarded'] for r in reports),
            'kept': record}


def _old_metadata(folder: Path) -> dict[str, Any]:
    """The bag information of the ``metadata.yaml`` the recorder wrote at close ({} if none is
    readable): its counts are what the bag held before it was damaged."""
    try:
        info = read_metadata(folder)['rosbag2_bagfile_information']
    except (OSError, ValueError, TypeError, KeyError):  # InputFileError and YAMLError among them
        return {}
    return info if isinstance(info, dict) else {}


def _int(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _ns(node: Any, key: str) -> int | None:
    return _int(node.get(key)) if isinstance(node, dict) else None


def _what_was_kept(before: dict[str, Any], prior: Kept | None, files: list[Path], scans: list[_Scan],
                   tallies: list[_Tally], topics: dict[str, dict[str, Any]]) -> Kept:
    """Messages kept against those ``before`` (the old metadata) counted, and the spans lost: a
    file's cut end, its damaged chunks, the files the old metadata lists that are gone."""
    kept_by_topic = {name: t['message_count'] for name, t in topics.items()}
    if prior is not None and not prior.unreadable:
        of_by_topic = {name: prior.of_topic(name) for name in set(prior.topics) | set(kept_by_topic)}
        of, origin = prior.of, None
        missing, missing_files, closed = list(prior.missing), list(prior.missing_files), prior.closed
    else:
        claimed = before.get('topics_with_message_count')
        of_by_topic = {}
        for entry in claimed if isinstance(claimed, list) else []:
            try:
                of_by_topic[str(entry['topic_metadata']['name'])] = _int(entry['message_count'])
            except (TypeError, KeyError):
                continue
        of = _int(before.get('message_count'))
        missing, missing_files, closed = [], [], of is not None or all(scan.complete for scan in scans)
        origin = _ns(before.get('starting_time'), 'nanoseconds_since_epoch')
    known_files = {str(f.get('path')): f for f in before.get('files') or [] if isinstance(f, dict)}
    starts = [t.start for t in tallies if t.start is not None]
    if origin is None or origin == _NO_MESSAGE_START:
        origin = min(starts) if starts else 0

    def seconds(ns: int | None) -> float | None:
        return None if ns is None else round((ns - origin) * 1e-9, 3)

    def span_of(info: dict[str, Any]) -> tuple[int | None, int | None]:
        start = _ns(info.get('starting_time'), 'nanoseconds_since_epoch')
        duration = _ns(info.get('duration'), 'nanoseconds')
        return start, None if start is None or duration is None else start + duration

    folder = files[0].parent
    for name in before.get('relative_file_paths') or []:
        if isinstance(name, str) and not (folder / name).is_file() and name not in missing_files:
            missing_files.append(name)
            start, end = span_of(known_files.get(name, {}))
            if start is not None:
                missing.append([seconds(start), seconds(end)])
    for path, scan, tally in zip(files, scans, tallies):
        missing.extend([seconds(a), seconds(b)] for a, b in scan.skipped_spans)
        if scan.complete:
            continue
        info = known_files.get(path.name, {})
        file_of = _int(info.get('message_count'))
        if file_of is not None and file_of == sum(tally.counts.values()):
            continue  # only the summary was cut: every message is kept
        _, end = span_of(info)
        if end is None and len(files) == 1:
            _, end = span_of(before)
        if end is None or tally.end is None or end > tally.end:
            missing.append([seconds(tally.end if tally.end is not None else origin), seconds(end)])
    if of is None and all(scan.whole for scan in scans) and not missing and not missing_files:
        of, of_by_topic = sum(kept_by_topic.values()), dict(kept_by_topic)  # closed files, nothing lost
    return Kept(kept=sum(kept_by_topic.values()), of=of,
                topics={name: [kept_by_topic.get(name, 0), of_by_topic.get(name)]
                        for name in sorted(set(kept_by_topic) | set(of_by_topic))},
                missing=missing, missing_files=missing_files, closed=closed)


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
