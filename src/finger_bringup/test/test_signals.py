"""Shutdown is never a traceback: SIGINT or SIGTERM, once or twice, at any moment, to any node."""
from __future__ import annotations

import contextlib
import io
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from finger_common.bag import BagReader  # noqa: E402
from finger_common.launcher import Launcher  # noqa: E402
from finger_common.paths import child_env, config_dir  # noqa: E402
from finger_common.run_spec import parse_run_spec  # noqa: E402
from finger_sim.config import LINEAR  # noqa: E402

NODES = ("finger_sim", "pi_controller", "reference_publisher", "recorder")
SIGNALS = {"SIGINT": (signal.SIGINT,), "SIGTERM": (signal.SIGTERM,), "two SIGINTs 10 ms apart": (signal.SIGINT,) * 2}


def spec(namespace, bag):
    nodes = [dict(name="finger_sim", package="finger_sim", executable="finger_sim",
                  parameters=["finger_sim.yaml", {**LINEAR, "max_steps": 0, "start_after_subscribers": 2}]),
             dict(name="reference_publisher", package="finger_sim", executable="reference_publisher",
                  parameters=["reference_publisher.yaml"]),
             dict(name="pi_controller", package="fmc_controller", executable="pi_controller",
                  parameters=["pi_controller.yaml"]),
             dict(name="recorder", package="finger_bringup", executable="recorder", parameters=[{"bag": str(bag)}])]
    return parse_run_spec(dict(run=dict(name="signals", namespace=namespace, ends_with="finger_sim"), nodes=nodes),
                          config_dir())


def quick_only(cases, quick):
    """`cases` as parameters, those not in `quick` marked slow: the quick tier keeps the cases
    that once failed (a second signal), the whole suite has them all."""
    return [pytest.param(*c) if isinstance(c, tuple) else pytest.param(c) for c in cases if c in quick] + [
        pytest.param(*c, marks=pytest.mark.slow) if isinstance(c, tuple) else pytest.param(c, marks=pytest.mark.slow)
        for c in cases if c not in quick]


@pytest.mark.parametrize("how", quick_only(list(SIGNALS), {"two SIGINTs 10 ms apart"}))
@pytest.mark.parametrize("target", NODES)
def test_a_signal_at_a_random_moment_ends_the_node_cleanly(tmp_path, target, how):
    rng = random.Random(os.environ.get("SIGNAL_TEST_SEED", "") + f"{target} {how}")  # a new seed tries other moments
    bag = tmp_path / "bag"
    output = io.StringIO()
    launcher = Launcher(spec(f"/sig_{NODES.index(target)}_{list(SIGNALS).index(how)}", bag), env=child_env(),
                        output=output)
    with launcher.start():
        time.sleep(rng.uniform(0.0, 4.0))  # from discovery to the running loop
        process = launcher.processes[target]
        for k, signum in enumerate(SIGNALS[how]):
            if k:
                time.sleep(0.01)
            if process.poll() is None:
                process.send_signal(signum)
        try:
            code = process.wait(timeout=20)
        except Exception:
            pytest.fail(f"{target} did not end within 20 s of {how}")
    lines = [line for line in output.getvalue().splitlines() if line.startswith(f"[{target}]")]
    # a signal in the few ms before Python starts kills the process as the signal does (the shell's
    # 130): it had printed nothing, opened nothing, and so lost nothing
    assert code == 0 or (code == -SIGNALS[how][0] and not lines), f"exit code {code}:\n" + "\n".join(lines[-20:])
    assert not [line for line in lines if "Traceback" in line or "Error:" in line], "\n".join(lines[-20:])
    if target == "recorder" and bag.exists():  # (a signal before it opened the bag leaves none)
        assert (bag / "metadata.yaml").is_file(), f"the bag was not closed: {sorted(p.name for p in bag.iterdir())}"
        assert sum(1 for _ in BagReader(bag).messages()) >= 0  # every file reads to its end


# ---- `finger run` itself: signal sequences to the launcher, SIGKILL of the launcher or the recorder

LAUNCHER_SIGNALS = {"SIGINT": ((signal.SIGINT, 0.0),), "SIGTERM": ((signal.SIGTERM, 0.0),),
                    **{f"two SIGINTs {ms} ms apart": ((signal.SIGINT, 0.0), (signal.SIGINT, ms / 1000))
                       for ms in (1, 10, 100)}}


