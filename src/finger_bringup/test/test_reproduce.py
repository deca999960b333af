"""`finger reproduce --quick --seeds 2`: trains every row per seed side by side (Ray), runs each on both
references in the ROS graph, and reports Table 5.1, the statistics over seeds, sample efficiency and
the claims, every tracking figure recomputed from a bag."""
import json
import subprocess
import sys

import pytest

from finger_bringup.evaluate import read_run
from finger_bringup.metrics import tracking_metrics

ROWS = ("oracle", "pi", "fmc_ddpg", "fmc_dqn", "fmc_direct")


def _reproduce(tmp_path, *args, timeout=900):
    return subprocess.run([sys.executable, "-m", "finger_bringup.cli", "reproduce", *args, "--name", "r",
                           "--out", str(tmp_path / "runs"), "--bags", str(tmp_path / "bags"),
                           "--results", str(tmp_path / "results")], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow  # about 200-530 s: trains five rows for two seeds and runs each in the graph on two references; the whole of `finger reproduce --quick` is what is under test
@pytest.mark.timeout(1800)  # its own run is allowed 900 s; the suite's 600 s guard is less
def test_reproduce_quick_with_two_seeds_trains_evaluates_from_bags_and_reports(tmp_path):
    done = _reproduce(tmp_path, "--quick", "--seeds", "2", "--plant", "linear", "--only", *ROWS)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    results = tmp_path / "results" / "r"
    report = (results / "report.md").read_text()
    study = json.loads((results / "study.json").read_text())
    assert study["seeds"] == [0, 1] and not study["missing"]
    for key in ROWS:
        seeds = [0] if key in ("oracle", "pi") else [0, 1]  # deterministic rows run once
        assert study["figures"][key]["seeds"] == seeds
        for i, seed in enumerate(seeds):
            for bag, figure in ((tmp_path / "bags" / "r" / f"s{seed}" / key, "mean_abs_deg"),
                                (tmp_path / "bags" / "r" / f"s{seed}" / "stress" / key, "stress_mean_abs_deg")):
                run = read_run(bag)
                assert len(run.t) == 401  # the whole reference, every sample recorded
                m = tracking_metrics(run.t, run.theta, run.theta_ref)
                assert study["figures"][key][figure][i] == pytest.approx(m["mean_abs_deg"], abs=1e-12)
                if seed == 0:
                    assert f"{m['mean_abs_deg']:.5f}" in report  # Table 5.1 of the first seed
                if key == "oracle" and figure == "mean_abs_deg":
                    assert m["max_abs_deg"] < 1e-4  # the floor: the test reference is followable
    table = report.split("## Table 5.1", 1)[1].split("\n## ", 1)[0]
    assert table.index("Feasibility oracle") < table.index("PI controller") < table.index("FMC, direct")
    for section in ("## Over 2 seeds", "### Which differences are significant", "## Sample efficiency",
                    "## The paper's claims", "## Where the time went"):
        assert section in report
    assert "--quick run" in report and (results / "animation_fmc_ddpg.gif").is_file()
    assert (results / "fig_seeds_curves.png").is_file() and (results / "fig_sample_efficiency.png").is_file()
    for key in ("fmc_ddpg", "fmc_dqn"):  # checkpoints after 400 and 800 samples, per seed, as the table says
        assert sorted(study["efficiency"][key]) == ["400", "800"]
        assert len(study["efficiency"][key]["800"]) == 2
        assert (tmp_path / "runs" / "r" / "s1" / key / "checkpoints" / "800.yaml").is_file()
    assert (tmp_path / "runs" / "r" / "s1" / "fmc_dqn" / "fmc_dqn.yaml").is_file()
    assert "cannot tell (too few seeds)" in report  # two seeds decide no claim
    import hashlib

    for key in ROWS:  # every seed's bags with the hash of its recording; the other seeds' also in the report
        for seed in ([0] if key in ("oracle", "pi") else [0, 1]):
            for ref, folder in (("test", f"s{seed}/{key}"), ("stress", f"s{seed}/stress/{key}")):
                entry = study["bags"][f"{key}/s{seed}/{ref}"]
                mcap = next((tmp_path / "bags" / "r" / folder).glob("*.mcap"))
                assert entry["mcap_sha256"] == hashlib.sha256(mcap.read_bytes()).hexdigest()
                assert (entry["mcap_sha256"] in report.split("### The other seeds' bags", 1)[1]) == (seed == 1)
    assert study["figures"]["pi"]["pressure_step_rms_kpa"][0] > 0 and "RMS pressure step, test [kPa]" in report
    import csv

    from finger_bringup.study import checkpoint_samples

    counted = checkpoint_samples(dict(study, curves={f"{k}/s{s}": str(tmp_path / "runs" / "r" / f"s{s}" / k / "curve.csv")
                                                     for k in ("fmc_ddpg", "fmc_dqn") for s in (0, 1)}))
    for key in ("fmc_ddpg", "fmc_dqn"):  # every validation sample counted at each checkpoint
        for seed in (0, 1):
            with (tmp_path / "runs" / "r" / f"s{seed}" / key / "curve.csv").open() as f:
                rows = list(csv.DictReader(f))
            first = next(r for r in rows if int(r["env_steps"]) >= 800)
            assert counted[key]["800"][seed] == int(first["samples"]) == 800 + int(first["validation_samples"]) > 800
    assert "samples with validation" in report
    again = subprocess.run([sys.executable, "-m", "finger_bringup.cli", "reproduce", "--report-only", "--name", "r",
                            "--out", str(tmp_path / "runs"), "--bags", str(tmp_path / "bags" / "r"),
                            "--results", str(tmp_path / "again")], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert (tmp_path / "again" / "r" / "report.md").read_text() == report  # the same report, from the same bags
    assert json.loads((tmp_path / "again" / "r" / "study.json").read_text()) == study


@pytest.mark.parametrize("args, needle", [
    (["--seeds", "0"], "--seeds must be >= 1, got 0"),
    (["--workers", "0"], "--workers must be >= 1, got 0"),
    (["--address", "127.0.0.1:9"], "the Ray cluster at 127.0.0.1:9 does not answer"),
    (["--only", "pid"], "unknown controllers pid"),
    (["--report-only"], "no finished study to report on"),
])
def test_bad_arguments_get_one_line(tmp_path, args, needle):
    done = _reproduce(tmp_path, "--quick", *args, timeout=120)
    assert done.returncode == 2 and needle in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_a_study_resumed_on_another_plant_is_one_line_and_writes_nothing(tmp_path):
    """--reuse of trainings made on the physical finger, asked on the linear plant: one line, and
    the study's folder is left as it was (no new bag, report or plant record)."""
    from finger_bringup.reproduce import PLANT_FILE, study_plant

    runs = tmp_path / "runs" / "r"
    runs.mkdir(parents=True)
    (runs / "trained.json").write_text(json.dumps({"pi/s0": {"file": "./pi.yaml"}}) + "\n")
    (runs / PLANT_FILE).write_text(json.dumps(study_plant("physical")) + "\n")
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    done = _reproduce(tmp_path, "--quick", "--reuse", "--plant", "linear", timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "its trainings were made on another plant ('physical'" in done.stderr
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    (runs / PLANT_FILE).unlink()  # a study that does not record its plant is not resumed either
    done = _reproduce(tmp_path, "--quick", "--reuse", "--plant", "linear", timeout=120)
    assert done.returncode == 2 and "do not record their plant" in done.stderr, done.stderr


def test_a_resumed_study_keeps_every_invocation_in_its_provenance(tmp_path):
    from finger_bringup.reproduce import _invocations
    from finger_bringup.report import _provenance

    assert _invocations(tmp_path, reuse=True) == []  # nothing to resume
    old = dict(command="finger reproduce --seeds 1", date="2026-12-25T01:11:43", git_commit="eaa0b6a", wall_time_s=255.4)
    (tmp_path / "study_inputs.json").write_text(json.dumps({"meta": old}))
    assert _invocations(tmp_path, reuse=True) == [old]  # a study written before invocations were kept: one
    assert _invocations(tmp_path, reuse=False) == []  # a fresh study does not inherit the folder's last one
    later = dict(command="finger reproduce --seeds 3 --reuse", started="2026-12-25T02:39:44", date="2026-12-25T04:00:00",
                 git_commit="4a280f5", wall_time_s=4800.0)
    (tmp_path / "study_inputs.json").write_text(json.dumps({"meta": dict(later, invocations=[old, later])}))
    assert _invocations(tmp_path, reuse=True) == [old, later]
    (tmp_path / "study_inputs.json").write_text("{not json")
    assert _invocations(tmp_path, reuse=True) == []
    text = _provenance(dict(run="r", invocations=[old, later]))
    assert "5055 s in all" in text and "`finger reproduce --seeds 1`" in text and "`finger reproduce --seeds 3 --reuse`" in text


def test_the_recorded_commit_is_the_running_codes_not_the_working_directorys(tmp_path, monkeypatch):
    """A study run from one checkout with another's code (a worktree on PYTHONPATH) records the code's commit."""
    from pathlib import Path

    from finger_bringup import reproduce

    code = Path(reproduce.__file__).resolve().parent
    own = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=code)
    if own.returncode != 0:
        pytest.skip("the package is not in a git checkout here")
    monkeypatch.chdir(tmp_path)  # not a repository
    assert reproduce._git_commit() == own.stdout.strip()


def test_the_direct_fmc_by_the_gradient_is_one_job_for_every_seed_and_by_cma_es_one_a_seed():
    from finger_bringup.reproduce import BUDGETS, _job_name, _jobs, deterministic_rows

    def direct_jobs(budget):
        return [(j.key, j.seed) for j in _jobs(["fmc_direct"], budget, [0, 1, 2], None, (1003,), "linear")
                if j.key == "fmc_direct"]

    full, quick = BUDGETS["full"], BUDGETS["quick"]
    assert full["direct_method"] == "adjoint" and quick["direct_method"] == "cma"
    assert direct_jobs(full) == [("fmc_direct", 0)]  # L-BFGS-B from the PI has no seed: run once
    assert direct_jobs(quick) == [("fmc_direct", 0), ("fmc_direct", 1), ("fmc_direct", 2)]
    assert "fmc_direct" in deterministic_rows(full) and "fmc_direct" not in deterministic_rows(quick)
    assert _job_name("fmc_direct", 2, deterministic_rows(full)) == "fmc_direct/s0"
    assert _job_name("fmc_direct", 2, deterministic_rows(quick)) == "fmc_direct/s2"
    assert _job_name("pi", 2) == "pi/s0" and _job_name("fmc_sac", 2) == "fmc_sac/s2"
    later = [(j.key, j.seed) for j in _jobs(["fmc_direct", "fmc_sac"], full, [3, 4], None, (1003,), "linear")]
    assert sorted(later) == [("fmc_direct", 0), ("fmc_sac", 3), ("fmc_sac", 4), ("pi", 0)]  # --seed 3: the rows keep theirs


def test_the_gradient_ceiling_has_one_cma_es_check_in_a_full_study_and_none_in_a_quick_one():
    from finger_bringup.reproduce import BUDGETS, _job_name, _jobs, deterministic_rows

    full, quick = BUDGETS["full"], BUDGETS["quick"]
    jobs = [j for j in _jobs(["fmc_direct", "fmc_direct_cma"], full, [0, 1, 2], None, (1003,), "linear")]
    checks = [j for j in jobs if j.key == "fmc_direct_cma"]
    assert [(j.key, j.seed) for j in checks] == [("fmc_direct_cma", 0)] and checks[0].needs == ("pi/s0",)
    kwargs = checks[0].kwargs({"pi/s0": {"gains": [2e3, 6.4e5]}})
    assert kwargs["method"] == "cma" and kwargs["evaluations"] == full["direct_check_evaluations"] == 24
    assert kwargs["gains"] == [2e3, 6.4e5]  # from the same PI as the gradient's search
    assert "fmc_direct_cma" in deterministic_rows(full)
    assert _job_name("fmc_direct_cma", 2, deterministic_rows(full)) == "fmc_direct_cma/s0"
    assert not [j for j in _jobs(["fmc_direct_cma"], quick, [0], None, (1003,), "linear") if j.key == "fmc_direct_cma"]
    assert "fmc_direct_cma" not in deterministic_rows(quick)
