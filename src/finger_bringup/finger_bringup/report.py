"""The report of the paper's reproduction (no rclpy): Table 5.1 and Fig. 1.1, 5.3-5.10 from bags.

    write_report(out_dir, controllers, curves, meta, discussion="") -> out_dir / "report.md"

Every number of ours is recomputed here from the evaluation bag of each controller
(``evaluate.read_run`` + ``metrics.tracking_metrics``), never copied from a training log, and
each bag is listed with the sha256 of its .mcap file, so a reader can tell which recording
every number and curve came from. Only the reward curves and the training budgets (samples,
episodes, wall time) come from the caller, who read them from the training logs.

Written in ``out_dir``: ``report.md``, ``table_5_1.csv`` and ``fig_*.png``. A figure whose
controllers are all missing is skipped and the report says so; one missing some of them is
drawn with the others and says which are missing.
"""
from __future__ import annotations

import csv
import json
import math
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from finger_common.checksum import sha256_of

from .evaluate import EvaluationError, RunData, _mcap_file, read_run
from .metrics import tracking_metrics
from .plots import ANGLE, ERROR, Curve, new_figure, save, tracking_plot

TITLE = "Reproduction of “Memory-based Controllers for Efficient Data-driven Control of Soft Robots”"

# The floor, Table 5.1's rows in the paper's order, the FMC ceiling found without RL, then the
# plain RL controllers (the last two are not in the paper's table).
ROW_ORDER = ["oracle", "pi", "lstm_open", "lstm_closed", "fmc_sac", "fmc_dqn", "fmc_ddpg", "fmc_direct",
             "fmc_direct_cma", "rl_ddpg", "rl_dqn", "rl_sac"]

# One colour per controller across every figure, so a curve is recognisable from figure to figure.
COLOURS = {"pi": "tab:gray", "lstm_open": "tab:brown", "lstm_closed": "tab:purple", "fmc_sac": "tab:green",
           "fmc_dqn": "tab:orange", "fmc_ddpg": "tab:blue", "rl_ddpg": "tab:cyan", "rl_dqn": "tab:olive",
           "rl_sac": "tab:pink", "oracle": "black", "fmc_direct": "tab:red",
           "fmc_direct_cma": "darkred"}

CSV_COLUMNS = ["key", "controller", "paper_avg_error_deg", "avg_error_deg", "max_error_deg", "rms_error_deg",
               "avg_error_after_1s_deg", "samples_n_plus_1", "duration_s", "trajectory", "training_samples",
               "episodes", "training_wall_time_s", "algorithm", "bag", "mcap_sha256", "stress_avg_error_deg",
               "stress_max_error_deg", "stress_avg_error_after_1s_deg", "stress_bag", "stress_mcap_sha256",
               "pressure_step_rms_kpa", "samples_with_validation"]


class ReportError(ValueError):
    """A report that cannot be written; the one-line message names the controller and its bag."""


@dataclass(frozen=True)
class TrackingFigure:
    """One of the paper's tracking figures: which controllers, and whether it shows theta or the error."""
    file: str
    paper: str
    caption: str
    keys: tuple[str, ...]
    shows: str  # "tracking" (theta and theta_r) or "error" (theta - theta_r)


TRACKING_FIGURES = [
    TrackingFigure("fig_5_3.png", "Figure 5.3", "tracking results of the open-loop LSTM-based controller",
                   ("lstm_open",), "tracking"),
    TrackingFigure("fig_5_4.png", "Figure 5.4", "tracking error of the open-loop LSTM-based controller",
                   ("lstm_open",), "error"),
    TrackingFigure("fig_5_5.png", "Figure 5.5", "tracking results of the closed-loop LSTM-based controller",
                   ("lstm_closed",), "tracking"),
    TrackingFigure("fig_5_6.png", "Figure 5.6", "tracking errors of the closed-loop LSTM-based and the PI controller",
                   ("lstm_closed", "pi"), "error"),
    TrackingFigure("fig_5_7.png", "Figure 5.7", "tracking results of the FMCs trained with DDPG, DQN and SAC",
                   ("fmc_ddpg", "fmc_dqn", "fmc_sac"), "tracking"),
    TrackingFigure("fig_5_8.png", "Figure 5.8", "tracking errors of the FMCs trained with DDPG, DQN and SAC",
                   ("fmc_ddpg", "fmc_dqn", "fmc_sac"), "error"),
    TrackingFigure("fig_5_10.png", "Figure 5.10", "tracking errors of the closed-loop LSTM, the FMC-DDPG and the PI "
                   "controller", ("lstm_closed", "fmc_ddpg", "pi"), "error"),
]


