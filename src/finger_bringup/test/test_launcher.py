"""Run descriptions and the process launcher, with throwaway executables under a fake ament prefix.

The nodes here are small Python scripts (no ROS) placed at ``<prefix>/lib/<pkg>/<exe>``; those that
must be watched write their pid (and their children's) to the file named by their first argument.
"""
import io
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import yaml

from finger_common.launcher import (LaunchError, Launcher, Terminated, find_executable, node_command,
                                     params_files_for)
from finger_common.run_spec import NodeSpec, RunSpecError, load_run_spec, parse_run_spec

HEADER = """\
import os, signal, subprocess, sys, time

def write_pids(*pids):
    if len(sys.argv) < 2 or sys.argv[1] == "--ros-args":       # no pid file asked for
        return
    with open(sys.argv[1] + ".tmp", "w") as f:
        f.write(" ".join(str(p) for p in pids))
    os.replace(sys.argv[1] + ".tmp", sys.argv[1])
"""

SCRIPTS = {
    "ender": "print('sim: starting'); time.sleep(0.3); print('sim: done')",
    "sleeper": "write_pids(os.getpid()); print('sleeping', flush=True); time.sleep(60)",
    "crasher": "print('about to fail'); time.sleep(0.2); print('boom: bad gain', file=sys.stderr); sys.exit(3)",
    "quitter": "print('bye'); sys.exit(0)",
    "spawner": "child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
               "write_pids(os.getpid(), child.pid); time.sleep(60)",
    "deaf": "signal.signal(signal.SIGINT, signal.SIG_IGN)\nwrite_pids(os.getpid()); time.sleep(60)",
    "deafer": "signal.signal(signal.SIGINT, signal.SIG_IGN); signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
              "write_pids(os.getpid()); time.sleep(60)",
    "env": "print('GAIN=' + os.environ.get('FINGER_TEST_GAIN', '?'))",
}


@pytest.fixture
def prefix(tmp_path, monkeypatch):
    """A fake install prefix holding every script of SCRIPTS as lib/demo/<name>, on AMENT_PREFIX_PATH."""
    root = tmp_path / "prefix"
    (root / "lib" / "demo").mkdir(parents=True)
    for name, body in SCRIPTS.items():
        exe = root / "lib" / "demo" / name
        exe.write_text(f"#!{sys.executable}\n{HEADER}\n{body}\n")
        exe.chmod(0o755)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(root))
    monkeypatch.chdir(tmp_path)
    return root


def spec_of(tmp_path, *nodes, ends_with=None, **run):
    """A RunSpec of demo nodes given as (name, executable[, pid-file name])."""
    raw = []
    for name, exe, *pidfile in nodes:
        raw.append({"name": name, "package": "demo", "executable": exe,
                    "arguments": [str(tmp_path / pidfile[0])] if pidfile else []})
    data = {"run": {"name": "test", **run, **({"ends_with": ends_with} if ends_with else {})}, "nodes": raw}
    return parse_run_spec(data, tmp_path)


def pids_of(path, timeout=20.0):
    """The pids a child wrote (atomically: the file appears whole); the timeout only catches a hang."""
    deadline = time.monotonic() + timeout
    while True:
        text = path.read_text() if path.exists() else ""
        if text.split() and all(p.isdigit() for p in text.split()):
            return [int(p) for p in text.split()]
        assert time.monotonic() < deadline, f"{path.name} never held its pids (has {text!r})"
        time.sleep(0.01)


