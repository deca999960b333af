"""Evaluation from recorded bags (no rclpy): the paper's tracking errors, tables and plots.

    finger evaluate bags/pi_test [bags/other ...] [--out results/eval]

Each bag's state (tip angle, with the applied pressure as effort) and reference are matched
by stamp; the metrics are those of metrics.py, one row per bag, in Markdown and CSV; the
plots show theta and theta_r, the error and the pressure, one bag alone or several overlaid
(the paper's Fig. 5.6, 5.8, 5.10).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from finger_common.bag import BagError, BagReader
from finger_common.bag.marks import is_side_channel, marks_of
from finger_common.lockstep import HORIZON_NS, reference_problem, state_problem

from .metrics import COLUMNS, markdown_table, tracking_metrics
from .plots import Curve, tracking_plot

STATE_TYPE = "sensor_msgs/msg/JointState"
REFERENCE_TYPE = "trajectory_msgs/msg/JointTrajectory"
DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
PRESSURE_TYPE = "sensor_msgs/msg/FluidPressure"
JOINT = "tip_angle"


class EvaluationError(ValueError):
    """A bag that cannot be evaluated; the message names the bag and what is wrong."""


@dataclass(frozen=True)
class Coverage:
    """How much of the run a bag holds: a Table 5.1 figure from part of a run is another figure."""

    paired: int
    """samples with both a state and a reference."""
    expected: int
    """the states the simulator published, t_0 ... t_N: N from its last diagnostics when the bag has
    them ("done after N steps"), else from the last state's stamp."""
    first_s: float
    last_s: float
    missing: tuple[tuple[float, float], ...] = ()
    """spans [s] of the expected stamps without a paired sample."""
    end_known: bool = False
    """whether the simulator's own step count bounds ``expected`` (else a bag cut at its end looks whole)."""
    repaired: str = ""
    """what ``finger bag repair`` lost of the bag (its record in the metadata), or "": a repaired
    bag that lost messages is partial even where its own stamps look whole."""

    @property
    def complete(self) -> bool:
        return self.paired == self.expected and not self.repaired

    def describe(self) -> str:
        spans = ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in self.missing[:4]) + (" ..." if len(self.missing) > 4 else "")
        return (f"{self.paired} of {self.expected} samples ({self.first_s:.2f}-{self.last_s:.2f} s"
                + (f"; missing {spans}" if spans else "") + ")" + (f"; {self.repaired}" if self.repaired else ""))

    def mark(self) -> str:
        """The PARTIAL mark of a row."""
        return f"PARTIAL: {self.paired}/{self.expected} samples" + (", repaired bag" if self.repaired else "")


@dataclass
class RunData:
    name: str
    t: np.ndarray
    theta: np.ndarray
    theta_ref: np.ndarray
    pressure: np.ndarray
    config: dict = field(default_factory=dict)
    coverage: Coverage | None = None
    contamination: str = ""
    """why the bag holds messages that are not the run's (evaluated with allow_contaminated), or ""."""
    authenticated: bool = False
    """whether the run was keyed: its topics hold only messages signed with its key."""
    ignored: dict = field(default_factory=dict)
    """messages left out, by reason: invalid (what no controller takes), stray (a stamp far past the run)."""
    timeouts: int = 0
    """the steps at which the simulator gave up waiting for the command and applied its timeout policy
    (its diagnostics' count; 0 where the bag has none): the figure is then not the controller's alone."""


def _span(stamps) -> str:
    shown = ", ".join(f"{s * 1e-9:.3f}" for s in stamps[:3])
    return f"{shown}{' ...' if len(stamps) > 3 else ''} s"