@contextlib.contextmanager
def finger_run(tmp_path, namespace, steps=2000):
    """`finger run` on the linear plant as a user starts it from a terminal: SIGINT at its default
    (a child of a non-interactive shell would inherit it ignored), its output in run.log; killed
    after the block if it is still running."""
    log = open(tmp_path / "run.log", "wb")
    cmd = [str(Path(sys.executable).parent / "finger"), "run", "--plant", "linear", "--steps", str(steps),
           "--namespace", namespace, "--bags", str(tmp_path / "bags"), "--name", "sig",
           "--out", str(tmp_path / "results"), "--timeout", "300"]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path,
                            env={**os.environ, **child_env()},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log.close()
    try:
        yield proc, tmp_path / "bags" / "sig"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def run_log(tmp_path) -> str:
    return (tmp_path / "run.log").read_text(errors="replace")


def wait_until_recording(tmp_path, proc, bag, timeout=120.0):
    """Until the simulator runs and the recorder has its MCAP file open (or `finger run` ended)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        if "finger ready" in run_log(tmp_path) and bag.is_dir() and any(bag.glob("*.mcap")):
            return
        time.sleep(0.05)
    pytest.fail(f"the run did not start recording within {timeout:g} s:\n{run_log(tmp_path)[-3000:]}")


def wait_until_flushed(bag, timeout=120.0):
    """Until the recorder has flushed a chunk of messages to disk: the MCAP file grows past what it
    held when it appeared (the recorder flushes every second, and only when messages came)."""
    mcap = next(bag.glob("*.mcap"))
    first, end = mcap.stat().st_size, time.monotonic() + timeout
    while mcap.stat().st_size == first:
        assert time.monotonic() < end, f"no message reached the bag within {timeout:g} s"
        time.sleep(0.05)


def nodes_of(namespace) -> list[int]:
    """The live (not zombie) processes of a graph in `namespace`: each node's command line holds
    ``__ns:=NAMESPACE``."""
    pids = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
            with open(f"/proc/{entry.name}/stat", "rb") as f:
                state = f.read().rsplit(b")", 1)[1].split()[0]
        except OSError:
            continue
        if f"__ns:={namespace}".encode() in argv and state not in (b"Z", b"X"):
            pids.append(int(entry.name))
    return pids


def node_name(pid) -> str:
    """The ``__node:=NAME`` of a node's command line."""
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        argv = f.read().decode(errors="replace").split("\0")
    return next(a.split(":=", 1)[1] for a in argv if a.startswith("__node:="))


def assert_bag_closed(tmp_path, bag):
    """The bag, if the recorder had begun one, is closed, and `finger run` said so only then."""
    out = run_log(tmp_path)
    if bag.exists() and any(bag.iterdir()):
        assert (bag / "metadata.yaml").is_file(), f"the bag was not closed: {sorted(p.name for p in bag.iterdir())}\n{out[-3000:]}"
        assert "[recorder] bag closed:" in out, out[-3000:]
        assert f"bag closed: {bag}" in out and "NOT closed" not in out, out[-3000:]
        assert sum(1 for _ in BagReader(bag).messages()) >= 0  # every file reads to its end
    else:
        assert "bag closed" not in out, out[-3000:]


@pytest.mark.parametrize("how, moment", quick_only(
    [(how, moment) for how in LAUNCHER_SIGNALS for moment in ("start-up", "running")],
    {("SIGINT", "start-up"), ("two SIGINTs 10 ms apart", "running")}))
def test_finger_run_closes_its_bag_after_any_signal_sequence(tmp_path, how, moment):
    """Two Ctrl-Cs 10 ms apart left the bag without metadata.yaml in 4 of 4 runs while `finger run`
    printed "bag closed" (issue 28): the second one SIGKILLed the recorder."""
    rng = random.Random(os.environ.get("SIGNAL_TEST_SEED", "") + f"launcher {how} {moment}")
    namespace = f"/sigrun_{list(LAUNCHER_SIGNALS).index(how)}_{moment[0]}"
    with finger_run(tmp_path, namespace) as (proc, bag):
        if moment == "start-up":  # imports, the namespace check, the nodes' start; not Python's own
            time.sleep(rng.uniform(0.2, 4.0))  # first 0.1 s, where any Python program answers with a traceback
        else:
            wait_until_recording(tmp_path, proc, bag)
            time.sleep(rng.uniform(0.0, 1.0))
        for signum, gap in LAUNCHER_SIGNALS[how]:
            time.sleep(gap)
            if proc.poll() is None:
                proc.send_signal(signum)
        code = proc.wait(timeout=60)
    out = run_log(tmp_path)
    first = LAUNCHER_SIGNALS[how][0][0]
    # 130: interrupted and stopped; -signum: the signal came before Python's handlers, nothing had started
    assert code == 130 or (code == -first and not bag.exists()), f"exit code {code}:\n{out[-3000:]}"
    assert "Traceback" not in out, out[-3000:]
    assert_bag_closed(tmp_path, bag)
    assert nodes_of(namespace) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux only")