@dataclass
class Evaluated:
    """A controller entry with what its bag says."""
    key: str
    label: str
    bag: Path
    mcap: Path
    sha256: str
    paper: float | None
    training: dict
    run: RunData
    metrics: dict
    trajectory: str
    stress: "Evaluated | None" = None
    """The same controller on the stress reference, if its bag was given (``stress_bag``)."""


def write_report(out_dir: Path, controllers: list[dict], curves: dict, meta: dict, discussion: str = "") -> Path:
    """Evaluate every controller's bag, draw the figures and write report.md; returns its path.

    ``discussion`` is the caller's text for the section "Differences from the paper"; without
    it the section holds a marked placeholder, so a missing discussion is visible, not silent.
    """
    out_dir = Path(out_dir)
    evaluated = _in_paper_order([_evaluate(c) for c in controllers])
    _check_unique_keys(evaluated)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_csv(out_dir / "table_5_1.csv", evaluated)
    by_key = {e.key: e for e in evaluated}
    fig_1_1, fig_5_9 = _reward_figures(out_dir, curves)
    tracking = [_tracking_figure(out_dir, f, by_key) for f in TRACKING_FIGURES]
    figure_sections = [fig_1_1, *tracking[:-1], fig_5_9, tracking[-1]]  # the paper's order: 1.1, 5.3-5.8, 5.9, 5.10
    text = "\n".join([f"# {TITLE}", "", _provenance(meta), _table_section(evaluated), _training_section(evaluated),
                      "## Figures", "", *figure_sections, _bags_section(evaluated),
                      _discussion_section(discussion)])
    path = out_dir / "report.md"
    path.write_text(text.rstrip() + "\n")
    return path


# ------------------------------------------------------------------------------------ evaluation

def _evaluate(controller: dict) -> Evaluated:
    key, label = controller.get("key"), controller.get("label") or controller.get("key")
    if not key or controller.get("bag") is None:
        raise ReportError(f"controller entry {controller!r}: needs a 'key' and a 'bag'")
    bag = Path(controller["bag"])
    try:
        run = read_run(bag)
        mcap = _mcap_file(bag)
        sha256 = sha256_of(mcap, limit=1 << 62)  # a bag: any size
    except EvaluationError as exc:
        reason = str(exc).removeprefix(f"{bag}: ")
        raise ReportError(_one_line(f"controller {key} ({label}): bag {bag}: {reason}")) from None
    except Exception as exc:  # whatever a foreign file makes the readers raise: still name the bag
        raise ReportError(_one_line(f"controller {key} ({label}): bag {bag}: cannot read it "
                                    f"({type(exc).__name__}: {exc})")) from None
    paper = controller.get("paper")
    stress = None
    if controller.get("stress_bag") is not None:
        stress = _evaluate(dict(key=key, label=f"{label} (stress)", bag=controller["stress_bag"]))
    return Evaluated(key=key, label=label, bag=bag, mcap=mcap, sha256=sha256,
                     paper=None if paper is None else float(paper), training=dict(controller.get("training") or {}),
                     run=run, metrics=tracking_metrics(run.t, run.theta, run.theta_ref, run.pressure),
                     trajectory=_trajectory_of(run.config), stress=stress)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _trajectory_of(config: dict) -> str:
    """The reference publisher's ``trajectory`` parameter recorded in the bag's run config.

    Parameter files come first and inline overrides after, as the launcher passes them, so the
    last value found wins. "unknown" for a bag recorded without a run config.
    """
    found = "unknown"
    for node in config.get("nodes") or []:
        if node.get("executable") != "reference_publisher":
            continue
        for entry in node.get("parameters") or []:
            for value in _trajectory_values(entry):
                found = value if isinstance(value, str) else json.dumps(value)
    return found