def contamination(topics: dict[str, dict[int, set]], writers: dict[str, list]) -> str:
    """Why these topics are not one run's own ('' if they are): a stamp claimed by two different
    messages, or a topic with a second writer. One line naming each topic, its stamps and count."""
    parts = []
    for topic, by_stamp in topics.items():
        clashes = sorted(stamp for stamp, values in by_stamp.items() if len(values) > 1)
        nodes = sorted(set(writers.get(topic) or ()))
        what = []
        if clashes:
            what.append(f"{len(clashes)} stamps with different messages ({_span(clashes)})")
        if len(nodes) > 1:
            what.append(f"{len(nodes)} writers ({', '.join(nodes)})")
        if what:
            parts.append(f"{topic}: {' and '.join(what)}")
    return "; ".join(parts)


def coverage(stamps_ns, state_stamps_ns, sim_steps: int | None) -> Coverage:
    """Paired stamps against the stamps t_k = k dt the simulator made (dt: the commonest spacing)."""
    stamps = np.asarray(sorted(stamps_ns), np.int64)
    states = np.asarray(sorted(state_stamps_ns), np.int64)
    spacing = np.diff(states)
    spacing = spacing[spacing > 0]
    if len(spacing) == 0:
        return Coverage(len(stamps), len(stamps), stamps[0] * 1e-9, stamps[-1] * 1e-9, (), sim_steps is not None)
    values, counts = np.unique(spacing, return_counts=True)
    dt = int(values[np.argmax(counts)])
    last_k = int(round(states[-1] / dt))
    if sim_steps is not None:
        last_k = max(last_k, sim_steps)
    have = set(int(round(s / dt)) for s in stamps if s % dt == 0 or abs(s / dt - round(s / dt)) < 1e-6)
    missing, start = [], None
    for k in range(last_k + 1):
        if k not in have and start is None:
            start = k
        if k in have and start is not None:
            missing.append((start * dt * 1e-9, (k - 1) * dt * 1e-9))
            start = None
    if start is not None:
        missing.append((start * dt * 1e-9, last_k * dt * 1e-9))
    return Coverage(len(stamps), last_k + 1, stamps[0] * 1e-9, stamps[-1] * 1e-9, tuple(missing),
                    sim_steps is not None)


def open_bag(bag: Path) -> BagReader:
    """The bag's reader; a missing bag or a folder without .mcap files is an EvaluationError."""
    try:
        return BagReader(bag)
    except BagError as exc:
        raise EvaluationError(str(exc)) from None


def _mcap_file(bag: Path) -> Path:
    """The bag's first .mcap file (the one the report lists with its sha256)."""
    return open_bag(Path(bag)).files[0]


def topics_by_type(reader: BagReader) -> dict[str, list[str]]:
    """Message type -> the bag's topics of that type."""
    by_type: dict[str, list[str]] = {}
    for topic, type_name in reader.topics().items():
        by_type.setdefault(type_name, []).append(topic)
    return by_type


