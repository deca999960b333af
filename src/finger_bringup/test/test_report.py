"""Tests of finger_bringup.report: Table 5.1, the CSV, the figures and the provenance from bags.

The committed reference bag stands in for several controllers; one synthetic bag with a known
constant error (written with BagWriter and rosbags' CDR serialiser) checks that each row's
numbers come from its own bag.
"""
from __future__ import annotations

import csv
import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from finger_common import bag as bagmod
from finger_bringup.evaluate import read_run
from finger_bringup.metrics import tracking_metrics
from finger_bringup.report import ReportError, write_report

REPO = Path(__file__).resolve().parents[3]
PI_BAG = REPO / "bags" / "pi_reference"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SYNTHETIC_ERROR_RAD = 0.01  # theta - theta_r at every sample of the synthetic bag

PAPER = [("pi", "PI Controller", 0.05369), ("lstm_open", "Open-loop LSTM-based", 2.02744),
         ("lstm_closed", "Closed-loop LSTM-based", 0.02454), ("fmc_sac", "FMC, SAC algorithm", 0.75345),
         ("fmc_dqn", "FMC, DQN algorithm", 0.25283), ("fmc_ddpg", "FMC, DDPG algorithm", 0.00154),
         ("rl_ddpg", "DDPG", None), ("rl_dqn", "DQN", None), ("rl_sac", "SAC", None)]
ALL_FIGURES = ["fig_1_1.png", "fig_5_3.png", "fig_5_4.png", "fig_5_5.png", "fig_5_6.png", "fig_5_7.png",
               "fig_5_8.png", "fig_5_9.png", "fig_5_10.png"]


def _write_synthetic_bag(path: Path, steps: int = 41, dt: float = 0.05) -> None:
    """State and reference on matching stamps, theta = theta_r + SYNTHETIC_ERROR_RAD."""
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    f = np.float64
    with bagmod.BagWriter(path) as w:
        w.add_topic("/finger/state", "sensor_msgs/msg/JointState")
        w.add_topic("/finger/reference", "trajectory_msgs/msg/JointTrajectory")
        for i in range(steps):
            ns = int(round(i * dt * 1e9))
            stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
            header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="finger_base")
            ref = 0.3 + 0.2 * np.sin(i * dt)
            point = T["trajectory_msgs/msg/JointTrajectoryPoint"](
                positions=np.array([ref], f), velocities=np.array([], f), accelerations=np.array([], f),
                effort=np.array([], f), time_from_start=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0))
            reference = T["trajectory_msgs/msg/JointTrajectory"](header=header, joint_names=["tip_angle"],
                                                                 points=[point])
            state = T["sensor_msgs/msg/JointState"](header=header, name=["tip_angle"],
                                                    position=np.array([ref + SYNTHETIC_ERROR_RAD], f),
                                                    velocity=np.array([0.0], f), effort=np.array([1000.0 * i], f))
            w.write("/finger/reference", bytes(store.serialize_cdr(reference, "trajectory_msgs/msg/JointTrajectory")),
                    ns, ns)
            w.write("/finger/state", bytes(store.serialize_cdr(state, "sensor_msgs/msg/JointState")), ns, ns)


def _controllers(bags: dict[str, Path]) -> list[dict]:
    """One entry per paper row, given in reverse so the report must reorder them."""
    out = []
    for key, label, paper in reversed(PAPER):
        training = {} if key == "pi" else dict(samples=400 * (len(key)), episodes=len(label), wall_time_s=12.5,
                                               algorithm=key.split("_")[-1].upper(), note=f"note of {key}")
        if key.startswith("fmc_"):  # an RL training's validation samples (an LSTM's: none recorded)
            training["samples_with_validation"] = 400 * len(key) + 2400
        out.append(dict(key=key, label=label, bag=bags.get(key, PI_BAG), paper=paper, training=training))
    return out


def _curves() -> dict[str, list[float]]:
    episodes = np.arange(1, 41)
    return {"FMC-DDPG": list(-300.0 * np.exp(-episodes / 4.0) - 1e-4), "FMC-DQN": list(-30.0 / episodes),
            "FMC-SAC": list(-10.0 / np.sqrt(episodes)), "DDPG": list(-200.0 + 0.0 * episodes),
            "DQN": list(-150.0 + 5.0 * np.sin(episodes)), "SAC": list(-250.0 + episodes)}


META = dict(run="test_run", command=["finger", "reproduce", "--quick"], seeds=[0, 1, 2], budget="quick",
            git_commit="0123abc", machine="test machine", date="2025-01-01")


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bags") / "fmc_ddpg_test"
    _write_synthetic_bag(path)
    return path


@pytest.fixture(scope="module")
def full_report(tmp_path_factory, synthetic_bag):
    out = tmp_path_factory.mktemp("report")
    path = write_report(out, _controllers({"fmc_ddpg": synthetic_bag}), _curves(), META,
                        discussion="Our finger is stiffer than the paper's.")
    return out, path, path.read_text()


