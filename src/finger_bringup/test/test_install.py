"""The installation: `ros2 run` finds every executable, and the launch file names real configs."""
import importlib.util
import os
import sys
import types
from pathlib import Path

import pytest

from finger_bringup.controllers import registry
from finger_bringup.runs import describe_run, with_recorder
from finger_common.launcher import find_executable

EXECUTABLES = [("finger_sim", "finger_sim"), ("finger_sim", "reference_publisher"), ("finger_sim", "oracle_controller"),
               ("fmc_controller", "pi_controller"), ("rl_controller", "rl_controller"), ("finger_bringup", "finger")]
LAUNCH = Path(__file__).resolve().parents[1] / "launch" / "finger.launch.py"
ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("package, executable", EXECUTABLES)
def test_ros2_run_finds_the_executable_in_lib(package, executable):
    """`ros2 run PKG EXE` looks in <prefix>/lib/PKG/EXE; pip ignores setup.cfg, the shims provide it."""
    shim = Path(sys.prefix) / "lib" / package / executable
    assert shim.is_file() and os.access(shim, os.X_OK), f"{shim} missing: run scripts/bootstrap.sh"
    assert find_executable(package, executable) == shim
    assert (Path(sys.prefix) / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()


class Recorded:
    """Stands for a launch action: keeps what the launch file built it with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class Config:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


def load_launch_file(monkeypatch):
    """The launch file with `launch` and `launch_ros` stood in for (they are not in the pip install)."""
    modules = {"launch": dict(LaunchDescription=Recorded),
               "launch.actions": dict(DeclareLaunchArgument=Recorded, EmitEvent=Recorded, OpaqueFunction=Recorded,
                                      RegisterEventHandler=Recorded),
               "launch.event_handlers": dict(OnProcessExit=Recorded), "launch.events": dict(Shutdown=Recorded),
               "launch.substitutions": dict(LaunchConfiguration=Config), "launch_ros": {},
               "launch_ros.actions": dict(Node=Recorded)}
    for name, attrs in modules.items():
        monkeypatch.setitem(sys.modules, name, types.SimpleNamespace(**attrs))
    if not os.environ.get("AMENT_PREFIX_PATH"):  # as `source .venv/bin/activate` sets it for ros2 launch
        monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    spec = importlib.util.spec_from_file_location("finger_launch", LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_launch_file_offers_every_controller_and_refuses_others(monkeypatch):
    module = load_launch_file(monkeypatch)
    declared = {a.args[0]: a.kwargs for a in module.generate_launch_description().args[0][:-1]}
    assert set(declared) == {"controller", "controller_file", "trajectory", "max_steps", "record", "bag",
                             "namespace", "mode", "plant", "open"}
    assert declared["controller"]["choices"] == sorted(registry())
    assert declared["max_steps"]["default_value"] == "400"


def test_the_launch_file_starts_the_run_finger_run_describes(monkeypatch, tmp_path):
    module = load_launch_file(monkeypatch)
    args = {name: default for name, default, *_ in module.ARGUMENTS}
    args.update(controller="lstm_closed", max_steps="120", bag=str(tmp_path / "bag"), namespace="/f3")
    actions = module._nodes(args)
    nodes = [a for a in actions if isinstance(a, Recorded) and "package" in a.kwargs]
    expected = with_recorder(describe_run(controller="lstm_closed", steps=120, trajectory="test", namespace="/f3",
                                          mode="lockstep"), tmp_path / "bag", "zstd")
    assert [n.kwargs["name"] for n in nodes] == expected.node_names
    keys = set()
    for node, want in zip(nodes, expected.nodes):
        assert node.kwargs["package"] == want.package and node.kwargs["executable"] == want.executable
        assert node.kwargs["namespace"] == "/f3"
        got = [p for p in node.kwargs["parameters"] if not (isinstance(p, dict) and "run_config" in p)]
        *got, key = got  # the run's key, as finger run gives it: a file of mode 600
        assert list(key) == ["run_key_file"] and Path(key["run_key_file"]).stat().st_mode & 0o777 == 0o600
        keys.add(key["run_key_file"])
        assert got == [str(p) if isinstance(p, Path) else p for p in want.parameters if not
                       (isinstance(p, dict) and "run_config" in p)]
    assert len(actions) == 2 * len(nodes), "every node has its exit handler"
    assert len(keys) == 1, "one key for the whole run"


def test_the_launch_ends_with_the_simulator_and_fails_when_a_node_dies(monkeypatch):
    module = load_launch_file(monkeypatch)
    running, stopping = types.SimpleNamespace(is_shutdown=False), types.SimpleNamespace(is_shutdown=True)
    exited = lambda code: types.SimpleNamespace(returncode=code)  # noqa: E731
    [shutdown] = module._on_exit("finger_sim", "finger_sim")(exited(0), running)
    assert "finger_sim finished the run" in shutdown.kwargs["event"].kwargs["reason"]
    with pytest.raises(RuntimeError, match="node finger_sim exited with code 2"):
        module._on_exit("finger_sim", "finger_sim")(exited(2), running)
    with pytest.raises(RuntimeError, match="node pi_controller exited before finger_sim finished the run"):
        module._on_exit("pi_controller", "finger_sim")(exited(0), running)
    assert module._on_exit("pi_controller", "finger_sim")(exited(-2), stopping) is None
    with pytest.raises(ValueError, match="max_steps:='many': expected a whole number"):
        module._steps("many")


SCRIPTS = sorted(str(p.relative_to(ROOT)) for folder in ("benchmarks", "scripts") for p in (ROOT / folder).glob("*.py"))


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_benchmark_and_script_still_imports_what_it_uses(script):
    """They run outside the test suite; a module that moved must not leave them broken unseen."""
    import subprocess

    done = subprocess.run([sys.executable, str(ROOT / script), "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def test_ci_runs_the_test_command_of_the_readme():
    """CI runs what the README's "Tests" section tells a developer to run: the two cannot drift."""
    import re

    section = (ROOT / "README.md").read_text().split("\n## Tests\n", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"^\./scripts/bootstrap\.sh && .+$", section, flags=re.M)
    assert len(commands) == 1, commands
    assert commands[0] in (ROOT / ".ci" / "run").read_text().splitlines()


PACKAGES = sorted(p.parent.name for p in (ROOT / "src").glob("*/setup.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_the_packages_are_installed_editable_so_an_edit_is_live(package):
    """The bootstrap installs each package editable: its modules are the source tree's; the shims
    and share/ files, which pip copies (docs/layout.md, "Installed editable"), are still installed."""
    import importlib
    import importlib.metadata
    import json

    module = importlib.import_module(package)
    assert Path(module.__file__).resolve().is_relative_to(ROOT / "src" / package), \
        f"{package} imports from {module.__file__}, a copy: run scripts/bootstrap.sh"
    direct = json.loads(importlib.metadata.distribution(package).read_text("direct_url.json") or "{}")
    assert direct.get("dir_info", {}).get("editable") is True, f"{package} is not an editable install"
    assert (Path(sys.prefix) / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()


def test_the_readme_swap_recipe_points_the_simulator_at_the_second_controllers_own_output():
    from finger_common.run_spec import load_run_spec

    spec = load_run_spec(ROOT / "src" / "finger_bringup" / "config" / "run_swap.yaml")
    heard = spec.node("finger_sim").remappings["pressure_cmd"]
    assert spec.node("lstm_controller").remappings["pressure_cmd"] == heard == "lstm/pressure_cmd"
    assert "pressure_cmd" not in spec.node("pi_controller").remappings, "the first one answers on its own topic"
    assert "run_swap.yaml" in (ROOT / "README.md").read_text()
