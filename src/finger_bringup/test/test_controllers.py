"""The controller registry: what `finger run --controller` and the launch file offer, and adding one."""
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from finger_bringup.controllers import BUILT_IN, lookup, markdown_table, registry
from finger_bringup.evaluate import read_run
from finger_bringup.runs import describe_run
from finger_common.launcher import find_executable
from finger_common.paths import config_dir
from finger_common.registry import ControllerEntry, RegistryError

DOCS = Path(__file__).resolve().parents[3] / "docs" / "controllers.md"


@pytest.mark.parametrize("entry", registry().values(), ids=lambda e: e.name)
def test_every_registered_controller_has_its_executable_and_params_file(entry):
    assert find_executable(entry.package, entry.executable).is_file()
    if entry.params:
        assert (config_dir() / entry.params).is_file()


def test_the_docs_show_the_registry():
    """The shipped entries: a plug-in installed beside them must not make the docs stale."""
    assert markdown_table() in DOCS.read_text(), \
        "docs/controllers.md's table is stale: python -m finger_bringup.controllers prints it"


def test_an_unknown_controller_is_one_line_with_the_choices():
    with pytest.raises(RegistryError, match="unknown controller 'pid'; choose one of fmc, lstm_closed, lstm_open, "
                                            "oracle, pi, rl$"):
        lookup("pid", {e.name: e for e in BUILT_IN})
    with pytest.raises(RegistryError, match=f"choose one of {', '.join(sorted(registry()))}$"):
        lookup("pid")


def test_the_run_description_puts_the_chosen_controller_in_place_of_the_pi(tmp_path):
    weights = tmp_path / "w.yaml"
    weights.write_text("x")
    spec = describe_run(controller="fmc", controller_file=weights, steps=50, namespace="/f2", mode="realtime")
    assert spec.node_names == ["finger_sim", "reference_publisher", "fmc_controller"]
    assert spec.namespace == "/f2"
    assert {"weights_file": str(weights.resolve())} in spec.node("fmc_controller").parameters
    assert spec.node("fmc_controller").parameters[-1] == {"simulator_dt": 0.05, "simulator_p_max": 10e3}
    sim_params = {k: v for p in spec.node("finger_sim").parameters if isinstance(p, dict) for k, v in p.items()}
    assert sim_params["max_steps"] == 50 and sim_params["mode"] == "realtime"


def recipe(name: str) -> str:
    """The code block of docs/controllers.md's recipe that starts ``# name``: the test builds what the docs show."""
    blocks = re.findall(r"```python\n(# (\S+)\n.*?)```", DOCS.read_text(), flags=re.S)
    return {file: code for code, file in blocks}[name]


def pip_installed_plugin(tmp_path) -> tuple[Path, dict]:
    """The plug-in built and installed by pip into a prefix of its own (as a colcon workspace's or
    a second venv's), and the environment that sees it beside this one (as `source .venv/bin/activate`
    and a sourced workspace would); the shared .venv is untouched."""
    source, prefix = tmp_path / "hold_pkg", tmp_path / "prefix"
    source.mkdir()
    (source / "hold_controller.py").write_text(recipe("hold_controller.py"))
    (source / "setup.py").write_text(recipe("setup.py"))
    done = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                           "--no-build-isolation", "--disable-pip-version-check", "--prefix", str(prefix), str(source)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    return prefix, dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in [str(site), os.environ.get("PYTHONPATH")] if p),
                        PATH=os.pathsep.join([str(prefix / "bin"), os.environ["PATH"]]),
                        AMENT_PREFIX_PATH=os.pathsep.join([str(prefix), os.environ.get("AMENT_PREFIX_PATH") or sys.prefix]))


LAUNCH_LOOKUP = """
import sys
from ament_index_python.packages import get_package_prefix
from finger_bringup.controllers import registry
from finger_bringup.runs import describe_run
entry = registry()["hold"]
node = describe_run(controller="hold").node(entry.node)
print(get_package_prefix(node.package) + "/lib/" + node.package + "/" + node.executable)
"""


@pytest.mark.slow
def test_a_controller_pip_installed_from_one_file_and_one_entry_point_runs_everywhere(tmp_path):
    """finger run, the launch file's lookup (ament index, lib/<package>/<executable>, as launch_ros
    and ros2 run do) and the registry's own tests, with the plug-in installed beside the project."""
    prefix, env = pip_installed_plugin(tmp_path)
    shim = prefix / "lib" / "hold_controller" / "hold_controller"
    assert os.access(shim, os.X_OK) and (prefix / "share/ament_index/resource_index/packages/hold_controller").is_file()
    found = subprocess.run([sys.executable, "-c", LAUNCH_LOOKUP], capture_output=True, text=True, timeout=60, env=env)
    assert found.stdout.strip() == str(shim), found.stderr[-2000:]
    assert find_executable("hold_controller", "hold_controller", env) == shim, "finger run starts the same file"
    done = subprocess.run([sys.executable, "-m", "finger_bringup.cli", "run", "--controller", "hold",
                           "--plant", "linear", "--steps", "20", "--bags", str(tmp_path / "bags"),
                           "--out", str(tmp_path / "out"), "--timeout", "120"],
                          capture_output=True, text=True, timeout=240, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    run = read_run(tmp_path / "bags" / "hold_test")
    assert len(run.t) == 21 and np.all(run.pressure[1:] == 1000.0)
    # the quick tests of the modules that list the registry (the docs' table, the launch file's
    # choices, the run description, the CLI's one-line refusals): the others name the controller
    # they run, which a plug-in installed beside it does not change
    readers = [Path(__file__).with_name(f) for f in ("test_install.py", "test_one_line_errors.py")]
    suite = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "0", "-m", "not slow", "-p", "no:cacheprovider",
                            str(Path(__file__)), *map(str, readers), "-k", "not benchmark"],
                           capture_output=True, text=True, timeout=600, env=env, cwd=DOCS.parents[1])
    assert suite.returncode == 0, suite.stdout[-3000:]


