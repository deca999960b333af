"""The judgements of a soak run (scripts/soak.py), kept free of rclpy so the rules are unit-tested.

A soak runs fingers for minutes while nodes are killed and restarted; afterwards it must say
whether anything was lost. The rules, stated once here and quoted by the report:

* **Continuity of one stream of states** (`StampTracker`): in arrival order a new stamp is
  exactly the previous one plus dt (a larger jump loses steps, a smaller one goes back); a
  stamp seen again must be byte-identical to the message it repeats (the simulator republishes
  the state it waits on); a repeat with other bytes would be the same step taken twice.
* **Coverage by consecutive bags** (`coverage`): the bags of a finger, in recording order, each
  continuous by the rule above, hold disjoint stamp ranges [a_i, b_i] with b_i < a_{i+1} (no
  stamp recorded twice); the first starts at stamp 0, the last ends at the simulator's final
  step K (its own count, from its "done after K steps" diagnostic); a window of unrecorded steps
  b_i < k < a_{i+1} is allowed only after a bag whose recorder was killed (it ends at that bag's
  last complete chunk and lasts until the next recorder's first state).
* **Flat memory** (`memory_trend`): a least-squares line through the RSS samples after the
  warm-up; the growth it predicts over 10 minutes, as a percentage of the RSS at the start of the
  fit, must stay below a limit.
* **Loop rate** (`window_rates`): steps per wall second in consecutive windows, gross, and net
  of the outages (from stopping a finger's controller or reference publisher to the first step
  answered after its restart), judged against the first, fault-free window.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

__all__ = ["StampTracker", "BagCheck", "read_bag", "has_recorded",  "coverage", "Coverage", "memory_trend", "rss_kb", "cpu_seconds",
           "window_rates", "merge_intervals", "value_at", "md_table"]

MAX_LISTED = 10
"""Anomalies kept by value (counts are always complete): enough to debug, bounded in memory."""


class StampTracker:
    """Classifies one stream of state messages, in arrival order, by the continuity rule.

    Keeps counters and the first few anomalies only, so it can follow a live topic for hours.
    """

    def __init__(self, dt_ns: int):
        self.dt_ns = int(dt_ns)
        self.first: int | None = None
        self.last: int | None = None
        self.first_time_ns: int | None = None
        """Log (or receive) time of the first state."""
        self.last_time_ns: int | None = None
        self._last_bytes: bytes | None = None
        self.distinct = 0
        self.republished = 0
        self.lost_steps = 0
        self.gaps: list[tuple[int, int]] = []
        """(stamp before, stamp after) of jumps larger than dt."""
        self.duplicates: list[int] = []
        """Stamps that came again with different bytes."""
        self.backwards: list[tuple[int, int]] = []
        """(newest stamp, older stamp that came after it)."""
        self.n_gaps = self.n_duplicates = self.n_backwards = 0

    def add(self, stamp_ns: int, data: bytes, time_ns: int | None = None) -> None:
        if self.last is None:
            self.first = self.last = stamp_ns
            self.first_time_ns = time_ns
            self._accept(stamp_ns, data, time_ns)
            return
        if stamp_ns == self.last:
            if data == self._last_bytes:
                self.republished += 1
            else:
                self.n_duplicates += 1
                if len(self.duplicates) < MAX_LISTED:
                    self.duplicates.append(stamp_ns)
            return
        if stamp_ns < self.last:
            self.n_backwards += 1
            if len(self.backwards) < MAX_LISTED:
                self.backwards.append((self.last, stamp_ns))
            return
        if stamp_ns - self.last != self.dt_ns:
            self.n_gaps += 1
            self.lost_steps += max(0, round((stamp_ns - self.last) / self.dt_ns) - 1)
            if len(self.gaps) < MAX_LISTED:
                self.gaps.append((self.last, stamp_ns))
        self._accept(stamp_ns, data, time_ns)

    def _accept(self, stamp_ns, data, time_ns):
        self.last = stamp_ns
        self._last_bytes = bytes(data)
        self.last_time_ns = time_ns
        self.distinct += 1

    @property
    def continuous(self) -> bool:
        """At least one state, and no gap, repeat with other bytes, or stamp going back."""
        return self.first is not None and not (self.n_gaps or self.n_duplicates or self.n_backwards)

    def problems(self) -> list[str]:
        out = []
        if self.first is None:
            out.append("no state at all")
        if self.n_gaps:
            out.append(f"{self.n_gaps} gap(s), {self.lost_steps} step(s) lost, first "
                       + ", ".join(f"{a / 1e9:.2f}->{b / 1e9:.2f} s" for a, b in self.gaps[:3]))
        if self.n_duplicates:
            out.append(f"{self.n_duplicates} stamp(s) repeated with other content, first at "
                       + ", ".join(f"{s / 1e9:.2f} s" for s in self.duplicates[:3]))
        if self.n_backwards:
            out.append(f"{self.n_backwards} stamp(s) going back, first "
                       + ", ".join(f"{a / 1e9:.2f}->{b / 1e9:.2f} s" for a, b in self.backwards[:3]))
        return out

    def steps(self, stamp_ns: int | None) -> int | None:
        return None if stamp_ns is None else round(stamp_ns / self.dt_ns)


def has_recorded(mcap_path: Path, topic: str) -> bool:
    """Whether the MCAP file being written already holds a message of `topic` in a complete record, i.e.
    whether killing its recorder now leaves something to repair and read. Reads only as far as needed."""
    from finger_common.bag import BagError, BagReader

    try:
        for _message in BagReader(mcap_path).messages([topic], log_time_order=False):
            return True
    except BagError:  # the file ends inside a record (it is being written) or is not there yet
        return False
    return False


@dataclass
class BagCheck:
    """One bag read by both readers: rosbags (every message deserialised) and finger_bringup.evaluate."""

    path: Path
    killed: bool
    repaired: dict | None = None
    """finger_common.bag.repair's summary, for a bag whose recorder was killed."""
    messages: int = 0
    per_topic: dict = field(default_factory=dict)
    states: StampTracker | None = None
    read_run_samples: int = 0
    errors: list[str] = field(default_factory=list)

    @property
    def readable(self) -> bool:
        return not self.errors


