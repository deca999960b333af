"""Reading a bag: every MCAP file of it in recording order, and one error for what cannot be read.

Evaluation, animation, the player and the soak all read through :class:`BagReader`, so a split
bag, a cut file or a foreign folder is handled, and reported, the same way everywhere.
"""
from __future__ import annotations

import os
import re
import struct
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import McapReader, NonSeekingReader, make_reader
from mcap.records import Channel, Schema

from ..files import InputFileError, check_regular, read_text
from .errors import BagError
from .kept import Kept, kept_of
from .metadata import METADATA_FILENAME

try:
    from zstandard import ZstdError
except ImportError:  # pragma: no cover
    ZstdError = McapError

# What mcap, its decompressors (lz4 raises RuntimeError) and the CDR decoder raise on a file that
# is cut or damaged.
_DAMAGE = (McapError, ZstdError, EOFError, OSError, ValueError, KeyError, IndexError, RuntimeError,
           struct.error)


class BagMessage(NamedTuple):
    """One message as recorded; ``message`` is the decoded ROS message, or None unless asked for."""
    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    message: Any
    channel: Channel
    schema: Schema | None


def mcap_files(folder: Path) -> list[Path]:
    """The .mcap files of ``folder`` by split index (``<name>_<index>.mcap``), then by name."""
    def index(p: Path) -> tuple[int, str]:
        match = re.search(r'_(\d+)\.mcap$', p.name)
        return (int(match.group(1)) if match else -1, p.name)
    return sorted((p for p in folder.glob('*.mcap') if p.is_file()), key=index)


def _listed_files(folder: Path) -> list[Path] | None:
    """The files ``metadata.yaml`` lists, in its order; None without a usable list."""
    try:
        names = read_metadata(folder)['rosbag2_bagfile_information']['relative_file_paths']
    except (OSError, ValueError, TypeError, KeyError):  # InputFileError and YAMLError among them
        return None
    if not isinstance(names, list) or not names:
        return None
    files = [folder / str(name) for name in names]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise BagError(f'{folder}: {METADATA_FILENAME} lists {", ".join(missing)}, which the folder '
                       'does not hold')
    return files


def read_metadata(folder: Path) -> Any:
    """The parsed ``metadata.yaml`` of ``folder``; InputFileError if it is no regular file under the
    size limit (a FIFO would hang the read), FileNotFoundError, or yaml.YAMLError."""
    path = folder / METADATA_FILENAME
    if not path.exists():
        raise FileNotFoundError(path)
    return yaml.safe_load(read_text(path, what=METADATA_FILENAME))


def _one_line(text: str) -> str:
    return ' '.join(text.split())


@contextmanager
def _opened(path: Path, decode: bool, seeking: bool = True) -> Iterator[McapReader]:
    """An mcap reader of ``path``; whatever reading it raises becomes one BagError naming it."""
    factories = ()
    if decode:
        from mcap_ros2.decoder import DecoderFactory
        factories = (DecoderFactory(),)
    try:
        with open(path, 'rb') as stream:
            if seeking:
                yield make_reader(stream, decoder_factories=factories, validate_crcs=True)
            else:
                yield NonSeekingReader(stream, decoder_factories=factories, validate_crcs=True)
    except BagError:
        raise
    except _DAMAGE as exc:
        raise BagError(_one_line(f'{path}: cannot read it, cut or damaged? '
                                 f'({type(exc).__name__}: {exc})')) from None


class BagReader:
    """A bag folder (or one .mcap file) to read.

    The files are those ``metadata.yaml`` lists, in its order, else every ``*.mcap`` of the folder
    by split index. Opening only finds them; each method reads them anew, so a reader can be
    iterated again (the player's ``--loop``). Every failure is a one-line :class:`BagError` that
    names the file.
    """

    def __init__(self, path: os.PathLike | str) -> None:
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            try:
                self.files = [check_regular(self.path, 1 << 62, 'bag file')]
            except InputFileError as exc:
                raise BagError(str(exc)) from None
        elif self.path.is_dir():
            self.files = _listed_files(self.path) or mcap_files(self.path)
            if not self.files:
                raise BagError(f'{self.path}: not a bag (no .mcap file in the folder)')
        else:
            raise BagError(f'{self.path}: no such bag')

    def topics(self) -> dict[str, str]:
        """Topic -> message type, over every file, from their summaries (which a file has once its
        recorder closed it)."""
        out: dict[str, str] = {}
        for path in self.files:
            with _opened(path, decode=False) as reader:
                summary = reader.get_summary()
                if summary is None:
                    raise BagError(f'{path}: the MCAP file has no summary (cut?)')
                for channel in summary.channels.values():
                    schema = summary.schemas.get(channel.schema_id)
                    out.setdefault(channel.topic, schema.name if schema else '')
        return out

    def kept(self) -> Kept | None:
        """What ``finger bag repair`` kept of this bag (None if it was never repaired): from
        ``metadata.yaml``, or for one file from its ``rosbag2`` record."""
        if self.path.is_dir():
            try:
                info = read_metadata(self.path)
                return kept_of(info['rosbag2_bagfile_information'].get('custom_data'))
            except (OSError, ValueError, TypeError, KeyError, AttributeError):
                return None
        for name, data in self.metadata():
            if name == 'rosbag2':
                try:
                    return kept_of(yaml.safe_load(data.get('serialized_metadata', '')).get('custom_data'))
                except (yaml.YAMLError, AttributeError):
                    return None
        return None

    def custom_data(self) -> dict:
        """The bag's ``custom_data`` ({} if none): from ``metadata.yaml``, or for one file (or a
        folder without it) from its ``rosbag2`` record."""
        if self.path.is_dir():
            try:
                found = read_metadata(self.path)['rosbag2_bagfile_information'].get('custom_data')
                return found if isinstance(found, dict) else {}
            except FileNotFoundError:
                pass
            except (OSError, ValueError, TypeError, KeyError, AttributeError):
                return {}
        try:
            for name, data in self.metadata():
                if name == 'rosbag2':
                    found = yaml.safe_load(data.get('serialized_metadata', '')).get('custom_data')
                    return found if isinstance(found, dict) else {}
        except (BagError, yaml.YAMLError, AttributeError):
            return {}
        return {}

    def metadata(self) -> Iterator[tuple[str, dict[str, str]]]:
        """(name, data) of every MCAP metadata record, file after file."""
        for path in self.files:
            with _opened(path, decode=False) as reader:
                for record in reader.iter_metadata():
                    yield record.name, dict(record.metadata)

    def messages(self, topics: Iterable[str] | None = None, *, decode: bool = False,
                 log_time_order: bool = True) -> Iterator[BagMessage]:
        """The messages on ``topics`` (all without), file after file.

        In log-time order within a file; with ``log_time_order=False`` in the order written, read
        front to back without the summary, so that a file still being recorded yields what its
        complete records hold before the error at its cut.
        """
        topics = None if topics is None else list(topics)
        for path in self.files:
            with _opened(path, decode, seeking=log_time_order) as reader:
                if decode:
                    items = reader.iter_decoded_messages(topics=topics, log_time_order=log_time_order)
                else:
                    items = ((*item, None) for item in
                             reader.iter_messages(topics=topics, log_time_order=log_time_order))
                for schema, channel, message, decoded in items:
                    yield BagMessage(channel.topic, schema.name if schema else '', message.log_time,
                                     message.publish_time, message.data, decoded, channel, schema)
