"""Evaluation from recorded bags (no rclpy): the paper's tracking errors, tables and plots.

    finger evaluate bags/pi_test [bags/other ...] [--out results/eval]

Each bag's state (tip angle, with the applied pressure as effort) and reference are matched
by stamp; the metrics are those of metrics.py, one row per bag, in Markdown and CSV; the
plots show theta and theta_r, the error and the pressure, one bag alone or several overlaid
(the paper's Fig. 5.6, 5.8, 5.10).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from finger_common.bag import BagError, BagReader

from .metrics import COLUMNS, markdown_table, tracking_metrics
from .plots import Curve, tracking_plot

STATE_TYPE = "sensor_msgs/msg/JointState"
REFERENCE_TYPE = "trajectory_msgs/msg/JointTrajectory"


class EvaluationError(ValueError):
    """A bag that cannot be evaluated; the message names the bag and what is wrong."""


@dataclass
class RunData:
    name: str
    t: np.ndarray
    theta: np.ndarray
    theta_ref: np.ndarray
    pressure: np.ndarray
    config: dict = field(default_factory=dict)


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


def read_run(bag: Path, namespace: str | None = None) -> RunData:
    """The tracking series of one bag; the state and reference topics are found by type."""
    bag = Path(bag)
    reader = open_bag(bag)
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise EvaluationError(f"{bag}: no metadata.yaml: the recording did not close (killed?); "
                              f"repair it with `finger bag repair {bag}`")
    states, refs = {}, {}
    config = {}
    try:
        by_type = topics_by_type(reader)
        state_topic = _pick(bag, by_type.get(STATE_TYPE, []), "state", namespace)
        ref_topic = _pick(bag, by_type.get(REFERENCE_TYPE, []), "reference", namespace)
        for name, data in reader.metadata():
            if name == "finger_run":
                config = yaml.safe_load(data.get("config", "{}")) or {}
        for item in reader.messages([state_topic, ref_topic], decode=True):
            msg = item.message
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if item.topic == state_topic:
                states[stamp] = (float(msg.position[0]), float(msg.effort[0]) if len(msg.effort) else np.nan)
            else:
                refs[stamp] = float(msg.points[0].positions[0])
    except EvaluationError:
        raise
    except (OSError, ValueError, KeyError, IndexError) as exc:  # a BagError is a ValueError
        raise EvaluationError(f"{bag}: cannot read the bag ({type(exc).__name__}: {exc}); if the recorder was "
                              f"killed, repair it with `finger bag repair {bag}`") from None
    stamps = sorted(s for s in states if s in refs)
    if not stamps:
        raise EvaluationError(f"{bag}: {len(states)} states and {len(refs)} references, none with a common stamp")
    applied = np.array([states[s][1] for s in stamps])
    return RunData(name=bag.name if bag.is_dir() else bag.stem, t=np.array(stamps, float) * 1e-9,
                   theta=np.array([states[s][0] for s in stamps]), theta_ref=np.array([refs[s] for s in stamps]),
                   pressure=np.append(applied[1:], applied[-1]), config=config)


def _pick(bag, topics, what, namespace):
    if namespace is not None:
        topics = [t for t in topics if t.startswith(namespace.rstrip("/") + "/")]
    if not topics:
        raise EvaluationError(f"{bag}: no {what} topic (of type {STATE_TYPE if what == 'state' else REFERENCE_TYPE})"
                              f"{' in ' + namespace if namespace else ''}: not a finger bag?")
    if len(topics) > 1:
        raise EvaluationError(f"{bag}: several {what} topics ({', '.join(sorted(topics))}): choose with --namespace")
    return topics[0]


def evaluate(bags, out: Path | None = None, namespace: str | None = None) -> dict[str, dict]:
    """Metrics of each bag; with ``out``, also evaluation.md, evaluation.csv and the plots."""
    runs = [read_run(Path(b), namespace) for b in bags]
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
