"""What a repair kept of a bag, recorded in its metadata so that no reader takes a repaired bag
for a complete run: a bag cut to a quarter and repaired is readable, but its figures are a
quarter run's."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Mapping

#: the ``custom_data`` key of ``metadata.yaml`` (and of the ``rosbag2`` MCAP record) holding it
REPAIR_KEY = 'finger_repair'


@dataclass
class Kept:
    """Messages kept by ``finger bag repair`` against those the bag held before it was damaged."""

    kept: int
    of: int | None
    """the messages the bag's own metadata counted before the damage; None when it had none
    (a recorder killed before it closed: how many it missed is unknown)."""
    topics: dict[str, list] = field(default_factory=dict)
    """topic -> [kept, of or None]."""
    missing: list[list[float]] = field(default_factory=list)
    """spans [s from the bag's start] of the messages lost (cut ends, damaged chunks, lost files)."""
    missing_files: list[str] = field(default_factory=list)
    closed: bool = True
    """every file had been closed by its recorder (its footer present)."""
    unreadable: str = ''
    """set when the record itself cannot be read: the bag is then partial too."""

    @property
    def partial(self) -> bool:
        return bool(self.unreadable or self.missing_files or self.missing or self.of is None
                    or self.kept != self.of or not self.closed)

    def of_topic(self, topic: str) -> int | None:
        """The messages ``topic`` had before the damage, where known."""
        counts = self.topics.get(topic)
        return counts[1] if isinstance(counts, list) and len(counts) == 2 and isinstance(counts[1], int) else None

    def describe(self) -> str:
        if self.unreadable:
            return f'repaired bag whose repair record is unreadable ({self.unreadable})'
        of = str(self.of) if self.of is not None else 'an unknown number (the recording never closed)'
        text = f'repaired bag: kept {self.kept} of {of} messages'
        if self.missing:
            text += '; missing ' + ', '.join(_span(a, b) for a, b in self.missing[:4]) + (
                ' ...' if len(self.missing) > 4 else '') + ' of the recording'
        if self.missing_files:
            text += '; files lost: ' + ', '.join(self.missing_files)
        return text

    def to_text(self) -> str:
        """One line (``custom_data`` values are strings)."""
        return json.dumps({'kept': self.kept, 'of': self.of, 'topics': self.topics, 'missing': self.missing,
                           'missing_files': self.missing_files, 'closed': self.closed}, sort_keys=True)


def _span(a: float | None, b: float | None) -> str:
    if a is None:
        return 'a span of unknown time'
    return f'{a:.2f} s to an unknown end' if b is None else f'{a:.2f}-{b:.2f} s'


def kept_of(custom_data: Mapping[str, Any] | None) -> Kept | None:
    """The repair record of a bag's ``custom_data``; None if the bag was never repaired."""
    if not isinstance(custom_data, Mapping) or REPAIR_KEY not in custom_data:
        return None
    try:
        raw = json.loads(custom_data[REPAIR_KEY])
        record = Kept(kept=raw['kept'], of=raw['of'], topics=dict(raw['topics']), missing=list(raw['missing']),
                      missing_files=list(raw['missing_files']), closed=raw['closed'])
        if not (isinstance(record.kept, int) and (record.of is None or isinstance(record.of, int))
                and isinstance(record.closed, bool)):
            raise TypeError('kept, of or closed of the wrong type')
        return record
    except (TypeError, ValueError, KeyError) as exc:
        return Kept(kept=0, of=None, unreadable=f'{REPAIR_KEY}: {type(exc).__name__}: {exc}')