def read_run(bag: Path, namespace: str | None = None, allow_partial: bool = False,
             allow_contaminated: bool = False) -> RunData:
    """The tracking series of one bag; the state and reference topics are found by type. A bag that
    misses samples of its run, or that ``finger bag repair`` recorded as having lost messages, is
    refused (EvaluationError) unless ``allow_partial``; its ``coverage`` says how much it holds.

    Only the run's own messages count: a keyed run's strangers are on side channels, never read;
    every message is checked as the controllers check it (what they refuse is left out); a state
    or diagnostics stamped more than the controllers' horizon past the last sample is a stranger's
    stray (left out: it cannot make a whole run partial); and a bag whose state, reference or
    command topic has two different messages for one stamp, or a second writer, is contaminated:
    refused unless ``allow_contaminated`` (then its name is marked CONTAMINATED)."""
    bag = Path(bag)
    reader = open_bag(bag)
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise EvaluationError(f"{bag}: no metadata.yaml: the recording did not close (killed?); "
                              f"repair it with `finger bag repair {bag}`")
    states, refs, commands = {}, {}, {}
    seen: dict[str, dict[int, set]] = {}
    ignored: dict[str, int] = {}
    config, steps_at = {}, []
    marks = marks_of(reader.custom_data())
    kept = reader.kept()
    lost = f"{bag}: a partial run: {kept.describe()}; " if kept is not None and kept.partial else ""
    try:
        by_type = {t: [n for n in names if not is_side_channel(n)] for t, names in topics_by_type(reader).items()}
        state_topic = _pick(bag, by_type.get(STATE_TYPE, []), "state", namespace)
        ref_topic = _pick(bag, by_type.get(REFERENCE_TYPE, []), "reference", namespace)
        loop_ns = state_topic.rsplit("/", 1)[0]
        cmd_topics = [t for t in by_type.get(PRESSURE_TYPE, []) if t.rsplit("/", 1)[0].startswith(loop_ns)]
        for name, data in reader.metadata():
            if name == "finger_run":
                config = yaml.safe_load(data.get("config", "{}")) or {}
        diagnostics = list(by_type.get(DIAGNOSTICS_TYPE, []))
        for item in reader.messages([state_topic, ref_topic] + cmd_topics + diagnostics, decode=True):
            msg = item.message
            if item.topic in diagnostics:
                found = _sim_status_of(msg, state_topic)
                if found is not None:
                    steps_at.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, *found))
                continue
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            value = _checked(item.topic, msg, stamp, state_topic, ref_topic)
            if value is None:
                ignored["invalid"] = ignored.get("invalid", 0) + 1
                continue
            seen.setdefault(item.topic, {}).setdefault(stamp, set()).add(value)
            if item.topic == state_topic:
                states.setdefault(stamp, (value[0], value[2]))
            elif item.topic == ref_topic:
                refs.setdefault(stamp, value[0])
            else:
                commands.setdefault(stamp, value)
    except EvaluationError as exc:
        if lost:  # nothing of a topic survived the repair
            raise EvaluationError(lost + str(exc).removeprefix(f"{bag}: ")) from None
        raise
    except (OSError, ValueError, KeyError, IndexError) as exc:  # a BagError is a ValueError
        raise EvaluationError(f"{bag}: cannot read the bag ({type(exc).__name__}: {exc}); if the recorder was "
                              f"killed, repair it with `finger bag repair {bag}`") from None
    stamps = sorted(s for s in states if s in refs)
    if not stamps:
        raise EvaluationError(f"{lost or f'{bag}: '}{len(states)} states and {len(refs)} references, none with a common stamp")
    # a stamp far past the run's last sample is no simulator's step (the controllers refuse it too)
    end = stamps[-1] + HORIZON_NS
    strays = [s for s in states if s > end]
    for s in strays:
        del states[s]
        seen[state_topic].pop(s, None)
    if strays:
        ignored["stray"] = len(strays)
    steps = [n for at, n, _ in steps_at if at <= end]
    sim_steps = max(steps) if steps else None
    timeouts = max([held for at, _, held in steps_at if at <= end], default=0)  # a running count
    why = contamination(seen, {} if marks.authenticated else marks.writers)
    if why and not allow_contaminated:
        raise EvaluationError(f"{bag}: contaminated: {why}: its figure would not be the run's own "
                              f"(--allow-contaminated evaluates it anyway, marked CONTAMINATED)")
    covered = coverage(stamps, states, sim_steps)
    if lost:  # the states the bag held before it was cut bound the run
        covered = replace(covered, expected=max(covered.expected, kept.of_topic(state_topic) or 0),
                          repaired=kept.describe())
    if not covered.complete and not allow_partial:
        raise EvaluationError(f"{bag}: a partial run: {covered.describe()}; its Table 5.1 figure would not be the "
                              f"run's (--allow-partial evaluates it anyway, marked PARTIAL)")
    applied = np.array([states[s][1] for s in stamps])
    name = bag.name if bag.is_dir() else bag.stem
    if not covered.complete:
        name += f" ({covered.mark()})"
    if why:
        name += " (CONTAMINATED)"
    return RunData(name=name, t=np.array(stamps, float) * 1e-9,
                   theta=np.array([states[s][0] for s in stamps]), theta_ref=np.array([refs[s] for s in stamps]),
                   pressure=np.append(applied[1:], applied[-1]), config=config, coverage=covered,
                   contamination=why, authenticated=marks.authenticated, ignored=ignored, timeouts=timeouts)


