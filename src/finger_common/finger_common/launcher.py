"""Start the nodes of a `RunSpec` as processes, supervise them, and stop them all, leaving no orphans.

There is no ``ros2`` CLI and no ``launch`` package in the pip installation, so this is the project's
launcher. Each node runs as its own process in its own process group (``start_new_session``), with
``--ros-args -r __node:=NAME -r __ns:=NAMESPACE --params-file ... -r from:=to``. Its stdout and stderr
are printed line by line, prefixed ``[name] ``, and the last lines are kept for error messages.

The run ends when the ``ends_with`` node exits with code 0; any other exit (a non-zero code, or any
other node exiting at all) stops the graph and raises `LaunchError` naming the node, its code and its
last output. Stopping sends SIGINT to every process group (to a node just started, once it catches
signals), then SIGTERM, then SIGKILL, and waits until no live process is left in any group
(grandchildren included). A second Ctrl-C (or SIGTERM)
during the stop kills the nodes at once, except the recorders: they still get their SIGINT and
their time, so a bag is closed after any signal sequence. On Linux each child also gets a parent-death
signal (``PR_SET_PDEATHSIG``): SIGKILL for a node, SIGTERM for a recorder (which closes its bag on
it), so nothing outlives a launcher killed with SIGKILL. No rclpy here.

    with Launcher(load_run_spec("config/runs/pi_default.yaml")) as launcher:
        launcher.run(timeout=120)          # 0, or raises LaunchError
"""
from __future__ import annotations

import collections
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Mapping, Sequence

import yaml

from . import shm
from .parent_death import preexec
from .run_spec import NodeSpec, RunSpec, RunSpecError, check_params_file, load_run_spec, node_fqn

__all__ = ["LaunchError", "Terminated", "Launcher", "find_executable", "node_command", "write_params_file",
           "params_files_for"]


class LaunchError(RuntimeError):
    """The graph could not be started, a node failed or left early, the run timed out or was stopped.

    `node`, `returncode` and `output` (its last lines) are set when a particular node is to blame.
    """

    def __init__(self, message: str, node: str | None = None, returncode: int | None = None,
                 output: Sequence[str] = ()):
        super().__init__(message)
        self.node = node
        self.returncode = returncode
        self.output = list(output)


class Terminated(KeyboardInterrupt):
    """The launcher received SIGTERM during `Launcher.run`; like Ctrl-C, everything was stopped first."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(f"received {signal.Signals(signum).name}")
        self.signum = signum


# ------------------------------------------------------------------------------------------ commands

def find_executable(package: str, executable: str, env: Mapping[str, str] | None = None) -> Path:
    """``<prefix>/lib/<package>/<executable>`` for each prefix of AMENT_PREFIX_PATH, then `sys.prefix`;
    then `executable` on PATH (and in this interpreter's bin folder), if it can be a node: in a
    prefix's bin folder, or a Python program (a script pip installed). Not any program: a run description naming ``ls`` must not start /usr/bin/ls as a
    node. `env` defaults to os.environ."""
    env = os.environ if env is None else env
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    not_executable = []
    for prefix in dict.fromkeys(prefixes):
        candidate = Path(prefix) / "lib" / package / executable
        if candidate.is_file():
            if os.access(candidate, os.X_OK):
                return candidate
            not_executable.append(str(candidate))
    search = os.pathsep.join([env.get("PATH", os.defpath), str(Path(sys.executable).parent)])
    found = shutil.which(executable, path=search)
    if found and _is_node_program(Path(found), prefixes):
        return Path(found)
    msg = (f"executable {executable!r} of package {package!r} not found: no lib/{package}/{executable} "
           f"under AMENT_PREFIX_PATH ({env.get('AMENT_PREFIX_PATH') or 'unset'}) or {sys.prefix}, "
           + (f"and {found} on PATH is no node of {package} (neither in a prefix's bin folder nor a Python "
              f"program)" if found else f"and no {executable!r} on PATH"))
    if not_executable:
        msg += f"; {', '.join(not_executable)} exists but is not executable (chmod +x)"
    raise LaunchError(msg)


def _is_node_program(path: Path, prefixes: list[str]) -> bool:
    """Whether ``path`` (found on PATH) can be a node: in a prefix's (or this interpreter's) bin
    folder, or a Python program (its ``#!`` line names python: what pip installs as a script)."""
    folders = {Path(p) / "bin" for p in prefixes} | {Path(sys.executable).parent}
    if path.parent in folders:
        return True
    try:
        with open(path, "rb") as f:
            first = f.readline(256)
    except OSError:
        return False
    return first.startswith(b"#!") and b"python" in first


def write_params_file(fqn: str, parameters: Mapping, path: str | Path) -> Path:
    """Write inline `parameters` as a ROS params file: ``{fqn: {ros__parameters: parameters}}``.

    The key is the node's fully qualified name (``/finger/finger_sim``): a bare ``finger_sim`` key
    would not apply to a node in a namespace.
    """
    path = Path(path)
    text = yaml.safe_dump({fqn: {"ros__parameters": dict(parameters)}}, sort_keys=False).encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)  # mode 600: it may name the run's key
    try:
        os.write(fd, text)
    finally:
        os.close(fd)
    return path