def _trajectory_values(entry) -> list:
    """``trajectory`` values of one parameter entry: an inline override or a parameter file's text."""
    if not isinstance(entry, dict):
        return []
    if "content" not in entry:
        return [entry["trajectory"]] if "trajectory" in entry else []
    try:
        params = yaml.safe_load(entry["content"])
    except yaml.YAMLError:
        return []
    sections = params.values() if isinstance(params, dict) else []
    return [section["ros__parameters"]["trajectory"] for section in sections
            if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict)
            and "trajectory" in section["ros__parameters"]]


def _in_paper_order(evaluated: list[Evaluated]) -> list[Evaluated]:
    rank = {k: i for i, k in enumerate(ROW_ORDER)}
    return sorted(evaluated, key=lambda e: rank.get(e.key, len(ROW_ORDER)))  # stable: unknown keys keep their order


def _check_unique_keys(evaluated: list[Evaluated]) -> None:
    seen = set()
    for e in evaluated:
        if e.key in seen:
            raise ReportError(f"controller {e.key} ({e.label}): bag {e.bag}: the key {e.key!r} is given twice")
        seen.add(e.key)


# ------------------------------------------------------------------------------------ text

def _deg(value: float | None) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.5f}"


def _kpa(value: float | None) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.3f}"


def _count(value) -> str:
    if value is None or value == "":
        return "—"
    try:
        return f"{int(value)}"
    except (TypeError, ValueError):
        return str(value)


def _seconds(value) -> str:
    if value is None or value == "":
        return "—"
    try:
        return f"{float(value):.1f}"
    except (TypeError, ValueError):
        return str(value)


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _provenance(meta: dict) -> str:
    lines = ["## Provenance", ""]
    for name, value in (meta or {}).items():
        if name == "invocations" and isinstance(value, list) and all(isinstance(v, dict) for v in value):
            lines.append(f"- **invocations** (each that trained or evaluated part of this study, "
                         f"{sum(float(v.get('wall_time_s') or 0) for v in value):.0f} s in all):")
            lines += [f"  - `{v.get('command')}`: {v.get('started') or '?'} to {v.get('date')}, "
                      f"{v.get('wall_time_s')} s, commit `{v.get('git_commit')}`" for v in value]
            continue
        if name in ("command", "command_line", "argv") and isinstance(value, (list, tuple)):
            shown = f"`{shlex.join(str(v) for v in value)}`"
        elif isinstance(value, (dict, list, tuple)):
            shown = f"`{json.dumps(value, default=str)}`"
        else:
            shown = f"`{value}`" if name in ("command", "command_line", "git_commit", "commit") else str(value)
        lines.append(f"- **{name}**: {shown}")
    if len(lines) == 2:
        lines.append("- (no provenance given)")
    lines.append("- every number of ours below is recomputed from the bags listed under “Bags” by "
                 "`finger_bringup.report` (`evaluate.read_run`, `metrics.tracking_metrics`)")
    return "\n".join(lines) + "\n"


