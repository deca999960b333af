"""Trainings side by side with Ray: on this machine by default, or on a cluster (``address``).

    results, missing = run_jobs(jobs, destination, address=None, workers=None)

Each ``Job`` is one training (a row and a seed): a function ``fn(folder, **kwargs) -> dict`` run
in a Ray task with one CPU, in a fresh folder on whichever node runs it. The folder comes back
to the driver as a compressed tar and is unpacked at ``destination(job)``, so a cluster needs no
shared file system; the function's result names files relative to its folder and gets them back
as absolute paths. A job can wait for others (``needs``) and build its arguments from their
results (``kwargs`` a callable). No more jobs are in flight than the cluster has CPUs, so a free CPU
always takes the first ready job in the list's order (put the long ones first).

A worker that dies is retried once by Ray (``max_retries``); a job that still fails is returned in
``missing`` with one line saying why, never dropped without a word.
"""
from __future__ import annotations

import io
import shutil
import socket
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

RETRIES = 1
"""Times Ray starts a job again after its worker died (a crash, the OOM killer, a lost node)."""


class ClusterError(RuntimeError):
    """The Ray cluster cannot be reached or started; the message says which and why, in one line."""


@dataclass(frozen=True)
class Job:
    key: str
    seed: int
    fn: Callable
    kwargs: dict | Callable = field(default_factory=dict)
    """Keyword arguments, or a function of the finished jobs' results ({name: result}) giving them."""
    needs: tuple[str, ...] = ()
    """Names of jobs whose results this one needs (it starts after they finish)."""

    @property
    def name(self) -> str:
        return f"{self.key}/s{self.seed}"


def _run_in_folder(fn: Callable, kwargs: dict) -> tuple[dict, bytes]:
    """The Ray task: run ``fn`` in a fresh folder and send that folder back as a tar.gz; the result
    gets ``job_seconds``, the job's own wall time (not the time it waited for a worker)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="finger_job_") as tmp:
        folder = Path(tmp) / "job"
        folder.mkdir()
        result = dict(fn(folder=folder, **kwargs), job_seconds=0.0)
        result["job_seconds"] = round(time.perf_counter() - t0, 2)
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
            tar.add(folder, arcname=".")
        return result, buffer.getvalue()


def _absolute(result, folder: Path):
    """Relative file names of a job's result (strings starting with './') made absolute under folder."""
    if isinstance(result, dict):
        return {k: _absolute(v, folder) for k, v in result.items()}
    if isinstance(result, list):
        return [_absolute(v, folder) for v in result]
    if isinstance(result, str) and result.startswith("./"):
        return str(folder / result[2:])
    return result


def _unpack(data: bytes, folder: Path) -> None:
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(folder, filter="data")


def check_address(address: str, timeout_s: float = 5.0) -> None:
    """Fail in one line, fast, if ``host:port`` does not answer (ray.init would wait for minutes)."""
    if address == "auto":  # Ray's own lookup of a cluster started on this machine
        return
    host, _, port = address.split("://", 1)[-1].rpartition(":")
    if not host or not port.isdigit():
        raise ClusterError(f"--address must be host:port (or ray://host:port, or auto), got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except (OSError, ValueError) as exc:
        raise ClusterError(f"the Ray cluster at {address} does not answer ({exc}); start one with "
                           f"`ray start --head` or leave --address out to run on this machine") from None


def start_ray(address: str | None = None, workers: int | None = None) -> None:
    import ray

    if ray.is_initialized():
        return
    if address:
        check_address(address)
    try:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    except Exception as exc:  # ray raises ConnectionError, RuntimeError, ValueError ... by version
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ClusterError(f"cannot start Ray{' at ' + address if address else ''}: {first}") from None


def run_jobs(jobs: list[Job], destination: Callable[[Job], Path], address: str | None = None,
             workers: int | None = None, on_event: Callable[[str], None] | None = None,
             on_result: Callable[[str, dict], None] | None = None,
             finished: dict | None = None) -> tuple[dict, dict]:
    """({job name: result}, {job name: why it is missing}); every job ends in exactly one of them.
    ``on_result(name, result)`` is called as each job's folder is in place (to keep a record that
    survives an interrupted study). ``finished``: {job name: result} of jobs done before (a resumed
    study's), which satisfy the needs of these and are not run or returned again."""
    import ray

    names = [j.name for j in jobs]
    if len(set(names)) != len(names):
        raise ValueError("two jobs with the same key and seed")
    finished = dict(finished or {})
    unknown = sorted({n for j in jobs for n in j.needs} - set(names) - set(finished))
    if unknown:
        raise ValueError(f"jobs need unknown jobs: {', '.join(unknown)}")
    say = on_event or (lambda message: None)
    start_ray(address, workers)
    task = ray.remote(num_cpus=1, max_retries=RETRIES)(_run_in_folder)
    results: dict = {}
    missing: dict = {}
    waiting = list(jobs)
    running: dict = {}
    started: dict = {}
    capacity = max(1, int(ray.cluster_resources().get("CPU", 1)))
    while waiting or running:
        for job in list(waiting):
            if len(running) >= capacity:  # no more in flight than can run: the next free CPU takes the
                break                     # first ready job of the list, not the last one submitted
            blocked = [n for n in job.needs if n in missing]
            if blocked:
                waiting.remove(job)
                missing[job.name] = f"not run: it needs {', '.join(blocked)}, which is missing"
                say(f"{job.name}: {missing[job.name]}")
            elif all(n in results or n in finished for n in job.needs):
                waiting.remove(job)
                kwargs = job.kwargs({**finished, **results}) if callable(job.kwargs) else job.kwargs
                running[task.remote(job.fn, kwargs)] = job
                started[job.name] = time.perf_counter()
                say(f"{job.name}: queued")
        if not running:
            continue
        done, _ = ray.wait(list(running), num_returns=1)
        for ref in done:
            job = running.pop(ref)
            seconds = time.perf_counter() - started[job.name]
            try:
                result, data = ray.get(ref)
            except Exception as exc:  # RayTaskError (the job raised) or WorkerCrashedError (it died), ...
                missing[job.name] = _why(exc)
                say(f"{job.name}: missing after {seconds:.0f} s: {missing[job.name]}")
                continue
            folder = Path(destination(job))
            _unpack(data, folder)
            results[job.name] = _absolute(result, folder)
            if on_result:
                on_result(job.name, results[job.name])
            say(f"{job.name}: done in {result['job_seconds']:.0f} s ({seconds:.0f} s after it was queued)")
    return results, missing


def _why(exc: BaseException) -> str:
    """One line for a failed job: the job's own exception if it raised, else what happened to its worker."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        text = f"{type(cause).__name__}: {cause}"
    else:
        text = f"{type(exc).__name__}: {exc}"
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    first = lines[0] if lines else type(exc).__name__
    if "WorkerCrashed" in type(exc).__name__ or "died" in first.lower():
        first = f"its worker died (retried {RETRIES}x): {first}"
    return first[:300]


def stop_ray() -> None:
    if "ray" in sys.modules:
        import ray

        if ray.is_initialized():
            ray.shutdown()
