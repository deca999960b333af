"""Trainings side by side with Ray (local, two workers): results carried back as folders, a failed
or dead job reported as missing with one line, a dead worker retried, an unreachable cluster refused fast."""
import os
import socket
import sys
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from finger_bringup.parallel import ClusterError, Job, check_address, run_jobs, start_ray, stop_ray  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the jobs below live in this test file
    start_ray(workers=2)
    yield
    stop_ray()


def write(folder: Path, text: str, name: str = "out.txt") -> dict:
    (folder / "sub").mkdir()
    (folder / "sub" / name).write_text(text)
    return dict(file=f"./sub/{name}", text=text, pid=os.getpid())


def fail(folder: Path) -> dict:
    raise ValueError("the weights are NaN at episode 3")


def die_once(folder: Path, marker: str) -> dict:
    if not Path(marker).exists():
        Path(marker).write_text("died")
        os._exit(1)  # as the OOM killer would leave it
    return write(folder, "second try")


def die(folder: Path) -> dict:
    os._exit(1)


def test_jobs_run_and_their_folders_come_back_where_the_driver_wants_them(tmp_path):
    jobs = [Job("a", s, write, dict(text=f"seed {s}")) for s in (0, 1)]
    jobs.append(Job("b", 0, write, needs=("a/s0", "a/s1"),
                    kwargs=lambda done: dict(text=done["a/s0"]["text"] + " + " + done["a/s1"]["text"])))
    results, missing = run_jobs(jobs, lambda job: tmp_path / f"s{job.seed}" / job.key)
    assert not missing and set(results) == {"a/s0", "a/s1", "b/s0"}
    assert Path(results["a/s1"]["file"]) == tmp_path / "s1" / "a" / "sub" / "out.txt"
    assert Path(results["a/s1"]["file"]).read_text() == "seed 1"
    assert Path(results["b/s0"]["file"]).read_text() == "seed 0 + seed 1"
    assert all(r["pid"] != os.getpid() for r in results.values())  # in Ray's workers, not here


def test_a_resumed_study_s_finished_jobs_satisfy_the_needs_of_the_rest(tmp_path):
    # `finger reproduce --reuse` after the PI: the direct FMC needs pi/s0, which is not run again
    earlier = {"a/s0": dict(text="seed 0, from before")}
    jobs = [Job("b", 0, write, needs=("a/s0",), kwargs=lambda done: dict(text=done["a/s0"]["text"] + " + b"))]
    results, missing = run_jobs(jobs, lambda job: tmp_path / job.key, finished=earlier)
    assert not missing and set(results) == {"b/s0"}
    assert Path(results["b/s0"]["file"]).read_text() == "seed 0, from before + b"
    with pytest.raises(ValueError, match="jobs need unknown jobs: a/s0"):
        run_jobs(jobs, lambda job: tmp_path / job.key)


def test_a_failing_job_is_missing_with_its_reason_and_its_dependants_are_not_run(tmp_path):
    jobs = [Job("bad", 0, fail), Job("after", 0, write, dict(text="x"), needs=("bad/s0",)),
            Job("good", 0, write, dict(text="ok"))]
    results, missing = run_jobs(jobs, lambda job: tmp_path / job.key)
    assert set(results) == {"good/s0"}
    assert "ValueError: the weights are NaN at episode 3" in missing["bad/s0"]
    assert "\n" not in missing["bad/s0"]
    assert missing["after/s0"] == "not run: it needs bad/s0, which is missing"


def test_a_dead_worker_is_retried_and_a_job_that_always_dies_is_reported(tmp_path):
    marker = tmp_path / "died-once"
    results, missing = run_jobs([Job("flaky", 0, die_once, dict(marker=str(marker))), Job("dead", 0, die)],
                                lambda job: tmp_path / job.key)
    assert marker.read_text() == "died" and Path(results["flaky/s0"]["file"]).read_text() == "second try"
    assert set(missing) == {"dead/s0"} and "worker died" in missing["dead/s0"]


def test_a_cluster_that_does_not_answer_is_refused_in_one_line_and_fast():
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(ClusterError, match=f"the Ray cluster at 127.0.0.1:{port} does not answer"):
        check_address(f"127.0.0.1:{port}", timeout_s=2.0)
    assert time.monotonic() - t0 < 10
    with pytest.raises(ClusterError, match="--address must be host:port"):
        check_address("nowhere")