def _table_section(evaluated: list[Evaluated]) -> str:
    stress = any(e.stress is not None for e in evaluated)
    head = "| Controller | paper avg error [deg] | ours avg error [deg] | ours max error [deg] | "
    rule = "|---|---:|---:|---:|"
    if stress:
        head += "ours avg after 1 s [deg] | stress: avg error [deg] | stress: after 1 s [deg] | stress: max [deg] | "
        rule += "---:|---:|---:|---:|"
    sentence = _test_set_sentence(evaluated)
    if stress:
        sentence += (" The stress columns are the same controllers on the `stress` reference, whose two fast "
                     "steps and start no pressure can follow (the oracle's row shows what is left there).")
    lines = ["## Table 5.1", "", sentence, "",
             head + "training samples | samples with validation | episodes | training wall time [s] | "
             "ours RMS pressure step [kPa] |",
             rule + "---:|---:|---:|---:|---:|"]
    for e in evaluated:
        t = e.training
        row = f"| {_cell(e.label)} | {_deg(e.paper)} | {_deg(e.metrics['mean_abs_deg'])} | {_deg(e.metrics['max_abs_deg'])} | "
        if stress:
            m = e.stress.metrics if e.stress is not None else {}
            row += (f"{_deg(e.metrics['mean_abs_after_1s_deg'])} | {_deg(m.get('mean_abs_deg'))} | "
                    f"{_deg(m.get('mean_abs_after_1s_deg'))} | {_deg(m.get('max_abs_deg'))} | ")
        lines.append(row + f"{_count(t.get('samples'))} | {_count(samples_with_validation(t))} | {_count(t.get('episodes'))} | "
                     f"{_seconds(t.get('wall_time_s'))} | "
                     f"{_kpa(e.metrics.get('pressure_step_rms_kpa'))} |")
    if not evaluated:
        lines.append("| (no controllers) | | | | | | |")
    held = [f"{x.label} ({x.run.timeouts})" for e in evaluated for x in (e, e.stress) if x is not None and x.run.timeouts]
    if held:
        lines += ["", "**Warning: in these runs the simulator gave up waiting for commands (how many times) and "
                  "held the last pressure, so their figures are not the controllers' alone**: " + ", ".join(held) + "."]
    lines += ["", "“—”: the paper does not list the row (plain RL controllers) or nothing was trained. "
              "Samples with validation also count every plant step the selection ran up to the kept controller "
              "(the PI's grid and the direct FMC learn from validation runs alone). "
              "The RMS pressure step (the RMS change of the command per step, on `test`) shows a loop that "
              "rings: the paper reports error only. "
              "All columns, with the RMS error and the error after the first second, are in "
              "[table_5_1.csv](table_5_1.csv).", ""]
    return "\n".join(lines)


def samples_with_validation(training: dict):
    """The samples up to the kept controller with every validation sample counted (a training that
    records none validated on nothing but its samples)."""
    return training.get("samples_with_validation", training.get("samples"))


def _test_set_sentence(evaluated: list[Evaluated]) -> str:
    """Which trajectory and how many samples the averages are over; a mismatch between rows is flagged."""
    sentence = ("Average error e(θ) = 1/(N+1) Σₜ |θₜ − θʳₜ| as in the paper, in degrees, and the maximum of "
                "|θₜ − θʳₜ|, over the samples of each evaluation bag where state and reference share a stamp")
    if not evaluated:
        return sentence + "."
    trajectories = sorted({e.trajectory for e in evaluated})
    counts = sorted({int(e.metrics["samples"]) for e in evaluated})
    durations = sorted({round(e.metrics["duration_s"], 6) for e in evaluated})
    if len(trajectories) == 1 and len(counts) == 1:
        sentence += (f": test trajectory `{trajectories[0]}`, N+1 = {counts[0]} samples "
                     f"over {durations[0]:g} s for every row.")
    else:
        per_row = "; ".join(f"{e.label}: `{e.trajectory}`, N+1 = {int(e.metrics['samples'])}" for e in evaluated)
        sentence += (f". **Warning: the rows were not evaluated on the same samples, so they do not compare "
                     f"directly** ({per_row}).")
    return sentence


def _training_section(evaluated: list[Evaluated]) -> str:
    lines = ["## Training", ""]
    for e in evaluated:
        t = e.training
        if not t:
            lines.append(f"- **{e.label}**: nothing trained")
            continue
        episodes = _count(t.get("episodes"))
        parts = [f"algorithm {t['algorithm']}" if t.get("algorithm") else None,
                 f"{_count(t.get('samples'))} samples" if t.get("samples") is not None else None,
                 f"{episodes} episode{'' if episodes == '1' else 's'}" if t.get("episodes") is not None else None,
                 f"{_seconds(t.get('wall_time_s'))} s wall time" if t.get("wall_time_s") is not None else None]
        line = f"- **{e.label}**: " + ", ".join(p for p in parts if p)
        if t.get("note"):
            line += f" ({t['note']})"
        lines.append(line)
    if len(lines) == 2:
        lines.append("- (no controllers)")
    return "\n".join(lines) + "\n"