def read_bag(path: Path, namespace: str, dt_ns: int, killed: bool = False) -> BagCheck:
    """Read `path` with rosbags' Reader (deserialising every message with the Jazzy typestore) and with
    `read_run`; follow the finger's state stamps by the continuity rule. A killed recorder's bag is
    repaired first (finger_common.bag.repair), as a user would."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from finger_common.bag import BagError, repair
    from .evaluate import EvaluationError, read_run

    path = Path(path)
    check = BagCheck(path=path, killed=killed)
    if killed:
        try:
            check.repaired = repair(path)
        except BagError as exc:
            check.errors.append(f"repair: {exc}")
            return check
    state_topic = f"{namespace.rstrip('/')}/state"
    tracker = StampTracker(dt_ns)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    try:
        with Reader(path) as reader:
            for conn, log_time, raw in reader.messages():
                msg = typestore.deserialize_cdr(raw, conn.msgtype)
                check.messages += 1
                check.per_topic[conn.topic] = check.per_topic.get(conn.topic, 0) + 1
                if conn.topic == state_topic:
                    tracker.add(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, bytes(raw), log_time)
    except Exception as exc:  # any failure of the reader is the finding
        check.errors.append(f"rosbags: {type(exc).__name__}: {exc}")
    check.states = tracker
    try:  # the soak's own stranger writes into the loop's topics on purpose (an open run: contaminated)
        check.read_run_samples = len(read_run(path, namespace, allow_partial=True, allow_contaminated=True).t)
    except EvaluationError as exc:
        check.errors.append(f"read_run: {exc}")
    return check


@dataclass
class Coverage:
    problems: list[str]
    unrecorded: list[tuple[int, int]]
    """(first, last) unrecorded step, inclusive, one per window between two bags."""

    @property
    def unrecorded_steps(self) -> int:
        return sum(b - a + 1 for a, b in self.unrecorded)


def coverage(bags: Sequence[tuple[StampTracker, bool]], final_step: int | None, dt_ns: int) -> Coverage:
    """Judge the consecutive bags of one finger, `(states, recorder_was_killed)` in recording order,
    against the simulator's final step by the coverage rule (module docstring)."""
    problems, unrecorded = [], []
    if not bags:
        return Coverage(["no bag"], [])
    for i, (states, _) in enumerate(bags):
        if states.first is None:
            problems.append(f"bag {i + 1} holds no state")
    spans = [(i, s.steps(s.first), s.steps(s.last), killed) for i, (s, killed) in enumerate(bags) if s.first is not None]
    if not spans:
        return Coverage(problems, [])
    if spans[0][1] != 0:
        problems.append(f"the first bag starts at step {spans[0][1]}, not 0")
    for (i, _, last, killed), (j, first, _, _) in zip(spans, spans[1:]):
        if first <= last:
            problems.append(f"steps {first}..{last} are in bag {i + 1} and in bag {j + 1}")
        elif first > last + 1:
            unrecorded.append((last + 1, first - 1))
            if not killed:
                problems.append(f"steps {last + 1}..{first - 1} unrecorded after bag {i + 1}, "
                                f"which was closed cleanly")
    if final_step is None:
        problems.append("the simulator's final step is unknown (no 'done after K steps' diagnostic)")
    elif spans[-1][2] != final_step:
        problems.append(f"the last bag ends at step {spans[-1][2]}, the simulator made {final_step}")
    return Coverage(problems, unrecorded)