def plugin_env(tmp_path, entry_points_txt):
    """A distribution's metadata alone (a dist-info with entry points), for a broken entry point."""
    site = tmp_path / "site"
    info = site / "hold_controller-0.1.dist-info"
    info.mkdir(parents=True)
    (site / "hold_controller.py").write_text(recipe("hold_controller.py"))
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: hold_controller\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(entry_points_txt))
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]))


def test_a_broken_entry_point_is_one_line(tmp_path):
    env = plugin_env(tmp_path, """
        [finger.controllers]
        hold = hold_controller:NO_SUCH_NAME
        """)
    done = subprocess.run([sys.executable, "-m", "finger_bringup.cli", "run", "--help"],
                          capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "finger: controller entry point 'hold' (hold_controller:NO_SUCH_NAME) cannot be loaded: "
        "AttributeError: module 'hold_controller' has no attribute 'NO_SUCH_NAME'"]


def test_an_entry_point_that_is_not_an_entry_is_refused(monkeypatch):
    class Point:
        name, value = "x", "pkg:thing"

        def load(self):
            return "not an entry"

    monkeypatch.setattr("finger_common.registry.entry_points", lambda group: [Point()])
    with pytest.raises(RegistryError, match="is a str, not a finger_common.registry.ControllerEntry"):
        registry()
    same = ControllerEntry("pi", "elsewhere", "pi", "pi")
    monkeypatch.setattr(Point, "load", lambda self: same)
    with pytest.raises(RegistryError, match="controller 'pi' of entry point pkg:thing is already registered"):
        registry()


def test_every_controller_is_told_the_simulators_dt_and_p_max():
    spec = describe_run(controller="pi", plant="linear")
    assert spec.node("pi_controller").parameters[-1] == {"simulator_dt": 0.05, "simulator_p_max": 25e3}
    told = spec.node("reference_publisher").parameters[-1]
    assert told["dt"] == 0.05, "the preview's spacing too"
    assert set(told) == {"dt", "reachable_min", "reachable_max"}, "and what the plant can hold (test_reach.py)"


def test_the_simulators_lockstep_timeout_is_a_run_choice_with_its_limits():
    """A study's evaluation on a loaded machine waits longer for each command than the interactive 1 s."""
    from finger_common.run_spec import RunSpecError

    spec = describe_run(controller="pi", plant="linear", lockstep_timeout=30.0)
    assert {"lockstep_timeout": 30.0} in spec.node(spec.ends_with).parameters
    with pytest.raises(RunSpecError, match=r"lockstep_timeout 7200 s: must be in \[0.001, 3600\] s"):
        describe_run(controller="pi", lockstep_timeout=7200.0)


def test_a_controller_file_made_for_another_plant_is_refused_with_one_line(tmp_path):
    """The shipped FMC was trained on the physical finger (p_max 10 kPa); the linear model has 25 kPa."""
    done = subprocess.run([sys.executable, "-m", "finger_bringup.cli", "run", "--controller", "fmc",
                           "--plant", "linear", "--steps", "5", "--bags", str(tmp_path / "bags"),
                           "--out", str(tmp_path / "out"), "--timeout", "60"],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode != 0
    assert ("default.yaml: p_max 10000 Pa differs from the simulator's limits.p_max 25000 Pa; "
            "use a controller made for this plant") in done.stderr, done.stderr[-3000:]


def test_the_plant_check_names_the_file_the_setting_and_both_values():
    from finger_common.ros.plant_check import mismatch

    assert mismatch("w.yaml", 0.05, 10e3, 0.05, 10e3) is None
    assert mismatch("w.yaml", 0.05, 10e3, 0.0, 0.0) is None, "0: a node started alone, nothing to check"
    assert mismatch("w.yaml", None, 10e3, 0.02, 10e3) is None, "a controller that does not know its dt"
    assert mismatch("w.yaml", 0.05, 10e3, 0.02, 10e3) == (
        "w.yaml: dt 0.05 s differs from the simulator's solver.dt 0.02 s; use a controller made for this plant")