def _bags_section(evaluated: list[Evaluated]) -> str:
    lines = ["## Bags", "", "The evaluation bag of each row, and the sha256 of the .mcap file its numbers were read "
             "from (check with `sha256sum`).", "",
             "| Controller | bag | .mcap file | sha256 |", "|---|---|---|---|"]
    for e in evaluated:
        lines.append(f"| {_cell(e.label)} | `{e.bag}` | `{e.mcap.name}` | `{e.sha256}` |")
        if e.stress is not None:
            s = e.stress
            lines.append(f"| {_cell(s.label)} | `{s.bag}` | `{s.mcap.name}` | `{s.sha256}` |")
    return "\n".join(lines) + "\n"


def _discussion_section(discussion: str) -> str:
    body = discussion.strip() or ("<!-- DIFFERENCES FROM THE PAPER: to be written by the caller -->\n"
                                  "_No discussion was supplied with this report._")
    return f"## Differences from the paper\n\n{body}\n"


def _write_csv(path: Path, evaluated: list[Evaluated]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for e in evaluated:
            m, t = e.metrics, e.training
            w.writerow([e.key, e.label, "" if e.paper is None else repr(e.paper), repr(m["mean_abs_deg"]),
                        repr(m["max_abs_deg"]), repr(m["rms_deg"]), repr(m["mean_abs_after_1s_deg"]),
                        int(m["samples"]), repr(m["duration_s"]), e.trajectory, _blank(t.get("samples")),
                        _blank(t.get("episodes")), _blank(t.get("wall_time_s")), _blank(t.get("algorithm")),
                        str(e.bag), e.sha256, *_stress_cells(e.stress), _blank(m.get("pressure_step_rms_kpa")),
                        _blank(samples_with_validation(t))])


def _stress_cells(stress: "Evaluated | None") -> list[str]:
    if stress is None:
        return ["", "", "", "", ""]
    m = stress.metrics
    return [repr(m["mean_abs_deg"]), repr(m["max_abs_deg"]), repr(m["mean_abs_after_1s_deg"]), str(stress.bag),
            stress.sha256]


def _blank(value) -> str:
    return "" if value is None else str(value)


def _figure_markdown(file: str, number: str, caption: str) -> str:
    return f"![{number}]({file})\n\n*{number} of ours: {caption}.*\n"


def _skipped_markdown(file: str, number: str, why: str) -> str:
    return f"*{number} (`{file}`) skipped: {why}.*\n"


# ------------------------------------------------------------------------------------ figures

def _tracking_figure(out_dir: Path, spec: TrackingFigure, by_key: dict[str, Evaluated]) -> str:
    present = [by_key[k] for k in spec.keys if k in by_key]
    missing = [k for k in spec.keys if k not in by_key]
    number = spec.paper.replace("Figure", "Fig.")
    if not present:
        return _skipped_markdown(spec.file, number, f"no {', '.join(f'`{k}`' for k in missing)} controller "
                                 "in this report")
    if spec.shows == "tracking":
        curves = [Curve.of(e.run, e.label, COLOURS.get(e.key)) for e in present]
        tracking_plot(out_dir / spec.file, curves, (ANGLE,), angle_per_curve=True, from_zero=True,
                      height_per_row=3.0 if len(present) > 1 else 3.8)
    else:
        curves = [Curve.of(e.run, e.label, COLOURS.get(e.key), f"max |e| {e.metrics['max_abs_deg']:.3g}°, "
                           f"mean {e.metrics['mean_abs_deg']:.3g}°") for e in present]
        tracking_plot(out_dir / spec.file, curves, (ERROR,), from_zero=True, height_per_row=3.8)
    caption = f"{spec.caption}; corresponds to the paper's {spec.paper}"
    if missing:
        caption += f" (partial: no {', '.join(f'`{k}`' for k in missing)} controller in this report)"
    return _figure_markdown(spec.file, number, caption)


def _clean_curves(curves: dict) -> dict[str, np.ndarray]:
    """Labels as strings and values as float arrays; non-finite episodes are dropped when drawn."""
    return {str(label): np.asarray(list(values), float) for label, values in (curves or {}).items()}


def _reward_scale(curves: dict[str, np.ndarray]) -> str:
    """"log" (of the reward's magnitude) when all rewards are negative and span over two decades,
    as they do once a controller learns (r is proportional to e²); else "linear"."""
    values = np.concatenate([c[np.isfinite(c)] for c in curves.values()] or [np.array([])])
    if values.size and np.all(values < 0) and values.min() / values.max() > 100.0:
        return "log"
    return "linear"


def _negative_decades(ax) -> None:
    """Ticks at −10^k on a log axis of −reward, inverted: it reads as the reward itself, up is better."""
    from matplotlib import ticker

    ax.set_yscale("log")
    ax.invert_yaxis()
    ax.yaxis.set_major_locator(ticker.LogLocator(base=10.0))
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _pos: f"$-10^{{{round(math.log10(v))}}}$"))
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())