def gone(pid):
    """True once `pid` is dead. PID 1 of this machine does not reap orphans, so a zombie counts as dead."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_bytes()
    except OSError:
        return True
    return stat[stat.rfind(b")") + 2:].split()[0] in (b"Z", b"X")


# ------------------------------------------------------------------------------------------ run specs

def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return path


def test_spec_defaults_and_paths(tmp_path):
    write(tmp_path / "config" / "sim.yaml", "/**:\n  ros__parameters:\n    dt: 0.05\n")
    spec = load_run_spec(write(tmp_path / "run.yaml", """\
        run: {name: pi_default}
        nodes:
          - name: finger_sim
            package: finger_sim
            executable: finger_sim
            parameters: [config/sim.yaml, {mode: lockstep, max_steps: 400}]
            remappings: {pressure_cmd: pi/pressure_cmd}
          - {name: pi, package: fmc_controller, executable: pi_controller, arguments: [--verbose, 2]}
        """))
    assert (spec.name, spec.namespace, spec.ends_with) == ("pi_default", "/finger", "finger_sim")
    sim, pi = spec.nodes
    assert sim.parameters == ((tmp_path / "config" / "sim.yaml").resolve(), {"mode": "lockstep", "max_steps": 400})
    assert sim.remappings == {"pressure_cmd": "pi/pressure_cmd"}
    assert pi.arguments == ("--verbose", "2") and pi.parameters == () and pi.remappings == {}
    assert spec.fqn("pi") == "/finger/pi"


@pytest.mark.parametrize("text, files, expected", [
    ("nodes: []\n", {}, "run.yaml: run: missing required key"),
    ("run: {namespace: /f}\nnodes: [{name: a, package: p, executable: e}]\n", {}, "run.yaml: run.name: missing required key"),
    ("run: {name: r}\nnodez: []\n", {}, "run.yaml: unknown top level key 'nodez' (allowed: run, nodes); did you mean 'nodes'?"),
    ("run: {name: r, end_with: a}\nnodes: [{name: a, package: p, executable: e}]\n", {}, "run.yaml: run: unknown run key 'end_with'"),
    ("run: {name: r}\nnodes: [{name: a, package: p, executable: e, remaps: {}}]\n", {}, "run.yaml: nodes[0]: unknown node key 'remaps'"),
    ("run: {name: r}\nnodes:\n- {name: a, package: p, executable: e}\n- {name: b, package: p}\n", {},
     "run.yaml: nodes[1].executable: missing required key"),
    ("run: {name: r}\nnodes:\n- {name: a, package: p, executable: e}\n- {name: a, package: p, executable: e}\n", {},
     "run.yaml: nodes[1].name: duplicate node name 'a' (also nodes[0])"),
    ("run: {name: r}\nnodes: [{name: finger-sim, package: p, executable: e}]\n", {},
     "run.yaml: nodes[0].name: 'finger-sim' is not a valid node name"),
    ("run: {name: r, ends_with: zz}\nnodes: [{name: a, package: p, executable: e}]\n", {},
     "run.yaml: run.ends_with: no node named 'zz' (nodes: a)"),
    ("run: {name: r, namespace: finger}\nnodes: [{name: a, package: p, executable: e}]\n", {},
     "run.yaml: run.namespace: 'finger' is not a valid namespace"),
    ("run: {name: r}\nnodes: []\n", {}, "run.yaml: nodes: the run has no nodes"),
    ("run: {name: r}\nnodes:\n- {name: a, package: p, executable: e}\n- {name: b, package: p, executable: e,\n"
     "   parameters: [config/x.yaml]}\n", {}, "run.yaml: nodes[1].parameters[0]: no such file config/x.yaml"),
    ("run: {name: r}\nnodes: [{name: a, package: p, executable: e, parameters: [c/list.yaml]}]\n",
     {"c/list.yaml": "- 1\n- 2\n"}, "run.yaml: nodes[0].parameters[0]: c/list.yaml: expected a YAML mapping"),
    ("run: {name: r}\nnodes: [{name: a, package: p, executable: e, parameters: [c/bad.yaml]}]\n",
     {"c/bad.yaml": "a: [1\n"}, "run.yaml: nodes[0].parameters[0]: c/bad.yaml: line 2, column 1: YAML error"),
    ("run: {name: r}\nnodes: [{name: a, package: p, executable: e, parameters: [c/plain.yaml]}]\n",
     {"c/plain.yaml": "gain: 2\n"}, "run.yaml: nodes[0].parameters[0]: c/plain.yaml: not a ROS params file"),
    ("run: {name: r}\nnodes: [{name: a, package: p, executable: e, parameters: [c/bare.yaml]}]\n",
     {"c/bare.yaml": "a:\n  ros__parameters: {gain: 2}\n"},
     "run.yaml: nodes[0].parameters[0]: c/bare.yaml: no section applies to node /finger/a (sections: /a)"),
    ("run: {name: r}\nnodes: [{name: a, package: p, executable: e, parameters: [{gain: null}]}]\n", {},
     "run.yaml: nodes[0].parameters[0].gain: nothing (null) is not a parameter value"),
    ("run: {name: r}\nnodes: [{name: a, package: p, executable: e, parameters: [3]}]\n", {},
     "run.yaml: nodes[0].parameters[0]: expected a params-file path or a mapping of parameters, got int 3"),
    ("run: {name: r}\nrun: {name: s}\nnodes: []\n", {}, "run.yaml: line 2, column 1: YAML error"),
    ("run: {name: r\nnodes: []\n", {}, "run.yaml: line 2"),
])
def test_spec_errors_name_file_and_key(tmp_path, text, files, expected):
    for rel, content in files.items():
        write(tmp_path / rel, content)
    path = write(tmp_path / "run.yaml", text)
    with pytest.raises(RunSpecError) as e:
        load_run_spec(path)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.replace(str(tmp_path) + os.sep, "").startswith(expected), msg


def test_spec_missing_file(tmp_path):
    with pytest.raises(RunSpecError, match=r"nope\.yaml: no such file$"):
        load_run_spec(tmp_path / "nope.yaml")


def test_params_sections_in_namespace_form_are_accepted(tmp_path):
    for i, text in enumerate(["/finger/a:\n  ros__parameters: {g: 1}\n",
                              "finger:\n  a:\n    ros__parameters: {g: 1}\n",
                              "/**/a:\n  ros__parameters: {g: 1}\n",
                              "/*/a:\n  ros__parameters: {g: 1}\n"]):
        write(tmp_path / f"p{i}.yaml", text)
        parse_run_spec({"run": {"name": "r"}, "nodes": [{"name": "a", "package": "p", "executable": "e",
                                                          "parameters": [f"p{i}.yaml"]}]}, tmp_path)


def test_overrides(tmp_path):
    write(tmp_path / "sim.yaml", "/finger/sim:\n  ros__parameters: {dt: 0.05}\n")
    spec = parse_run_spec({"run": {"name": "r"}, "nodes": [
        {"name": "sim", "package": "p", "executable": "e", "parameters": ["sim.yaml"]},
        {"name": "pi", "package": "p", "executable": "e", "remappings": {"a": "b"}}]}, tmp_path)
    new = spec.with_remappings("pi", {"pressure_cmd": "pi/pressure_cmd"}).with_parameters("pi", {"kp": 2.0})
    assert new.node("pi").remappings == {"a": "b", "pressure_cmd": "pi/pressure_cmd"}
    assert new.node("pi").parameters == ({"kp": 2.0},)
    assert spec.node("pi").remappings == {"a": "b"}                      # the original is untouched
    assert spec.with_remappings("pi", {"x": "y"}, replace=True).node("pi").remappings == {"x": "y"}
    both = spec.with_overrides(name="r2", remappings={"pi": {"c": "d"}}, parameters={"sim": {"max_steps": 10}})
    assert both.name == "r2" and both.node("sim").parameters[-1] == {"max_steps": 10}
    with pytest.raises(RunSpecError, match="no node named 'nope'"):
        spec.with_parameters("nope", {"a": 1})
    with pytest.raises(RunSpecError, match=r"kp: nothing \(null\) is not a parameter value"):
        spec.with_parameters("pi", {"kp": None})
    with pytest.raises(RunSpecError, match="sim.parameters\\[0\\].*no section applies to node /lab/sim"):
        spec.with_overrides(namespace="/lab")
    swapped = spec.without_nodes("pi").with_node(NodeSpec("fmc", "fmc_controller", "fmc_controller"))
    assert swapped.node_names == ["sim", "fmc"]
    with pytest.raises(RunSpecError, match="the run ends with it"):
        spec.without_nodes("sim")


# -------------------------------------------------------------------------------------- command lines

def test_node_command_and_inline_params(tmp_path, prefix):
    write(tmp_path / "sim.yaml", "/**:\n  ros__parameters: {dt: 0.05}\n")
    spec = parse_run_spec({"run": {"name": "r"}, "nodes": [
        {"name": "sim", "package": "demo", "executable": "sleeper", "arguments": ["--fast"],
         "parameters": ["sim.yaml", {"mode": "lockstep", "gains": [1.0, 2.0], "limits": {"p_max": 25e3}}],
         "remappings": {"pressure_cmd": "pi/pressure_cmd"}}]}, tmp_path)
    node = spec.node("sim")
    files = params_files_for(node, spec.namespace, tmp_path)
    assert files[0] == (tmp_path / "sim.yaml").resolve()
    assert yaml.safe_load(files[1].read_text()) == {
        "/finger/sim": {"ros__parameters": {"mode": "lockstep", "gains": [1.0, 2.0], "limits": {"p_max": 25e3}}}}
    assert node_command(node, spec.namespace, files) == [
        str(prefix / "lib" / "demo" / "sleeper"), "--fast", "--ros-args",
        "-r", "__node:=sim", "-r", "__ns:=/finger",
        "--params-file", str(files[0]), "--params-file", str(files[1]),
        "-r", "pressure_cmd:=pi/pressure_cmd"]


def test_find_executable(tmp_path, prefix, monkeypatch):
    assert find_executable("demo", "ender") == prefix / "lib" / "demo" / "ender"
    with pytest.raises(LaunchError, match="executable 'no_such_exe' of package 'nopkg' not found: "
                                          "no lib/nopkg/no_such_exe under AMENT_PREFIX_PATH"):
        find_executable("nopkg", "no_such_exe")
    (prefix / "lib" / "demo" / "plain").write_text("not executable")
    with pytest.raises(LaunchError, match="plain exists but is not executable"):
        find_executable("demo", "plain")


# ------------------------------------------------------------------------------------------ supervision

def test_ends_with_node_exit_0_ends_run_and_stops_the_rest(tmp_path, prefix):
    out = io.StringIO()
    spec = spec_of(tmp_path, ("sim", "ender"), ("other", "sleeper", "other.pid"))
    launcher = Launcher(spec, output=out)
    assert launcher.run(timeout=10) == 0
    assert launcher.processes["sim"].returncode == 0
    assert gone(pids_of(tmp_path / "other.pid")[0]) and launcher.processes["other"].returncode is not None
    assert "[sim] sim: done\n" in out.getvalue() and "[other] sleeping\n" in out.getvalue()
    assert launcher.tail("sim") == ["sim: starting", "sim: done"]


def test_failing_node_names_itself_its_code_and_last_line(tmp_path, prefix):
    spec = spec_of(tmp_path, ("sim", "sleeper", "sim.pid"), ("pi", "crasher"))
    launcher = Launcher(spec, output=io.StringIO())
    with pytest.raises(LaunchError) as e:
        launcher.run(timeout=10)
    msg = str(e.value)
    assert msg.startswith("node 'pi' (demo/crasher) exited with code 3") and "boom: bad gain" in msg, msg
    assert (e.value.node, e.value.returncode, e.value.output[-1]) == ("pi", 3, "boom: bad gain")
    assert gone(pids_of(tmp_path / "sim.pid")[0])


def test_other_node_leaving_early_is_a_failure(tmp_path, prefix):
    spec = spec_of(tmp_path, ("sim", "sleeper", "sim.pid"), ("pi", "quitter"))
    with pytest.raises(LaunchError, match=r"node 'pi' \(demo/quitter\) exited with code 0 before 'sim' "
                                          r"finished:\n  \[pi\] bye"):
        Launcher(spec, output=io.StringIO()).run(timeout=10)
    assert gone(pids_of(tmp_path / "sim.pid")[0])


def test_timeout(tmp_path, prefix):
    spec = spec_of(tmp_path, ("sim", "sleeper", "sim.pid"))
    t0 = time.monotonic()
    with pytest.raises(LaunchError, match=r"run 'test' timed out after 0.5 s"):
        Launcher(spec, output=io.StringIO()).run(timeout=0.5)
    assert time.monotonic() - t0 < 3
    assert gone(pids_of(tmp_path / "sim.pid")[0])


def test_stop_kills_children_and_grandchildren(tmp_path, prefix):
    spec = spec_of(tmp_path, ("sim", "sleeper", "sim.pid"), ("spawner", "spawner", "spawner.pid"))
    with Launcher(spec, output=io.StringIO()).start() as launcher:
        pids = pids_of(tmp_path / "sim.pid") + pids_of(tmp_path / "spawner.pid")
        assert not any(gone(p) for p in pids)
        threading.Timer(0.1, launcher.stop).start()
        with pytest.raises(LaunchError, match="was stopped before 'sim' finished"):
            launcher.wait(timeout=10)
    assert all(gone(p) for p in pids), pids
    assert all(p.returncode is not None for p in launcher.processes.values())


def test_context_manager_stops_on_exit(tmp_path, prefix):
    spec = spec_of(tmp_path, ("spawner", "spawner", "spawner.pid"))
    with pytest.raises(RuntimeError, match="test body failed"):
        with Launcher(spec, output=io.StringIO()).start():
            pids = pids_of(tmp_path / "spawner.pid")
            raise RuntimeError("test body failed")
    assert all(gone(p) for p in pids)


@pytest.mark.parametrize("sig, raised", [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Terminated)])
def test_ctrl_c_and_sigterm_stop_everything_and_reraise(tmp_path, prefix, sig, raised, request):
    spec = spec_of(tmp_path, ("sim", "sleeper", "sim.pid"), ("spawner", "spawner", "spawner.pid"))
    before = signal.getsignal(signal.SIGTERM)
    # a test process started in the background by a non-interactive shell inherits SIGINT ignored,
    # and Python then installs no KeyboardInterrupt handler: give it Python's own for this test
    previous_sigint = signal.signal(signal.SIGINT, signal.default_int_handler)
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, previous_sigint))

    def interrupt():
        try:
            pids_of(tmp_path / "sim.pid"), pids_of(tmp_path / "spawner.pid")
        finally:  # signal even if the pids never came: the test then fails on them, not on a timeout
            os.kill(os.getpid(), sig)

    threading.Thread(target=interrupt, daemon=True).start()
    with pytest.raises(raised):
        Launcher(spec, output=io.StringIO()).run(timeout=60)
    pids = pids_of(tmp_path / "sim.pid") + pids_of(tmp_path / "spawner.pid")
    assert all(gone(p) for p in pids), pids
    assert signal.getsignal(signal.SIGTERM) is before


def test_children_that_ignore_sigint_or_sigterm_are_still_killed(tmp_path, prefix):
    spec = spec_of(tmp_path, ("sim", "sleeper", "sim.pid"), ("deaf", "deaf", "deaf.pid"),
                   ("deafer", "deafer", "deafer.pid"))
    with Launcher(spec, output=io.StringIO(), stop_timeout=0.3, term_timeout=0.3).start() as launcher:
        pids = [pids_of(tmp_path / f"{n}.pid")[0] for n in ("sim", "deaf", "deafer")]
        t0 = time.monotonic()
        launcher.stop()
        # 0.6 s as asked, against the 5 s of the default timeouts (2.5 s failed on a loaded machine)
        assert time.monotonic() - t0 < 4.5
    assert all(gone(p) for p in pids)
    codes = launcher.returncodes
    assert codes["deaf"] == -signal.SIGTERM and codes["deafer"] == -signal.SIGKILL, codes


def test_env_reaches_children(tmp_path, prefix):
    spec = spec_of(tmp_path, ("env", "env"))
    launcher = Launcher(spec, env={"FINGER_TEST_GAIN": "7"}, output=io.StringIO())
    assert launcher.run(timeout=10) == 0
    assert launcher.tail("env") == ["GAIN=7"]


def test_missing_executable_starts_nothing(tmp_path, prefix):
    spec = parse_run_spec({"run": {"name": "r"}, "nodes": [
        {"name": "sim", "package": "demo", "executable": "sleeper"},
        {"name": "pi", "package": "nopkg", "executable": "no_such_exe"}]}, tmp_path)
    launcher = Launcher(spec, output=io.StringIO())
    with pytest.raises(LaunchError, match="'no_such_exe' of package 'nopkg' not found"):
        launcher.run(timeout=10)
    assert launcher.processes == {}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux only")
def test_children_die_with_a_sigkilled_launcher(tmp_path, prefix):
    spec_file = write(tmp_path / "run.yaml", f"""\
        run: {{name: orphan}}
        nodes: [{{name: sim, package: demo, executable: sleeper, arguments: ['{tmp_path / "sim.pid"}']}}]
        """)
    code = (f"import time; from finger_common.launcher import Launcher; "
            f"Launcher({str(spec_file)!r}).start(); time.sleep(60)")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    parent = subprocess.Popen([sys.executable, "-c", code], env=env, stderr=subprocess.DEVNULL)
    try:
        child = pids_of(tmp_path / "sim.pid")[0]
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 3
        while not gone(child) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert gone(child)
    finally:
        parent.kill()
        parent.wait()


# ------------------------------------------------------------------------------------ with a real node

NODE = """\
import sys, rclpy
from rclpy.node import Node
rclpy.init(args=sys.argv)
node = Node("placeholder", automatically_declare_parameters_from_overrides=True)
print(node.get_fully_qualified_name(), sorted((k, p.value) for k, p in node._parameters.items()
                                              if k in ("dt", "mode", "gain")))
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_real_rclpy_node_gets_its_name_namespace_and_parameters(tmp_path, prefix):
    pytest.importorskip("rclpy")
    exe = prefix / "lib" / "demo" / "rosnode"
    exe.write_text(f"#!{sys.executable}\n{NODE}")
    exe.chmod(0o755)
    write(tmp_path / "sim.yaml", "/**:\n  ros__parameters: {dt: 0.05, mode: realtime}\n")
    spec = parse_run_spec({"run": {"name": "r", "namespace": "/lab/finger1"}, "nodes": [
        {"name": "sim", "package": "demo", "executable": "rosnode",
         "parameters": ["sim.yaml", {"mode": "lockstep", "gain": 2}]}]}, tmp_path)
    launcher = Launcher(spec, output=io.StringIO())  # in the session's own domain (conftest.py)
    assert launcher.run(timeout=20) == 0
    assert launcher.tail("sim")[-1] == "/lab/finger1/sim [('dt', 0.05), ('gain', 2), ('mode', 'lockstep')]"