def test_no_node_outlives_a_sigkilled_launcher_and_the_bag_is_closed(tmp_path):
    """With SIGTERM as every node's parent-death signal, the simulator was still alive 1.5 s after
    its launcher's SIGKILL (issue 28): a node now gets SIGKILL, the recorder SIGTERM (its bag)."""
    namespace = "/sigrun_kill_launcher"
    with finger_run(tmp_path, namespace) as (proc, bag):
        wait_until_recording(tmp_path, proc, bag)
        wait_until_flushed(bag)  # the loop runs: the bag has messages to keep (a fixed 1.5 s was too short once)
        names = {pid: node_name(pid) for pid in nodes_of(namespace)}
        assert sorted(names.values()) == ["finger_sim", "pi_controller", "recorder", "reference_publisher"]
        proc.kill()
        killed = time.monotonic()
        proc.wait()
        lived = {}
        while len(lived) < len(names) and time.monotonic() - killed < 30:
            alive = nodes_of(namespace)
            lived.update({names[pid]: round(time.monotonic() - killed, 3) for pid in names
                          if pid not in alive and names[pid] not in lived})
            time.sleep(0.01)
    for pid in nodes_of(namespace):  # a test that fails leaves nothing behind
        os.kill(pid, signal.SIGKILL)
    assert len(lived) == len(names), f"nodes still alive 30 s after their launcher's SIGKILL: {lived}"
    # the kernel's SIGKILL ends the other nodes at once; the recorder's SIGTERM first closes its bag,
    # which took 2.1 s once on a loaded 2-core machine: its time is the machine's, not a bound to test
    assert max(t for n, t in lived.items() if n != "recorder") <= 1.0, f"seconds each node outlived its launcher: {lived}"
    assert (bag / "metadata.yaml").is_file(), sorted(p.name for p in bag.iterdir())
    assert sum(1 for _ in BagReader(bag).messages()) > 0


def test_a_sigkilled_recorder_is_reported_and_its_bag_repairs(tmp_path):
    """SIGKILL is the one signal a recorder cannot answer: `finger run` says the bag was not
    closed and the run is partial, and `finger bag repair` makes it readable."""
    namespace = "/sigrun_kill_recorder"
    with finger_run(tmp_path, namespace) as (proc, bag):
        wait_until_recording(tmp_path, proc, bag)
        wait_until_flushed(bag)
        recorder = [pid for pid in nodes_of(namespace) if node_name(pid) == "recorder"]
        assert len(recorder) == 1
        os.kill(recorder[0], signal.SIGKILL)
        code = proc.wait(timeout=60)
    out = run_log(tmp_path)
    assert code == 1, out[-3000:]
    assert "node 'recorder' (finger_bringup/recorder) was killed by signal SIGKILL" in out, out[-3000:]
    assert f"the bag {bag} was NOT closed (the recorder was killed by SIGKILL): the run is partial" in out
    assert "bag closed:" not in out and not (bag / "metadata.yaml").exists()
    assert nodes_of(namespace) == []
    repaired = subprocess.run([sys.executable, "-m", "finger_bringup.cli", "bag", "repair", str(bag)],
                              capture_output=True, text=True, timeout=120, env={**os.environ, **child_env()})
    assert repaired.returncode == 0, repaired.stderr
    assert (bag / "metadata.yaml").is_file()
    assert sum(1 for _ in BagReader(bag).messages()) > 0


TEARDOWN = """\
import os, sys, time
from finger_common.ros_interface import StopSignal
stop = StopSignal()

class SlowTeardown:  # as Fast DDS's participant, destroyed after Python has given signals back
    def __del__(self):
        print("tearing down", flush=True)
        time.sleep(2.0)

keep = SlowTeardown()
if sys.argv[1] == "finished":
    stop.finished()
"""


@pytest.mark.parametrize("finished, code", [(True, 0), (False, -signal.SIGINT)])
def test_a_signal_during_python_s_teardown_ends_a_finished_node_with_0(tmp_path, finished, code):
    """The cause of the double-SIGINT failures: Python's finalization gives SIGINT its default
    disposition back before it destroys the objects (rclpy's, Fast DDS's), so a Ctrl-C during that
    teardown killed a node that had already finished (exit -2). `StopSignal.finished` ignores it
    (the second case shows what happens without)."""
    script = tmp_path / "teardown.py"
    script.write_text(TEARDOWN)
    proc = subprocess.Popen([sys.executable, str(script), "finished" if finished else "not"], stdout=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.stdout.readline() == "tearing down\n"
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == code
