"""A user's mistake on the command line or in a file is one line and a non-zero exit, never a traceback."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REFERENCE_BAG = Path(__file__).resolve().parents[3] / "bags" / "pi_reference"
POLICY = Path(__file__).resolve().parents[2] / "rl_controller" / "policies" / "ddpg"


def run(*args, module="finger_bringup.cli"):
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True, timeout=180)


def one_line(done) -> str:
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode != 0 and "Traceback" not in done.stderr, done.stderr[-2000:]
    return lines[-1]


def test_a_timeout_that_is_no_duration(tmp_path):
    assert one_line(run("run", "--timeout", "-1")).endswith("argument --timeout: '-1': must be a finite number of seconds > 0")


def test_evaluate_out_that_is_a_file(tmp_path):
    (tmp_path / "f").write_text("")
    assert one_line(run("evaluate", REFERENCE_BAG, "--out", tmp_path / "f")) == (
        f"finger evaluate: --out {tmp_path / 'f'} is a file; it names a folder for evaluation.{{md,csv,png}}")


def test_play_remap_without_its_arrow():
    assert one_line(run("play", REFERENCE_BAG, "--remap", "X")) == (
        "finger play: --remap 'X': expected FROM:=TO, e.g. /finger:=/replay")


def test_bag_info_reads_the_files_and_says_when_the_metadata_is_junk_or_the_file_is_cut(tmp_path):
    whole = run("bag", "info", REFERENCE_BAG)
    assert whole.returncode == 0 and "/finger/state: 101" in whole.stdout
    bag = tmp_path / "junk"
    shutil.copytree(REFERENCE_BAG, bag)
    (bag / "metadata.yaml").write_bytes(b"\x88\xff junk")
    junk = run("bag", "info", bag)
    assert junk.returncode == 1 and "metadata.yaml unreadable (not UTF-8 text (byte 0)" in junk.stdout
    assert "/finger/state: 101" in junk.stdout and "Traceback" not in junk.stderr
    cut = tmp_path / "cut"
    shutil.copytree(REFERENCE_BAG, cut)
    mcap = next(cut.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    half = run("bag", "info", cut)
    assert half.returncode == 1 and "damaged:" in half.stdout and "(metadata.yaml says 101)" in half.stdout


@pytest.mark.slow
def test_trainer_refuses_an_unknown_sb3_argument_and_a_name_outside_runs(tmp_path):
    assert one_line(run("fmc", "--set", "frobnicate=1", "--plant", "linear", "--out", tmp_path, module="trainer.cli")
                    ).startswith("trainer: --set frobnicate: not an argument of SB3's DDPG")
    assert one_line(run("fmc", "--name", "../../x", "--out", tmp_path, module="trainer.cli")).endswith(
        "argument --name: '../../x' is not a run name (letters, digits, '_', '.', '-'; it names a folder under --out)")


@pytest.mark.parametrize("p_max", [0, -1.0])
def test_a_policy_with_no_pressure_range_is_refused(tmp_path, p_max):
    from rl_controller.policy import PolicyFileError, load_policy

    folder = tmp_path / "p"
    shutil.copytree(POLICY, folder)
    meta = json.loads((folder / "policy.json").read_text())
    meta["p_max"] = p_max
    (folder / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyFileError, match=r"policy.json: p_max and dt must be > 0, got p_max"):
        load_policy(folder)


def flip(path: Path, at: int, count: int = 64) -> None:
    data = bytearray(path.read_bytes())
    for i in range(at, min(at + count, len(data))):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def test_a_model_pt_with_flipped_bytes_is_refused_by_its_checksum(tmp_path):
    """64 flipped bytes once loaded as another model (0.625 deg instead of 0.385)."""
    from lstm_controller import ModelFileError, load_model

    folder = tmp_path / "m"
    shutil.copytree(Path(__file__).resolve().parents[2] / "lstm_controller" / "models" / "default", folder)
    flip(folder / "model.pt", 2000)
    with pytest.raises(ModelFileError, match=r"model.pt': sha256 .* differs from the .* that model.json records"):
        load_model(folder)


def test_a_policy_zip_with_flipped_bytes_is_refused_by_its_checksum(tmp_path):
    from rl_controller.policy import PolicyFileError, load_policy

    folder = tmp_path / "p"
    shutil.copytree(POLICY, folder)
    flip(folder / "policy.zip", 3000)
    with pytest.raises(PolicyFileError, match=r"policy.zip: sha256 .* differs from the .* that policy.json records"):
        load_policy(folder)


def test_the_shipped_files_carry_a_manifest_that_matches_them():
    import json

    import yaml

    from finger_common.checksum import manifest_problem, sha256_of

    src = Path(__file__).resolve().parents[2]
    lstm = src / "lstm_controller" / "models" / "default"
    meta = json.loads((lstm / "model.json").read_text())
    assert meta["manifest"]["files"] == {"model.pt": sha256_of(lstm / "model.pt")}
    assert manifest_problem(meta, lstm / "model.json", ["model.pt"]) is None
    for folder in POLICY.parent.iterdir():
        meta = json.loads((folder / "policy.json").read_text())
        assert manifest_problem(meta, folder / "policy.json", ["policy.zip"]) is None, folder
    weights = sorted((src / "fmc_controller" / "weights").glob("*.yaml"))
    assert len(weights) == 4
    for path in weights:
        assert manifest_problem(yaml.safe_load(path.read_text()), path) is None, path


@pytest.mark.slow
def test_training_over_topics_without_a_simulator_is_one_line(tmp_path):
    done = run("fmc", "--backend", "topics", "--namespaces", "/nobody_here", "--plant", "linear", "--out", tmp_path,
               module="trainer.cli")
    assert done.returncode == 2
    assert one_line(done) == ("trainer: no finger_sim answering in /nobody_here within 10 s (no service "
                              "/nobody_here/finger_sim/get_parameters): is it running?")


def test_a_bad_controller_file_is_its_node_s_line_and_leaves_no_empty_bag(tmp_path):
    (tmp_path / "junk.yaml").write_text("junk: [")
    done = run("run", "--controller", "fmc", "--controller-file", tmp_path / "junk.yaml", "--plant", "linear",
               "--bags", tmp_path / "bags", "--out", tmp_path / "out", "--name", "junk")
    assert done.returncode == 1 and "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr
    assert "fmc_controller: " + str(tmp_path / "junk.yaml") + ": not valid YAML" in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("finger run: removed the empty bag")
    assert not (tmp_path / "bags" / "junk").exists()