def params_files_for(node: NodeSpec, namespace: str, directory: str | Path) -> list[Path]:
    """The node's params files in order, inline mappings written to `directory` as ``NAME.I.yaml``."""
    fqn = node_fqn(namespace, node.name)
    files = []
    for i, item in enumerate(node.parameters):
        if isinstance(item, dict):
            files.append(write_params_file(fqn, item, Path(directory) / f"{node.name}.{i}.yaml"))
        else:
            files.append(Path(item))
    return files


def node_command(node: NodeSpec, namespace: str, params_files: Sequence[str | Path], *,
                 exe: str | Path | None = None, env: Mapping[str, str] | None = None) -> list[str]:
    """``[exe, *arguments, '--ros-args', '-r', '__node:=NAME', '-r', '__ns:=NS', '--params-file', F, ...,
    '-r', 'from:=to', ...]``; `exe` is looked up with `find_executable` unless given."""
    exe = find_executable(node.package, node.executable, env) if exe is None else exe
    cmd = [str(exe), *node.arguments, "--ros-args", "-r", f"__node:={node.name}", "-r", f"__ns:={namespace}"]
    for f in params_files:
        cmd += ["--params-file", str(f)]
    for src, dst in node.remappings.items():
        cmd += ["-r", f"{src}:={dst}"]
    return cmd


# ---------------------------------------------------------------------------------------- processes

def is_recorder(node: NodeSpec) -> bool:
    """A recorder writes the run's bag: it is stopped last, and it is never killed while it may
    still close the bag."""
    return node.executable == "recorder"


class _HeldSignals:
    """While held (a stop, or a node's fork, in the main thread), SIGINT and SIGTERM are only
    counted (`received`): raised as KeyboardInterrupt in the middle of a stop, a second Ctrl-C
    would SIGKILL the recorder before it had closed its bag, and in a fork it came out of Python's
    after-fork hooks. The handlers in force before come back after."""

    def __init__(self):
        self.received: list[int] = []
        self._old: dict[int, object] = {}

    def __enter__(self) -> _HeldSignals:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._old[signum] = signal.signal(signum, self._count)
        return self

    def _count(self, signum, _frame) -> None:
        self.received.append(signum)

    def __exit__(self, *exc) -> bool:
        for signum, handler in self._old.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        return False

    def __bool__(self) -> bool:
        return bool(self.received)


HANDLER_GRACE_S = 1.0
"""[s] the longest a stop waits for a node's interpreter to install its signal handlers before its SIGINT."""