def _table_rows(text: str) -> dict[str, list[str]]:
    section = text.split("## Table 5.1", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| Controller")]
    return {cells[0]: cells[1:] for cells in ([c.strip() for c in r.strip("|").split("|")] for r in rows)}


def _metrics(bag: Path) -> dict:
    run = read_run(bag)
    return tracking_metrics(run.t, run.theta, run.theta_ref, run.pressure)


def test_table_numbers_come_from_each_bag(full_report, synthetic_bag):
    _out, _path, text = full_report
    assert "| Controller | paper avg error [deg] | ours avg error [deg] | ours max error [deg] | training samples " \
           "| samples with validation | episodes | training wall time [s] | ours RMS pressure step [kPa] |" in text
    rows = _table_rows(text)
    assert list(rows) == [label for _, label, _ in PAPER]  # the paper's order, then the plain RL rows
    reference, synthetic = _metrics(PI_BAG), _metrics(synthetic_bag)
    assert synthetic["mean_abs_deg"] == pytest.approx(np.degrees(SYNTHETIC_ERROR_RAD))
    for key, label, paper in PAPER:
        m = synthetic if key == "fmc_ddpg" else reference
        paper_cell, avg, worst, samples, validated, episodes, wall, step = rows[label]
        if key == "pi":
            assert validated == "—"
        else:  # every validation sample counted where the training recorded them, else its samples alone
            assert validated == str(400 * len(key) + (2400 if key.startswith("fmc_") else 0))
        assert step == f"{m['pressure_step_rms_kpa']:.3f}"  # the command's RMS change per step, from the bag
        assert paper_cell == ("—" if paper is None else f"{paper:.5f}")
        assert avg == f"{m['mean_abs_deg']:.5f}" and worst == f"{m['max_abs_deg']:.5f}"
        if key == "pi":
            assert (samples, episodes, wall) == ("—", "—", "—")
        else:
            assert (samples, episodes, wall) == (str(400 * len(key)), str(len(label)), "12.5")


def test_report_states_test_set_provenance_and_bags(full_report, synthetic_bag):
    _out, _path, text = full_report
    assert text.startswith("# Reproduction")
    assert "## Provenance" in text and "`finger reproduce --quick`" in text and "0123abc" in text
    assert "test machine" in text and "[0, 1, 2]" in text
    # the two bags differ in sample count, which the report must flag rather than hide
    assert "N+1 = 101" in text and "N+1 = 41" in text and "not evaluated on the same samples" in text
    for bag in (PI_BAG, synthetic_bag):
        mcap = next(bag.glob("*.mcap"))
        assert f"`{bag}`" in text and hashlib.sha256(mcap.read_bytes()).hexdigest() in text
    assert "note of fmc_sac" in text
    assert text.rstrip().endswith("## Differences from the paper\n\nOur finger is stiffer than the paper's.")


def test_csv_holds_full_precision(full_report, synthetic_bag):
    out, _path, _text = full_report
    with open(out / "table_5_1.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["key"] for r in rows] == [k for k, _, _ in PAPER]
    reference = _metrics(PI_BAG)
    by_key = {r["key"]: r for r in rows}
    assert float(by_key["pi"]["avg_error_deg"]) == reference["mean_abs_deg"]
    assert float(by_key["pi"]["max_error_deg"]) == reference["max_abs_deg"]
    assert int(by_key["pi"]["samples_n_plus_1"]) == 101 and by_key["pi"]["trajectory"] == "test"
    assert float(by_key["fmc_ddpg"]["avg_error_deg"]) == pytest.approx(np.degrees(SYNTHETIC_ERROR_RAD))
    assert by_key["fmc_ddpg"]["bag"] == str(synthetic_bag) and by_key["fmc_ddpg"]["paper_avg_error_deg"] == "0.00154"
    assert by_key["rl_sac"]["paper_avg_error_deg"] == ""
    assert by_key["fmc_sac"]["samples_with_validation"] == str(400 * len("fmc_sac") + 2400)


def test_every_figure_is_a_png_embedded_with_its_paper_caption(full_report):
    out, _path, text = full_report
    for name in ALL_FIGURES:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC, name
        assert f"]({name})" in text, name
        number = name[4:-4].replace("_", ".")
        assert f"the paper's Figure {number}" in text, name
    assert "skipped" not in text
    assert "logarithmic scale" in text  # the synthetic rewards span decades: Fig. 5.9 chooses the log axis


def test_missing_controllers_skip_their_figures_with_a_note(tmp_path):
    controllers = [c for c in _controllers({}) if c["key"] in ("pi", "fmc_ddpg")]
    curves = {k: v for k, v in _curves().items() if k.startswith("FMC")}
    text = write_report(tmp_path, controllers, curves, {}).read_text()
    for name in ("fig_5_3.png", "fig_5_4.png", "fig_5_5.png", "fig_5_7.png", "fig_5_8.png", "fig_5_6.png",
                 "fig_5_10.png", "fig_5_9.png"):
        assert (tmp_path / name).is_file() == (name in ("fig_5_6.png", "fig_5_7.png", "fig_5_8.png", "fig_5_9.png",
                                                         "fig_5_10.png")), name
    assert not (tmp_path / "fig_1_1.png").exists()
    assert "*Fig. 5.3 (`fig_5_3.png`) skipped: no `lstm_open` controller in this report.*" in text
    assert "*Fig. 5.5 (`fig_5_5.png`) skipped: no `lstm_closed` controller" in text
    assert "Fig. 1.1 (`fig_1_1.png`) skipped" in text
    assert "partial: no `lstm_closed` controller" in text  # Fig. 5.6 and 5.10 drawn with the others
    assert "partial: no plain RL curve" in text
    assert list(_table_rows(text)) == ["PI Controller", "FMC, DDPG algorithm"]
    assert "<!-- DIFFERENCES FROM THE PAPER" in text  # the caller's place stays visible


def test_missing_bag_raises_naming_bag_and_controller(tmp_path):
    controllers = _controllers({"lstm_closed": tmp_path / "no_such_bag"})
    with pytest.raises(ReportError) as info:
        write_report(tmp_path / "out", controllers, {}, {})
    message = str(info.value)
    assert "\n" not in message and "no_such_bag" in message and "lstm_closed" in message
    assert isinstance(info.value, ValueError)


def test_unreadable_bag_raises_naming_bag_and_controller(tmp_path):
    broken = tmp_path / "broken"
    broken.mkdir()
    shutil.copy(PI_BAG / "metadata.yaml", broken / "metadata.yaml")
    (broken / "broken_0.mcap").write_bytes(b"not an mcap file at all")
    controllers = [dict(key="fmc_sac", label="FMC, SAC algorithm", bag=broken, paper=0.75345, training={})]
    with pytest.raises(ReportError) as info:
        write_report(tmp_path / "out", controllers, {}, {})
    message = str(info.value)
    assert "\n" not in message and str(broken) in message and "fmc_sac" in message
    assert not (tmp_path / "out" / "report.md").exists()  # nothing half-written


def test_stress_bags_add_their_columns_and_rows_of_bags(tmp_path, synthetic_bag):
    """A controller given a stress bag too: its stress figures in the table and the CSV, from that bag."""
    controllers = [dict(key="oracle", label="Feasibility oracle", bag=synthetic_bag, stress_bag=PI_BAG),
                   dict(key="pi", label="PI", bag=PI_BAG, paper=0.05369)]
    text = write_report(tmp_path, controllers, {}, META).read_text()
    rows = _table_rows(text)
    stress = _metrics(PI_BAG)
    assert rows["Feasibility oracle"][2:8] == [
        f"{_metrics(synthetic_bag)['max_abs_deg']:.5f}", f"{_metrics(synthetic_bag)['mean_abs_after_1s_deg']:.5f}",
        f"{stress['mean_abs_deg']:.5f}", f"{stress['mean_abs_after_1s_deg']:.5f}", f"{stress['max_abs_deg']:.5f}", "—"]
    assert rows["PI"][4:7] == ["—", "—", "—"]  # no stress bag given for it
    assert list(rows) == ["Feasibility oracle", "PI"]  # the floor first
    with (tmp_path / "table_5_1.csv").open() as f:
        by_key = {r["key"]: r for r in csv.DictReader(f)}
    assert float(by_key["oracle"]["stress_avg_error_deg"]) == stress["mean_abs_deg"]
    assert by_key["oracle"]["stress_bag"] == str(PI_BAG) and by_key["pi"]["stress_bag"] == ""
    assert "| Feasibility oracle (stress) |" in text.split("## Bags", 1)[1]


def test_a_row_whose_simulator_timed_out_is_flagged(tmp_path):
    """A run on a loaded machine whose simulator held the pressure: the report says which and how often."""
    from bag_helpers import with_timeouts

    held = with_timeouts(PI_BAG, tmp_path / "held", 2)
    controllers = [dict(key="oracle", label="Feasibility oracle", bag=PI_BAG, stress_bag=held),
                   dict(key="pi", label="PI", bag=PI_BAG, paper=0.05369)]
    text = write_report(tmp_path / "out", controllers, {}, META).read_text()
    assert "held the last pressure, so their figures are not the controllers' alone**: Feasibility oracle (stress) (2)." in text
    clean = write_report(tmp_path / "clean", controllers[1:], {}, META).read_text()
    assert "held the last pressure" not in clean
