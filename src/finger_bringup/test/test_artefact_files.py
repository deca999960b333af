"""Controller files are taken whole or not at all: a manifest over the metadata and the binaries
beside it (a missing, null or mistyped checksum refused in one line naming the file and the
field, a hand edit refused until `finger sign`), only regular files under a size limit (/dev/zero
refused at once), and weights whose output overflows refused at load."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from finger_common.files import TEXT_LIMIT
from fmc_controller.weights import WeightsFileError, load_weights, save_weights
from fmc_controller import FiniteMemoryController

SRC = Path(__file__).resolve().parents[2]
FMC = SRC / "fmc_controller" / "weights" / "default.yaml"
LSTM = SRC / "lstm_controller" / "models" / "default"
POLICY = SRC / "rl_controller" / "policies" / "ddpg"


def finger(*args, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "finger_bringup.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def one_line(error) -> str:
    text = str(error)
    assert "\n" not in text and "Traceback" not in text, text
    return text


def lstm_copy(tmp_path) -> Path:
    shutil.copytree(LSTM, tmp_path / "m")
    return tmp_path / "m"


def policy_copy(tmp_path) -> Path:
    shutil.copytree(POLICY, tmp_path / "p")
    return tmp_path / "p"


def load_lstm(folder):
    from lstm_controller.io import load_model
    return load_model(folder)


def load_rl(folder):
    from rl_controller.policy import load_policy
    return load_policy(folder)


def edit_json(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data, indent=2))


# ---- the FMC YAML -------------------------------------------------------------------------------

def trained_fmc(tmp_path) -> Path:
    c = FiniteMemoryController((-3e4, 1e4, 0.0), 0.0, "linear", 1.0, 1e4, provenance={"algorithm": "test"})
    return save_weights(tmp_path / "w.yaml", c, 0.05, {"algorithm": "test", "seed": 1, "date": "2026-12-23"})


def test_a_trainer_written_fmc_yaml_records_its_manifest_and_loads(tmp_path):
    path = trained_fmc(tmp_path)
    data = yaml.safe_load(path.read_text())
    assert set(data["manifest"]) == {"content", "files"} and len(data["manifest"]["content"]) == 64
    load_weights(path)


def test_a_hand_edited_fmc_yaml_is_refused_until_signed_on_purpose(tmp_path):
    path = trained_fmc(tmp_path)
    path.write_text("# tuned by hand\n" + path.read_text().replace("- -30000.0", "- -31000.0"))
    with pytest.raises(WeightsFileError) as err:
        load_weights(path)
    assert one_line(err.value) == (f"{path}: its content differs from the sha256 its manifest records: edited by hand "
                                   f"or damaged; if that is what you want, sign it on purpose: `finger sign {path}`")
    signed = finger("sign", path)
    assert signed.returncode == 0 and signed.stdout.startswith(f"signed {path}"), signed.stderr
    c, _ = load_weights(path)
    assert c.weights[0] == -31000.0 and path.read_text().startswith("# tuned by hand\n")  # the comment kept


def test_an_fmc_yaml_cut_inside_its_provenance_is_refused(tmp_path):
    path = trained_fmc(tmp_path)
    text = path.read_text()
    path.write_text(text[: text.index("seed: 1")])  # still valid YAML, the provenance and manifest gone
    with pytest.raises(WeightsFileError, match=r"no manifest .*`finger sign "):
        load_weights(path)


@pytest.mark.parametrize("manifest, field", [
    (None, "no manifest"), (5, "manifest must be a mapping"), ({"content": None, "files": {}}, "manifest.content"),
    ({"content": 12345, "files": {}}, "manifest.content"), ({"content": "abc", "files": {}}, "manifest.content"),
    ({"content": "0" * 64, "files": None}, "manifest.files"),
])
def test_a_missing_null_or_mistyped_fmc_manifest_is_one_line_naming_the_field(tmp_path, manifest, field):
    path = trained_fmc(tmp_path)
    data = yaml.safe_load(path.read_text())
    data["manifest"] = manifest
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(WeightsFileError) as err:
        load_weights(path)
    assert one_line(err.value).startswith(f"{path}: {field}")


@pytest.mark.parametrize("weight", [1e308, -1e308])
def test_fmc_weights_whose_output_overflows_are_refused_at_load(tmp_path, weight):
    """1e308 once loaded with a warning, then answered NaN at every step: a run crawling to its timeout."""
    path = trained_fmc(tmp_path)
    data = yaml.safe_load(path.read_text())
    data["weights"] = [weight, -weight, 0.0]
    from fmc_controller.weights import write_weights_data
    write_weights_data(path, data)  # signed: the overflow itself is refused, not the edit
    with pytest.raises(WeightsFileError) as err:
        load_weights(path)
    assert one_line(err.value).startswith(f"{path}: weights overflow: for an error of 12.57 rad on every tap")


def test_the_scale_of_a_linear_fmc_may_not_overflow_either(tmp_path):
    path = trained_fmc(tmp_path)
    data = yaml.safe_load(path.read_text())
    data.update(weights=[1e300, 0.0, 0.0], scale=1e10)
    from fmc_controller.weights import write_weights_data
    write_weights_data(path, data)
    with pytest.raises(WeightsFileError, match="scale overflow"):
        load_weights(path)


# ---- the LSTM and RL folders --------------------------------------------------------------------

def test_an_edited_model_json_or_policy_json_is_refused(tmp_path):
    from lstm_controller.io import ModelFileError
    from rl_controller.policy import PolicyFileError

    model = lstm_copy(tmp_path)
    edit_json(model / "model.json", lambda m: m["normalisation"].update(output_std=2000.0))
    with pytest.raises(ModelFileError, match=r"model.json': its content differs from the sha256 its manifest records"):
        load_lstm(model)
    policy = policy_copy(tmp_path)
    edit_json(policy / "policy.json", lambda m: m["action"].update(bound=9000.0))
    with pytest.raises(PolicyFileError, match=r"policy.json: its content differs .*`finger sign "):
        load_rl(policy)
    assert finger("sign", model).returncode == 0 and finger("sign", policy).returncode == 0
    assert load_lstm(model).metadata["p_max"] == 10e3 and load_rl(policy).action["bound"] == 9000.0


@pytest.mark.parametrize("kind", ["lstm", "rl"])
@pytest.mark.parametrize("value", ["remove", None, 123, "e5990e6f", ["a"]])
def test_a_missing_null_or_mistyped_binary_checksum_is_one_line_naming_the_file_and_field(tmp_path, kind, value):
    """A removed or null weights_sha256 once let a corrupted model.pt load; a number was a traceback."""
    folder, meta, binary = ((lstm_copy(tmp_path), "model.json", "model.pt") if kind == "lstm"
                            else (policy_copy(tmp_path), "policy.json", "policy.zip"))

    def edit(m):
        if value == "remove":
            del m["manifest"]["files"][binary]
        else:
            m["manifest"]["files"][binary] = value
    edit_json(folder / meta, edit)
    with pytest.raises(ValueError) as err:
        (load_lstm if kind == "lstm" else load_rl)(folder)
    text = one_line(err.value)
    assert meta in text and f"manifest.files.{binary} must be a sha256" in text


def test_an_unsigned_folder_is_refused_with_the_command_that_signs_it(tmp_path):
    from lstm_controller.io import ModelFileError

    model = lstm_copy(tmp_path)
    edit_json(model / "model.json", lambda m: m.pop("manifest"))
    with pytest.raises(ModelFileError, match=rf"no manifest .*`finger sign {model}`"):
        load_lstm(model)


def test_finger_sign_refuses_what_is_no_controller_file_in_one_line(tmp_path):
    (tmp_path / "x.yaml").write_text("schema: something/1\n")
    done = finger("sign", tmp_path / "x.yaml")
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        f"finger sign: {tmp_path / 'x.yaml'}: schema 'something/1' is none of fmc_weights/1, lstm_inverse_model/1, "
        "rl_policy/1: not a controller file to sign"]
    assert finger("sign", "/dev/zero").stderr.count("\n") == 1


# ---- only regular files under a size limit ------------------------------------------------------

def test_dev_zero_is_refused_at_once_wherever_a_file_is_named(tmp_path):
    from finger_common.run_spec import RunSpecError, load_run_spec
    from lstm_controller.io import ModelFileError
    from rl_controller.policy import PolicyFileError

    with pytest.raises(WeightsFileError) as err:
        load_weights("/dev/zero")
    assert one_line(err.value) == "/dev/zero: is a character device, not a regular file: refused as a weights file"
    model = lstm_copy(tmp_path)
    (model / "model.pt").unlink()
    (model / "model.pt").symlink_to("/dev/zero")
    with pytest.raises(ModelFileError, match="is a character device, not a regular file"):
        load_lstm(model)
    policy = policy_copy(tmp_path)
    (policy / "policy.json").unlink()
    (policy / "policy.json").symlink_to("/dev/zero")
    with pytest.raises(PolicyFileError, match="is a character device, not a regular file"):
        load_rl(policy)
    with pytest.raises(RunSpecError, match="is a character device"):
        load_run_spec("/dev/zero")
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    with pytest.raises(WeightsFileError, match="is a FIFO"):
        load_weights(fifo)  # an open() would wait for a writer forever


def test_finger_run_refuses_dev_zero_as_a_controller_file_or_run_description_in_one_line():
    for args in (("--controller", "fmc", "--controller-file", "/dev/zero"), ("--spec", "/dev/zero")):
        done = finger("run", *args, timeout=30)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert "/dev/zero" in done.stderr and "not a regular file" in done.stderr


def test_a_file_over_the_size_limit_is_refused_before_it_is_read(tmp_path):
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:
        f.truncate(TEXT_LIMIT + 1)  # sparse: no time or disk spent
    with pytest.raises(WeightsFileError) as err:
        load_weights(big)
    assert one_line(err.value) == f"{big}: {TEXT_LIMIT + 1} bytes, over the 16 MiB a weights file may have: refused"


@pytest.mark.parametrize("command", [("evaluate",), ("bag", "info"), ("bag", "repair"), ("play",)])
def test_dev_zero_named_as_a_bag_is_refused_at_once_in_one_line(command):
    done = finger(*command, "/dev/zero", timeout=30)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "/dev/zero: is a character device, not a regular file" in done.stderr
