"""A run that fails or is killed, at any point, leaves no process behind: `finger run`'s launcher
and the launch file's way of starting nodes (finger_common.parent_death), each failed at several
points. Every process of a case carries a tag in its environment; afterwards none may be alive."""
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from finger_common.parent_death import main as parent_death_main

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux only")

TAG = "FINGER_ORPHAN_TAG"
NODE = "import os, sys, time\nprint('up', flush=True)\ntime.sleep(60)\n"
CRASH = "import sys, time\ntime.sleep(0.3)\nsys.exit(3)\n"


def tagged(tag: str) -> list[int]:
    """Live (not zombie) processes whose environment holds TAG=tag."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if f"{TAG}={tag}".encode() not in (proc / "environ").read_bytes().split(b"\0"):
                continue
            stat = (proc / "stat").read_bytes()
        except OSError:
            continue
        if stat[stat.rfind(b")") + 2:].split()[0] not in (b"Z", b"X"):
            found.append(int(proc.name))
    return found


def none_left(tag: str, within: float = 5.0) -> list[int]:
    """The tagged processes still alive after `within` s (the wait only lets signals land)."""
    deadline = time.monotonic() + within
    while (left := tagged(tag)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


@pytest.fixture
def demo(tmp_path, monkeypatch):
    """lib/demo/{node,crash} under a prefix on AMENT_PREFIX_PATH, and a run description of them."""
    lib = tmp_path / "prefix" / "lib" / "demo"
    lib.mkdir(parents=True)
    for name, body in (("node", NODE), ("crash", CRASH)):
        (lib / name).write_text(f"#!{sys.executable}\n{body}")
        (lib / name).chmod(0o755)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))

    def spec(*executables, ends_with="a"):
        nodes = "\n".join(f"  - {{name: {chr(97 + i)}, package: {'demo' if exe != 'missing' else 'nopkg'}, "
                          f"executable: {exe}}}" for i, exe in enumerate(executables))
        path = tmp_path / f"run_{uuid.uuid4().hex[:6]}.yaml"
        path.write_text(f"run: {{name: orphans, ends_with: {ends_with}}}\nnodes:\n{nodes}\n")
        return path
    return spec


def launcher_process(spec_file: Path, tag: str) -> subprocess.Popen:
    code = (f"import sys; from finger_common.launcher import Launcher, LaunchError\n"
            f"try:\n    Launcher({str(spec_file)!r}).run(timeout=60)\n"
            f"except LaunchError as e:\n    print(e, file=sys.stderr); sys.exit(1)\n")
    return subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ, **{TAG: tag}),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("nodes, why", [
    (("node", "node", "missing"), "an executable not found: nothing may start"),
    (("node", "node", "crash"), "a node fails while the others run"),
    (("node", "crash", "node"), "a node in the middle fails"),
], ids=["missing", "last-crashes", "middle-crashes"])
def test_a_failed_finger_run_leaves_no_process(demo, nodes, why):
    tag = uuid.uuid4().hex
    proc = launcher_process(demo(*nodes), tag)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert none_left(tag) == [], why


@pytest.mark.parametrize("after", [0.0, 0.05, 0.2, 1.0])
def test_a_sigkilled_finger_run_leaves_no_process(demo, after):
    """Killed at several moments: while it imports, while it starts the nodes, once they run."""
    tag = uuid.uuid4().hex
    proc = launcher_process(demo("node", "node", "node"), tag)
    time.sleep(after)
    proc.kill()
    proc.wait()
    assert none_left(tag) == [], f"SIGKILL after {after} s"


LAUNCH_LIKE = """
import os, subprocess, sys, time
from finger_common.parent_death import prefix
nodes = [subprocess.Popen(prefix() + [exe]) for exe in sys.argv[1:]]   # as ros2 launch, with the launch file's prefix
print("started", flush=True)
for p in nodes:
    p.wait()
sys.exit(max(p.returncode for p in nodes))
"""


@pytest.mark.parametrize("after", [0.0, 0.1, 0.5, 1.5])
def test_nodes_started_the_launch_files_way_die_with_a_killed_launch(demo, tmp_path, after):
    """`ros2 launch` has no pre-exec hook and, failing, left nodes with parent PID 1 (issue 29): the
    launch file starts each through finger_common.parent_death, which dies with the launch."""
    tag = uuid.uuid4().hex
    lib = tmp_path / "prefix" / "lib" / "demo"
    proc = subprocess.Popen([sys.executable, "-c", LAUNCH_LIKE, str(lib / "node"), str(lib / "node")],
                            env=dict(os.environ, **{TAG: tag}), stdout=subprocess.DEVNULL)
    time.sleep(after)
    proc.kill()
    proc.wait()
    assert none_left(tag) == [], f"SIGKILL after {after} s"


def test_parent_death_runs_the_node_in_its_own_place_and_refuses_a_bad_command_line(capsys):
    done = subprocess.run([sys.executable, "-m", "finger_common.parent_death", str(os.getpid()), "SIGKILL", "--",
                           sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stdout.strip().isdigit()
    assert parent_death_main(["1", "SIGNOPE", "--", "x"]) == 2
    assert "usage: python -m finger_common.parent_death" in capsys.readouterr().err
    assert parent_death_main([str(os.getppid()), "SIGKILL", "--", "/no/such/node"]) == 127


def test_the_launch_file_starts_nothing_when_one_executable_is_missing(monkeypatch):
    """All nodes are looked up before any starts; a missing package is one line that says where
    its files come from."""
    from test_install import load_launch_file

    module = load_launch_file(monkeypatch)
    built = []
    monkeypatch.setattr(module, "Node", lambda **kw: built.append(kw))
    real = module.get_package_prefix

    def lookup(package):
        if package == "fmc_controller":
            raise module.PackageNotFoundError(package)
        return real(package)
    monkeypatch.setattr(module, "get_package_prefix", lookup)
    args = {name: default for name, default, *_ in module.ARGUMENTS}
    with pytest.raises(RuntimeError, match="package 'fmc_controller' not found in the ament index"):
        module._nodes(args)
    assert built == [], "no node may be started before all are found"
    monkeypatch.setattr(module, "get_package_prefix", real)
    module._nodes(dict(args, record="false"))
    assert [kw["prefix"].split()[-3:] for kw in built] == [[str(os.getpid()), "SIGKILL", "--"]] * 3


@pytest.mark.slow
def test_a_real_finger_run_refused_by_its_controller_leaves_no_node(tmp_path):
    """The simulator and reference publisher start, the FMC refuses its file (made for another plant)."""
    tag = uuid.uuid4().hex
    done = subprocess.run([sys.executable, "-m", "finger_bringup.cli", "run", "--controller", "fmc", "--plant", "linear",
                           "--steps", "5", "--bags", str(tmp_path / "bags"), "--out", str(tmp_path / "out"),
                           "--timeout", "60"], capture_output=True, text=True, timeout=180,
                          env=dict(os.environ, **{TAG: tag}))
    assert done.returncode != 0 and "differs from the simulator's" in done.stderr, done.stderr[-2000:]
    assert none_left(tag) == []