def _checked(topic: str, msg, stamp: int, state_topic: str, ref_topic: str):
    """The values of a message as the controllers (and the simulator, for a command) check them,
    or None for one they refuse: a state (theta, velocity, effort), a reference (its preview), a
    command (its pressure,)."""
    try:
        if topic == state_topic:
            if list(msg.name) != [JOINT] or len(msg.position) != 1 or state_problem(stamp, float(msg.position[0])):
                return None
            effort = float(msg.effort[0]) if len(msg.effort) else np.nan
            velocity = float(msg.velocity[0]) if len(msg.velocity) else np.nan
            return float(msg.position[0]), velocity, effort
        if topic == ref_topic:
            if list(msg.joint_names) != [JOINT] or len(msg.points) > 1000:
                return None
            preview = tuple(float(p.positions[0]) for p in msg.points if len(p.positions))
            if len(preview) != len(msg.points) or reference_problem(stamp, list(preview)):
                return None
            return preview
        pressure = float(msg.fluid_pressure)
        return (pressure,) if np.isfinite(pressure) and pressure >= 0 else None
    except (AttributeError, TypeError, ValueError):
        return None


def _sim_status_of(msg, state_topic: str) -> tuple[int, int] | None:
    """(the step count, the timeouts so far) in a diagnostics array from the simulator of
    ``state_topic``'s namespace; the timeouts are 0 where the simulator does not report them."""
    namespace = state_topic.rsplit("/", 1)[0]
    for status in msg.status:
        values = {kv.key: kv.value for kv in status.values}
        if "step" in values and "sim_time" in values and status.name.rsplit("/", 1)[0] == namespace:
            try:
                return int(values["step"]), int(values.get("timeouts", "0"))
            except ValueError:
                return None
    return None


def _pick(bag, topics, what, namespace):
    if namespace is not None:
        topics = [t for t in topics if t.startswith(namespace.rstrip("/") + "/")]
    if not topics:
        raise EvaluationError(f"{bag}: no {what} topic (of type {STATE_TYPE if what == 'state' else REFERENCE_TYPE})"
                              f"{' in ' + namespace if namespace else ''}: not a finger bag?")
    if len(topics) > 1:
        raise EvaluationError(f"{bag}: several {what} topics ({', '.join(sorted(topics))}): choose with --namespace")
    return topics[0]


def evaluate(bags, out: Path | None = None, namespace: str | None = None, allow_partial: bool = False,
             allow_contaminated: bool = False) -> dict[str, dict]:
    """Metrics of each bag; with ``out``, also evaluation.md, evaluation.csv and the plots. A partial
    bag is refused unless ``allow_partial`` (then its row is marked PARTIAL in every output), a
    contaminated one unless ``allow_contaminated`` (marked CONTAMINATED)."""
    runs = [read_run(Path(b), namespace, allow_partial, allow_contaminated) for b in bags]
    names = _unique([r.name for r in runs])
    rows = {n: tracking_metrics(r.t, r.theta, r.theta_ref, r.pressure) for n, r in zip(names, runs)}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "evaluation.md").write_text("# Evaluation\n\n" + markdown_table(rows) + "\n")
        keys = [k for k, _ in COLUMNS]
        with open(out / "evaluation.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["run"] + keys)
            for n, m in rows.items():
                w.writerow([n] + [m.get(k, "") for k in keys])
        plot(runs, names, out / "evaluation.png")
    return rows


def _unique(names):
    seen, out = {}, []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n} ({seen[n]})")
    return out


def plot(runs, names, path: Path) -> None:
    """θ and θʳ, the error and the pressure of every run, overlaid."""
    tracking_plot(path, [Curve.of(r, n) for r, n in zip(runs, names)])
