"""The trainer's command line is generated from its settings dataclasses: nothing missing, nothing else."""
import argparse
import dataclasses
import subprocess
import sys

import pytest

from finger_common.settings import add_arguments, from_arguments
from trainer.arx import ArxSettings
from trainer.direct import DirectSettings
from trainer.lstm import LstmSettings
from trainer.rl import Settings


def parser_for(cls, skip=()):
    p = argparse.ArgumentParser()
    add_arguments(p, cls, skip)
    return p


@pytest.mark.parametrize("cls, skip", [(Settings, ("kind", "hyperparameters")), (LstmSettings, ()), (DirectSettings, ())])
def test_every_setting_is_an_option_with_its_default(cls, skip):
    args = parser_for(cls, skip).parse_args([])
    assert from_arguments(cls, args, **({"kind": "fmc"} if "kind" in skip else {})) == cls()
    options = {a.dest for a in parser_for(cls, skip)._actions} - {"help"}
    assert options == {f.name for f in dataclasses.fields(cls)} - set(skip)


def test_options_parse_to_the_settings_types():
    args = parser_for(Settings, ("kind", "hyperparameters")).parse_args(
        ["--memory-units", "6", "--increments", "-100", "0", "100", "--validation-seeds", "7", "8", "--plant", "linear"])
    s = from_arguments(Settings, args, kind="rl")
    assert (s.memory_units, s.increments, s.validation_seeds, s.plant, s.kind) == (6, (-100.0, 0.0, 100.0), (7, 8),
                                                                                  "linear", "rl")
    assert from_arguments(LstmSettings, parser_for(LstmSettings).parse_args(["--no-evaluate"])).evaluate is False


@pytest.mark.parametrize("argv, message", [
    (["fmc", "--episodes", "0"], "trainer: episodes must be in [1, 1e+06] episodes of 400 steps, got 0"),
    (["fmc", "--mesh-nodes", "3"], "trainer: setting 'mesh_nodes' = 3 is out of range: in [50, 200000]"),
    (["lstm", "--samples", "100"], "trainer lstm: samples must be in [800, 1e+08], got 100"),
    (["direct", "--evaluations", "1"], "trainer direct: evaluations must be in [2, 1e+06], got 1"),
    (["arx", "--na", "0"], "trainer arx: na must be in [1, 20], got 0"),
])
def test_a_bad_setting_is_one_line_and_exit_2(argv, message):
    done = subprocess.run([sys.executable, "-m", "trainer.cli", *argv], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1].startswith(message), done.stderr


def test_help_lists_the_memory_units_with_their_docstring():
    done = subprocess.run([sys.executable, "-m", "trainer.cli", "fmc", "--help"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and "--memory-units" in done.stdout
    assert "k, the FMC's past errors" in " ".join(done.stdout.split())


@pytest.mark.parametrize("cls", [Settings, DirectSettings, LstmSettings, ArxSettings], ids=lambda c: c.__name__)
def test_the_help_carries_no_measured_figures(cls):
    """What a default was measured to do, on which plant, is in the docstring and docs/training.md;
    in --help it would outlive the plant it was measured on (PI 0.70 deg was the earlier plant's)."""
    import re

    text = " ".join(parser_for(cls, skip=("kind", "hyperparameters")).format_help().split())
    assert "Measured" not in text and "measured" not in text
    assert not re.search(r"\d\.\d+ ?deg\b(?! ?\))", text), re.findall(r".{60}\d\.\d+ ?deg.{20}", text)


def test_help_text_stops_at_the_first_measured_sentence():
    from finger_common.settings import help_text

    assert help_text("k taps. Measured: 0.2 deg.") == "k taps."
    assert help_text("the F (a factor 3). Measured on X: 1 deg") == "the F (a factor 3)."
    assert help_text("unmeasured alone") == "unmeasured alone"