# -------------------------------------------------------------------------------------------- memory

def rss_kb(pid: int) -> int | None:
    """VmRSS of a live process [kB], None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a live process [s] (/proc/<pid>/stat), None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
        fields = stat[stat.rfind(b")") + 2:].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def memory_trend(times_s: Sequence[float], rss: Sequence[float], since_s: float) -> dict | None:
    """The line through the samples at or after `since_s`: start and end RSS [kB], slope [kB/min], and the
    growth it predicts over 10 minutes in % of the start RSS. None with fewer than 3 samples."""
    t = np.asarray(times_s, float)
    v = np.asarray(rss, float)
    keep = t >= since_s
    t, v = t[keep], v[keep]
    if len(t) < 3 or t[-1] - t[0] <= 0:
        return None
    slope_per_s = float(np.polyfit(t - t[0], v, 1)[0])
    slope = 60.0 * slope_per_s
    return dict(samples=len(t), span_s=float(t[-1] - t[0]), start_kb=float(v[0]), end_kb=float(v[-1]),
                min_kb=float(v.min()), max_kb=float(v.max()), slope_kb_per_min=slope,
                growth_pct_per_10min=100.0 * 10.0 * slope / v[0] if v[0] > 0 else math.inf)


# ---------------------------------------------------------------------------------------- loop rate

def merge_intervals(intervals: Iterable[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for a, b in sorted((a, b) for a, b in intervals if b > a):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def value_at(times: Sequence[float], values: Sequence[float], t: float) -> float:
    """A cumulative counter sampled at `times`, linearly interpolated at `t` (held past the ends)."""
    return float(np.interp(t, times, values))


def window_rates(times: Sequence[float], steps: Sequence[float], start: float, end: float, window: float,
                 outages: Iterable[tuple[float, float]] = (), min_closed_s: float | None = None) -> list[dict]:
    """Steps per wall second in the full windows [start + i window, start + (i+1) window] before `end`.

    ``gross`` counts every step; ``net`` leaves out the outage intervals (their steps and their time),
    None when less than `min_closed_s` (default a quarter of the window) is left."""
    if len(times) < 2 or window <= 0:
        return []
    min_closed_s = 0.25 * window if min_closed_s is None else min_closed_s
    outages = merge_intervals(outages)
    rows = []
    n = int(math.floor((end - start) / window + 1e-9))
    for i in range(n):
        w0, w1 = start + i * window, start + (i + 1) * window
        total = value_at(times, steps, w1) - value_at(times, steps, w0)
        out_steps = out_time = 0.0
        for a, b in outages:
            c, d = max(a, w0), min(b, w1)
            if d > c:
                out_steps += value_at(times, steps, d) - value_at(times, steps, c)
                out_time += d - c
        closed = window - out_time
        rows.append(dict(start=w0 - start, steps=total, gross=total / window, outage_s=out_time,
                         net=(total - out_steps) / closed if closed >= min_closed_s else None))
    return rows


# ------------------------------------------------------------------------------------------- report

def md_table(headers: Sequence[str], rows: Iterable[Sequence], align: str | None = None) -> str:
    """A Markdown table; `align` is one character per column, 'l' or 'r' (default: first l, rest r)."""
    align = align or "l" + "r" * (len(headers) - 1)
    lines = ["| " + " | ".join(headers) + " |",
             "|" + "|".join("---" if a == "l" else "---:" for a in align) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)