def _algorithm_colour(label: str) -> str | None:
    """FMC-DDPG and DDPG share a colour (solid and dashed in Fig. 5.9), as FMC-DDPG in Fig. 5.7-5.8."""
    for algorithm, key in (("DDPG", "fmc_ddpg"), ("DQN", "fmc_dqn"), ("SAC", "fmc_sac")):
        if algorithm in label.upper():
            return COLOURS[key]
    return None


def _reward_figure(path: Path, curves: dict[str, np.ndarray], dash_plain_rl: bool) -> str:
    fig, (ax,) = new_figure(1, 4.2)
    scale = _reward_scale(curves)
    for label, values in curves.items():
        episodes = np.arange(1, len(values) + 1)
        finite = np.isfinite(values)
        y = -values if scale == "log" else values
        dashed = dash_plain_rl and not label.startswith("FMC")
        ax.plot(episodes[finite], y[finite], "--" if dashed else "-", lw=1.1 if dashed else 1.4,
                color=_algorithm_colour(label), marker="o" if len(values) <= 30 else None, ms=3, label=label)
    if scale == "log":
        _negative_decades(ax)
        ax.set_ylabel("mean reward per step, log scale\n(r = −1000 (θ − θʳ)², θ in rad)")
    else:
        ax.set_ylabel("mean reward per step\n(r = −1000 (θ − θʳ)², θ in rad)")
    ax.set_xlabel("training episode")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best")
    save(fig, path)
    if scale == "log":
        return ("y axis: the mean reward on a logarithmic scale of its magnitude (ticks at −10^k, up is better), "
                "because the rewards span more than two decades")
    return "y axis: mean reward, linear"


def _reward_figures(out_dir: Path, curves: dict) -> tuple[str, str]:
    """The sections of Fig. 1.1 (plain RL alone) and Fig. 5.9 (FMCs against plain RL)."""
    cleaned = _clean_curves(curves)
    nonempty = {k: v for k, v in cleaned.items() if np.isfinite(v).any()}
    empty = sorted(set(cleaned) - set(nonempty))
    plain_rl = {k: v for k, v in nonempty.items() if not k.startswith("FMC")}
    fmcs = {k: v for k, v in nonempty.items() if k.startswith("FMC")}
    if plain_rl:
        axis = _reward_figure(out_dir / "fig_1_1.png", plain_rl, dash_plain_rl=False)
        fig_1_1 = _figure_markdown("fig_1_1.png", "Fig. 1.1",
                                   "mean reward per training episode of the plain RL controllers "
                                   f"({', '.join(plain_rl)}); {axis}; corresponds to the paper's Figure 1.1")
    else:
        fig_1_1 = _skipped_markdown("fig_1_1.png", "Fig. 1.1", "no reward curve of a plain RL controller")
    if fmcs:
        axis = _reward_figure(out_dir / "fig_5_9.png", {**fmcs, **plain_rl}, dash_plain_rl=True)
        note = "" if plain_rl else " (partial: no plain RL curve to compare with)"
        fig_5_9 = _figure_markdown("fig_5_9.png", "Fig. 5.9",
                                   "mean reward per training episode of the FMCs (solid) against the plain RL "
                                   f"controllers (dashed); {axis}; corresponds to the paper's Figure 5.9{note}")
    else:
        fig_5_9 = _skipped_markdown("fig_5_9.png", "Fig. 5.9", "no reward curve of an FMC")
    if empty:
        fig_5_9 += f"\n*Reward curves without a finite value, not drawn: {', '.join(empty)}.*\n"
    return fig_1_1, fig_5_9