def _catches_sigterm(pid: int) -> bool | None:
    """Whether ``pid`` has a handler for SIGTERM (/proc's SigCgt), None where that cannot be read."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except (OSError, ValueError):
        return None
    return None


def _await_handlers(pgids: set[int], hurry=lambda: False) -> None:
    """Until each group's leader catches SIGTERM, for at most HANDLER_GRACE_S: a node is SIGINTed
    only once it can take the signal. A node's shim installs its handlers first thing
    (finger_common.packaging) and a node its own after them; a SIGINT in the milliseconds before,
    while the interpreter imports `site`, ended it with a Python traceback (a Ctrl-C during a run's
    start-up: docs/ros-graph.md, the launcher). A program with no SIGTERM handler is signalled after the grace."""
    end = time.monotonic() + HANDLER_GRACE_S
    waiting = set(pgids)
    while waiting and time.monotonic() < end and not hurry():
        waiting = {g for g in waiting if _catches_sigterm(g) is False}
        if waiting:
            time.sleep(0.005)


def _live_groups(pgids: Sequence[int]) -> set[int]:
    """Those of `pgids` that still hold a live (not zombie) process."""
    candidates = set()
    for g in pgids:
        try:
            os.killpg(g, 0)
            candidates.add(g)
        except (ProcessLookupError, PermissionError):
            pass
    if not candidates or not os.path.isdir("/proc/self"):
        return candidates
    # killpg(g, 0) also succeeds for zombies (which nobody may reap here): look at each process's state.
    live = set()
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rfind(b")") + 2:].split()
        if len(fields) > 2 and fields[0] not in (b"Z", b"X") and int(fields[2]) in candidates:
            live.add(int(fields[2]))
    return live


class Launcher:
    """Runs the nodes of a `RunSpec` as separate processes and supervises them.

    ``run(timeout)`` = ``start()`` + ``wait(timeout)``, always stopping everything before it returns or
    raises (Ctrl-C and, in the main thread, SIGTERM included). ``start()`` returns the launcher, so
    ``with Launcher(spec).start() as launcher: ...`` starts a graph for a test and stops it after.
    A launcher starts its graph once.
    """

    def __init__(self, spec: RunSpec | str | os.PathLike, *, env: Mapping[str, str] | None = None,
                 output: IO[str] | None = None, stop_timeout: float = 3.0, term_timeout: float = 2.0,
                 tail_lines: int = 20):
        """`env` adds to (or overrides) os.environ for the children; `output` receives the prefixed lines
        (default: sys.stderr at the time of writing); `stop_timeout` is how long nodes get to exit after
        SIGINT, `term_timeout` after SIGTERM, before SIGKILL."""
        self.spec = load_run_spec(spec) if isinstance(spec, (str, os.PathLike)) else spec
        self.env = dict(env or {})
        self.output = output
        self.stop_timeout = stop_timeout
        self.term_timeout = term_timeout
        self.processes: dict[str, subprocess.Popen] = {}
        """Node name -> its process, in start order."""
        self.commands: dict[str, list[str]] = {}
        """Node name -> its command line."""
        self._tails = {n.name: collections.deque(maxlen=tail_lines) for n in self.spec.nodes}
        self._readers: dict[str, threading.Thread] = {}
        self._tmpdir: str | None = None
        self._lock = threading.RLock()
        self._out_lock = threading.Lock()
        self._stop_requested = threading.Event()
        self.shm_cleaned: str | None = None
        """`fastdds shm clean`'s report, where a node died by a signal and left its shared memory."""

    # -------------------------------------------------------------------------------- public

    def start(self) -> Launcher:
        """Start every node (in spec order). If one cannot start, those already started are stopped."""
        with self._lock:
            if self.processes or self._stop_requested.is_set():
                raise LaunchError(f"run {self.spec.name!r}: a launcher starts its graph once "
                                 f"(this one was already started or stopped)")
            env = {"PYTHONUNBUFFERED": "1", **os.environ, **self.env}
            self._tmpdir = tempfile.mkdtemp(prefix=f"finger-{self.spec.name}-")
            try:
                for node in self.spec.nodes:
                    self.commands[node.name] = self._prepare(node, env)
                for node in self.spec.nodes:
                    self._spawn(node, self.commands[node.name], env)
            except BaseException:
                self.stop()
                raise
        return self

    def wait(self, timeout: float | None = None) -> int:
        """Supervise the started graph until the run ends: 0 when ``ends_with`` exits with code 0 (the
        others are then stopped). Otherwise everything is stopped and `LaunchError` is raised (a node
        failed or left early, `timeout` wall seconds passed, or `stop` was called meanwhile)."""
        if not self.processes:
            raise LaunchError(f"run {self.spec.name!r}: not started")
        end = self.spec.ends_with
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while True:
                codes = {name: p.poll() for name, p in self.processes.items()}
                if self._stop_requested.is_set():
                    self.stop()
                    raise LaunchError(f"run {self.spec.name!r} was stopped before {end!r} finished")
                crashed = [n for n, c in codes.items() if c not in (None, 0)]
                if crashed:
                    self._fail(crashed[0], codes[crashed[0]])
                if codes[end] == 0:
                    self.stop()
                    return 0
                early = [n for n, c in codes.items() if c == 0]
                if early:
                    self._fail(early[0], 0)
                if deadline is not None and time.monotonic() >= deadline:
                    self.stop()
                    raise LaunchError(f"run {self.spec.name!r} timed out after {timeout:g} s "
                                      f"({end!r} had not finished)")
                self._stop_requested.wait(0.05)
        except BaseException:        # KeyboardInterrupt, Terminated, LaunchError...: never leave children
            self.stop()
            raise

    def run(self, timeout: float | None = None) -> int:
        """`start` (unless started) and `wait`; in the main thread SIGTERM raises `Terminated` meanwhile."""
        old = None
        main = threading.current_thread() is threading.main_thread()
        if main:
            def on_sigterm(signum, frame):
                raise Terminated(signum)
            old = signal.signal(signal.SIGTERM, on_sigterm)
        try:
            if not self.processes:
                self.start()
            return self.wait(timeout)
        finally:
            try:
                self.stop()
            finally:
                if main:
                    signal.signal(signal.SIGTERM, old if old is not None else signal.SIG_DFL)

    def stop(self) -> None:
        """Stop every node and everything it started: SIGINT to each process group, after `stop_timeout`
        SIGTERM, after `term_timeout` SIGKILL; return when no live process is left. Idempotent, safe from
        any thread. A Ctrl-C or SIGTERM during the stop (in the main thread) kills the nodes other than
        the recorders at once; the recorders still close their bags. It is raised after the stop
        (KeyboardInterrupt, or `Terminated`) unless the stop already answers a KeyboardInterrupt."""
        with _HeldSignals() as signals:
            self._stop_requested.set()
            with self._lock:
                try:
                    self._stop_groups(signals)
                finally:
                    self._reap()
                    self._clean_shared_memory()
        if signals and not isinstance(sys.exc_info()[1], KeyboardInterrupt):
            first = signals.received[0]
            raise KeyboardInterrupt() if first == signal.SIGINT else Terminated(first)

    def tail(self, name: str) -> list[str]:
        """The last lines (stdout and stderr together) that node `name` printed."""
        return list(self._tails[name])

    @property
    def returncodes(self) -> dict[str, int | None]:
        return {name: p.poll() for name, p in self.processes.items()}

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False

    # ------------------------------------------------------------------------------- private

    def _prepare(self, node: NodeSpec, env: Mapping[str, str]) -> list[str]:
        fqn = node_fqn(self.spec.namespace, node.name)
        for i, item in enumerate(node.parameters):
            if not isinstance(item, dict):
                try:
                    check_params_file(Path(item), fqn, f"{self.spec.source}: {node.name}.parameters[{i}]", str(item))
                except RunSpecError as e:
                    raise LaunchError(str(e), node=node.name) from None
        files = params_files_for(node, self.spec.namespace, self._tmpdir)
        return node_command(node, self.spec.namespace, files, env=env)

    def _spawn(self, node: NodeSpec, cmd: list[str], env: Mapping[str, str]) -> None:
        death = signal.SIGTERM if is_recorder(node) else signal.SIGKILL
        # a Ctrl-C (or SIGTERM) during the fork waits until the child is known, so that the stop it
        # starts stops the child too: raised inside the fork, it came out of Python's after-fork
        # hooks as a traceback (docs/ros-graph.md, the launcher)
        with _HeldSignals() as held:
            try:
                proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, env=dict(env), start_new_session=True,
                                        preexec_fn=preexec(os.getpid(), death))
            except OSError as e:
                raise LaunchError(f"node {node.name!r}: cannot start {cmd[0]}: {e}", node=node.name) from None
            self.processes[node.name] = proc
        reader = threading.Thread(target=self._pump, args=(node.name, proc.stdout),
                                  name=f"launcher-{node.name}", daemon=True)
        self._readers[node.name] = reader
        reader.start()
        if held.received:
            signal.raise_signal(held.received[0])  # to the handler in force again

    def _pump(self, name: str, stream) -> None:
        tail = self._tails[name]
        try:
            for raw in iter(stream.readline, b""):
                line = raw.decode("utf-8", "replace").rstrip("\r\n")
                tail.append(line)
                self._emit(f"[{name}] {line}\n")
        except (OSError, ValueError):
            pass
        finally:
            try:
                stream.close()
            except OSError:
                pass

    def _emit(self, text: str) -> None:
        with self._out_lock:
            out = self.output if self.output is not None else sys.stderr
            try:
                out.write(text)
                out.flush()
            except (OSError, ValueError):     # closed stream: keep draining the pipe regardless
                pass

    def _fail(self, name: str, code: int) -> None:
        self.stop()                     # also drains the node's output, so its tail is complete
        end = self.spec.ends_with
        node = self.spec.node(name)
        if code < 0:
            try:
                how = f"was killed by signal {signal.Signals(-code).name} (exit code {code})"
            except ValueError:
                how = f"was killed by signal {-code} (exit code {code})"
        elif code == 0:
            how = f"exited with code 0 before {end!r} finished"
        else:
            how = f"exited with code {code}"
        tail = self.tail(name)
        last = tail[-5:]
        msg = f"node {name!r} ({node.package}/{node.executable}) {how}"
        msg += (":\n" + "\n".join(f"  [{name}] {line}" for line in last)) if last else " (it printed nothing)"
        raise LaunchError(msg, node=name, returncode=code, output=tail)

    def _signal_groups(self, pgids, sig) -> None:
        for g in pgids:
            try:
                os.killpg(g, sig)
            except (ProcessLookupError, PermissionError):
                pass

    def _wait_groups(self, pgids, timeout: float, hurry=lambda: False) -> set[int]:
        """Wait until none of `pgids` holds a live process, at most `timeout` s or until `hurry()`;
        return those still alive."""
        deadline = time.monotonic() + timeout
        while True:
            for p in self.processes.values():
                p.poll()                # reap our own children as they exit
            alive = _live_groups(pgids)
            if not alive or time.monotonic() >= deadline or hurry():
                return alive
            time.sleep(0.02)

    def _stop_groups(self, signals: _HeldSignals) -> None:
        """In stages: the node the run ends with (its last state goes out as it stops), then the
        others, then the recorders, so that a bag closes holding everything the graph published.
        A signal during the stop (`signals`) hurries the first two stages to SIGKILL, never the last."""
        pgids = {name: p.pid for name, p in self.processes.items()}
        recorders = {n.name for n in self.spec.nodes if is_recorder(n)}
        first = [self.spec.ends_with] if self.spec.ends_with in pgids else []
        rest = [n for n in pgids if n not in first and n not in recorders]
        told = False
        for stage, patient in ((first, False), (rest, False), ([n for n in pgids if n in recorders], True)):
            if signals and not told and recorders and _live_groups([pgids[n] for n in recorders]):
                told = True
                self._emit(f"[launcher] {signal.Signals(signals.received[0]).name} during the stop: the "
                           f"nodes are killed now; the recorder still closes its bag (at most "
                           f"{self.stop_timeout + self.term_timeout:g} s)\n")
            self._stop_stage([pgids[n] for n in stage], hurry=(lambda: False) if patient else signals.__bool__)

    def _stop_stage(self, pgids: list[int], hurry=lambda: False) -> None:
        alive = _live_groups(pgids)
        for sig, timeout in ((signal.SIGINT, self.stop_timeout), (signal.SIGTERM, self.term_timeout),
                             (signal.SIGKILL, 5.0)):
            if not alive:
                break
            if hurry():
                sig, timeout = signal.SIGKILL, 5.0
            if sig == signal.SIGINT:
                _await_handlers(alive, hurry)
            self._signal_groups(alive, sig)
            alive = self._wait_groups(alive, timeout, hurry if sig != signal.SIGKILL else (lambda: False))
            if sig == signal.SIGKILL:
                break
        if alive:
            raise LaunchError(f"run {self.spec.name!r}: process groups {sorted(alive)} survived SIGKILL")

    def _clean_shared_memory(self) -> None:
        """A node that died by a signal (SIGKILL) left its Fast DDS segment in /dev/shm: remove those
        no live process holds (see finger_common.shm), once per run."""
        codes = [p.poll() for p in self.processes.values()]
        if self.shm_cleaned is None and any(code is not None and code < 0 for code in codes):
            self.shm_cleaned = shm.clean() or ""

    def _reap(self) -> None:
        for p in self.processes.values():
            try:
                p.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                pass
        for t in self._readers.values():
            t.join(timeout=1.0)
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None
