"""The several-seeds part of the reproduction's report: every figure as a mean over seeds with its
95 % bootstrap interval, which differences are significant, the training curves with bands, the
sample-efficiency table, the paper's claims with what decides each, and where the time went.

    write_study(report_md, study, timing)   # appends to report.md, writes study.json and two figures

Every tracking figure is recomputed here from the evaluation bags (``evaluate.read_run``), one per
row, seed and reference; the curves and training budgets come from the trainings' logs; the
sample-efficiency errors were measured in process on the test trajectory (reproduce._efficiency).
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from finger_common.checksum import sha256_of

from .evaluate import _mcap_file, read_run
from .metrics import tracking_metrics
from .report import samples_with_validation
from .statistics import MIN_SEEDS, band, difference, mean_ci

FIGURES = (("mean_abs_deg", "test: average error [deg] (Table 5.1)"),
           ("mean_abs_after_1s_deg", "test: after 1 s [deg]"),
           ("stress_mean_abs_deg", "stress: average error [deg]"))
PAIRS = (("fmc_ddpg", "pi"), ("fmc_ddpg", "fmc_direct"), ("fmc_dqn", "fmc_ddpg"), ("fmc_sac", "fmc_ddpg"),
         ("lstm_closed", "pi"), ("lstm_closed", "lstm_open"), ("fmc_ddpg", "rl_ddpg"), ("fmc_dqn", "rl_dqn"),
         ("fmc_sac", "rl_sac"), ("fmc_direct", "pi"), ("fmc_direct_cma", "fmc_direct"))
"""The differences the paper's claims and the issue's targets turn on (a minus b)."""
PAPER_ROWS = ("pi", "lstm_open", "lstm_closed", "fmc_sac", "fmc_dqn", "fmc_ddpg")


def per_seed_figures(study: dict) -> dict:
    """{row: {figure: [value per seed]}} from the bags."""
    out: dict = {}
    for key in study["keys"]:
        seeds = [study["seeds"][0]] if key in study["deterministic"] else study["seeds"]
        rows = {name: [] for name, _ in FIGURES}
        rows["max_abs_deg"], rows["pressure_step_rms_kpa"], rows["seeds"] = [], [], []
        for seed in seeds:
            test, stress = study["bags"].get(f"{key}/s{seed}/test"), study["bags"].get(f"{key}/s{seed}/stress")
            if not test or not stress:
                continue
            m = _metrics(test)
            rows["mean_abs_deg"].append(m["mean_abs_deg"])
            rows["mean_abs_after_1s_deg"].append(m["mean_abs_after_1s_deg"])
            rows["max_abs_deg"].append(m["max_abs_deg"])
            rows["pressure_step_rms_kpa"].append(m["pressure_step_rms_kpa"])
            rows["stress_mean_abs_deg"].append(_metrics(stress)["mean_abs_deg"])
            rows["seeds"].append(seed)
        out[key] = rows
    return out


def read_rewards(curve) -> list[float]:
    """The mean reward per episode of a training's curve.csv (the paper's reward, unclipped)."""
    with Path(curve).open() as f:
        return [float(row["mean_episode_reward"]) for row in csv.DictReader(f)]


def _metrics(bag) -> dict:
    run = read_run(Path(bag))
    return tracking_metrics(run.t, run.theta, run.theta_ref, run.pressure)


def bag_files(study: dict) -> dict:
    """{row/seed/reference: {bag, mcap, mcap_sha256}} of every evaluation bag of the study: the
    first seed's bags are committed with a report, the others stay on the machine that ran them,
    and these hashes say which recordings the figures were read from."""
    out = {}
    for name, bag in sorted(study["bags"].items()):
        mcap = _mcap_file(Path(bag))
        out[name] = dict(bag=str(bag), mcap=mcap.name, mcap_sha256=sha256_of(mcap, limit=1 << 62))
    return out


def write_study(report: Path, study: dict, timing: dict) -> dict:
    """Append the sections to ``report`` (and write study.json, fig_seeds_curves.png,
    fig_sample_efficiency.png, sample_efficiency.csv beside it); returns what was computed."""
    report = Path(report)
    out = report.parent
    study = dict(study, efficiency={k: {int(n): v for n, v in by_n.items()}  # JSON made the counts strings
                                    for k, by_n in (study.get("efficiency") or {}).items()})
    study["checkpoint_samples"] = checkpoint_samples(study)  # read once: the table, the figure and a claim use it
    figures = per_seed_figures(study)
    estimates = {k: {name: mean_ci(v[name]) for name, _ in FIGURES} for k, v in figures.items()}
    diffs = [(a, b, name, difference(a, figures[a][name], b, figures[b][name]))
             for a, b in PAIRS if a in figures and b in figures for name, _ in FIGURES if name != "mean_abs_after_1s_deg"]
    files = bag_files(study)
    sections = [_table(study, figures, estimates), _differences(study, diffs), _curves(out, study),
                _efficiency(out, study), _claims(study, figures, estimates), _timing(timing, study),
                _seed_bags(study, files)]
    with report.open("a") as f:
        f.write("\n" + "\n".join(s for s in sections if s))
    data = dict(seeds=study["seeds"], figures=figures, missing=study["missing"], efficiency=study["efficiency"],
                timing=timing, bags=files,
                estimates={k: {n: vars(e) for n, e in v.items()} for k, v in estimates.items()},
                differences=[dict(a=a, b=b, figure=n, **vars(d.estimate), significant=d.significant)
                             for a, b, n, d in diffs])
    (out / "study.json").write_text(json.dumps(data, indent=1, default=float) + "\n")
    return data


def _label(study: dict, key: str) -> str:
    return study["labels"].get(key, key)


def _table(study: dict, figures: dict, estimates: dict) -> str:
    n = len(study["seeds"])
    lines = [f"## Over {n} seed{'s' if n != 1 else ''}", "",
             f"Seeds {', '.join(map(str, study['seeds']))}: every learned row trained once per seed (Ray, side by "
             "side) and run on both references in the ROS graph; the oracle and the PI (a grid search) do not "
             "depend on a seed and ran once. Each cell is the mean over seeds with its 95 % bootstrap interval "
             "(scipy.stats.bootstrap, percentile, 4 999 resamples), recomputed from the bags "
             "(`study.json` holds every seed's value).", "",
             "| controller | paper [deg] | seeds | " + " | ".join(t for _, t in FIGURES)
             + " | max error, test [deg] | RMS pressure step, test [kPa] |",
             "|---|---:|---:|" + "---:|" * len(FIGURES) + "---:|---:|"]
    for key in study["keys"]:
        f = figures[key]
        paper = study["paper"].get(key)
        cells = [estimates[key][name].text(3 if name != "mean_abs_after_1s_deg" else 4) for name, _ in FIGURES]
        lines.append(f"| {_label(study, key)} | {'—' if paper is None else f'{paper:.5f}'} | {len(f['seeds'])} | "
                     + " | ".join(cells) + f" | {mean_ci(f['max_abs_deg']).text(2)} | "
                     f"{mean_ci(f['pressure_step_rms_kpa']).text(3)} |")
    if study["missing"]:
        lines += ["", "**Missing trainings** (not in the statistics above; the row's seed count says how many remain):", ""]
        lines += [f"- `{name}`: {why}" for name, why in sorted(study["missing"].items())]
    return "\n".join(lines) + "\n"


def _differences(study: dict, diffs) -> str:
    if not diffs:
        return ""
    lines = ["### Which differences are significant", "",
             "Mean of a minus mean of b over seeds, with the 95 % bootstrap interval of the difference (each "
             "row resampled on its own); significant where the interval excludes 0. With a deterministic row "
             "on one side, only the other is resampled.", "",
             "| a | b | reference | a − b [deg] | 95 % interval | verdict |", "|---|---|---|---:|---|---|"]
    for a, b, name, d in diffs:
        e = d.estimate
        interval = "—" if not math.isfinite(e.low) else f"[{e.low:+.4f}, {e.high:+.4f}]"
        verdict = d.verdict().replace(a, _label(study, a))
        lines.append(f"| {_label(study, a)} | {_label(study, b)} | {'stress' if name.startswith('stress') else 'test'} "
                     f"| {e.mean:+.4f} | {interval} | {verdict} |")
    return "\n".join(lines) + "\n"


def _curves(out: Path, study: dict) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_row: dict = {}
    for name, path in study["curves"].items():
        key = name.split("/")[0]
        try:
            by_row.setdefault(key, []).append(read_rewards(path))
        except OSError:
            continue
    if not by_row:
        return ""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, title, keys in ((axes[0], "Fig. 1.1: plain RL", [k for k in by_row if k.startswith("rl_")]),
                            (axes[1], "Fig. 5.9: FMCs", [k for k in by_row if k.startswith("fmc_")])):
        for key in keys:
            mean, low, high = band(by_row[key])
            episodes = np.arange(1, len(mean) + 1)
            (line,) = ax.plot(episodes, -mean, lw=1.4, label=f"{_label(study, key)} ({len(by_row[key])} seeds)")
            ax.fill_between(episodes, -high, -low, color=line.get_color(), alpha=0.2)
        ax.set_yscale("log")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("training episode")
        ax.grid(alpha=0.3, which="both")
        if keys:
            ax.legend(fontsize=8)
    axes[0].set_ylabel("−(mean reward per step), log scale (down is better)")
    fig.tight_layout()
    fig.savefig(out / "fig_seeds_curves.png", dpi=110)
    plt.close(fig)
    return ("### Training curves over seeds\n\n![Fig. 1.1 and 5.9 over seeds](fig_seeds_curves.png)\n\n"
            "*The mean reward per step of each episode (the paper's reward, unclipped), mean over seeds with its "
            "95 % bootstrap band.*\n")


def checkpoint_samples(study: dict) -> dict:
    """{row: {checkpoint: [samples with validation, per seed]}}: what each training had run on the
    plant when it passed that checkpoint, its validation runs counted (curve.csv's ``samples`` at
    the first episode that reached it; a row without a curve, the LSTM, ran nothing else)."""
    out: dict = {}
    for key, by_n in study["efficiency"].items():
        seeds = [s for s in study["seeds"] if f"{key}/s{s}" in study["curves"]]
        rows = {}
        for seed in seeds:
            try:
                with Path(study["curves"][f"{key}/s{seed}"]).open() as f:
                    rows[seed] = [(int(r["env_steps"]), int(r["samples"])) for r in csv.DictReader(f)]
            except (OSError, KeyError, ValueError):
                rows[seed] = None
        out[key] = {}
        for n in by_n:
            if not seeds:
                out[key][n] = [float(int(n))] * len(by_n[n])
                continue
            totals = [next((total for steps, total in rows[s] if steps >= int(n)), None) if rows[s] else None for s in seeds]
            out[key][n] = [float(t) for t in totals if t is not None]
    return out


def _efficiency(out: Path, study: dict) -> str:
    eff = study["efficiency"]
    if not eff:
        return ""
    counts = sorted({int(n) for v in eff.values() for n in v})
    with_validation = study["checkpoint_samples"]
    with (out / "sample_efficiency.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["key", "samples", "seed_errors_deg", "mean_deg", "low_deg", "high_deg"])
        for key, by_n in eff.items():
            for n, values in by_n.items():
                e = mean_ci(values)
                w.writerow([key, n, " ".join(f"{v:.5f}" for v in values), e.mean, e.low, e.high])
    lines = ["## Sample efficiency", "",
             "The test trajectory's average error [deg] of what each training would have returned had it stopped "
             "after that many samples (the best controller by the validation objective so far, kept as a "
             "checkpoint during the one training, not a rerun), run in process; for the closed-loop LSTM, "
             f"models trained on that many samples ({study['lstm_samples']} is the row above). "
             "Mean over seeds [95 % interval]; `sample_efficiency.csv` has every seed.", "",
             "| controller | " + " | ".join(f"{n:,}".replace(",", " ") for n in counts) + " |",
             "|---|" + "---:|" * len(counts)]
    for key, by_n in eff.items():
        cells = [mean_ci(by_n[n]).text(3) if n in by_n else "" for n in counts]
        lines.append(f"| {_label(study, key)} | " + " | ".join(cells) + " |")
    lines += ["", "The same checkpoints in **samples with validation**: the plant steps each training had run "
              "when it passed the checkpoint, its validation runs included (mean over seeds; the LSTM validates "
              "on nothing but its own samples). The figure's x axis is these.", "",
              "| controller | " + " | ".join(f"{n:,}".replace(",", " ") for n in counts) + " |",
              "|---|" + "---:|" * len(counts)]
    for key, by_n in with_validation.items():
        cells = [f"{np.mean(by_n[n]):,.0f}".replace(",", " ") if by_n.get(n) else "" for n in counts]
        lines.append(f"| {_label(study, key)} | " + " | ".join(cells) + " |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for key, by_n in eff.items():
        ns = [n for n in sorted(by_n) if with_validation[key].get(n)]
        stats = [mean_ci(by_n[n]) for n in ns]
        xs = [float(np.mean(with_validation[key][n])) for n in ns]
        (line,) = ax.plot(xs, [s.mean for s in stats], marker="o", ms=3, label=_label(study, key),
                          ls="--" if key.startswith(("rl_", "lstm")) else "-")
        lows = [s.low if math.isfinite(s.low) else s.mean for s in stats]
        highs = [s.high if math.isfinite(s.high) else s.mean for s in stats]
        ax.fill_between(xs, lows, highs, color=line.get_color(), alpha=0.15)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("samples with validation (plant steps)")
    ax.set_ylabel("test average error [deg]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig_sample_efficiency.png", dpi=110)
    plt.close(fig)
    lines += ["", "![sample efficiency](fig_sample_efficiency.png)", ""]
    return "\n".join(lines)


def _claims(study: dict, figures: dict, estimates: dict) -> str:
    lines = ["## The paper's claims", "",
             "Each claim, decided by the figures above (means over seeds, 95 % intervals of the differences; "
             "'significant' as in the differences table).", "",
             "| claim | reference | verdict | what decides it |", "|---|---|---|---|"]
    for name, ref in (("mean_abs_deg", "test"), ("stress_mean_abs_deg", "stress")):
        for claim, verdict, why in _claims_on(study, figures, estimates, name):
            lines.append(f"| {claim} | {ref} | {verdict} | {why} |")
    for claim, verdict, why in _efficiency_claims(study):
        lines.append(f"| {claim} | test | {verdict} | {why} |")
    return "\n".join(lines) + "\n"


def _verdict(d, better: bool = True) -> str:
    """A claim that a is better (lower) than b, given the difference a - b."""
    s = d.significant
    if s is None:
        return "cannot tell (too few seeds)"
    if not s:
        return "not shown (no significant difference)"
    return "reproduced" if (d.estimate.mean < 0) == better else "not reproduced"


def _mean(estimates: dict, key: str, name: str) -> float:
    return estimates[key][name].mean if key in estimates else math.nan


def _claims_on(study: dict, figures: dict, estimates: dict, name: str):
    rows = [k for k in PAPER_ROWS if k in figures and figures[k][name]]
    paper = study["paper"]
    if len(rows) >= 2:
        agree = reversed_ = unclear = 0
        for i, a in enumerate(rows):
            for b in rows[i + 1:]:
                d = difference(a, figures[a][name], b, figures[b][name])
                expected = paper[a] < paper[b]  # the paper says a beats b
                if d.significant and (d.estimate.mean < 0) == expected:
                    agree += 1
                elif d.significant:
                    reversed_ += 1
                else:
                    unclear += 1
        total = agree + reversed_ + unclear
        verdict = ("reproduced" if agree == total else "not reproduced" if reversed_ > agree
                   else "not shown (no significant difference)" if agree == 0 else "partly")
        if len(study["seeds"]) < MIN_SEEDS:
            verdict = "cannot tell (too few seeds)"
        ours = ", ".join(f"{_label(study, k)} {_mean(estimates, k, name):.3f}"
                         for k in sorted(rows, key=lambda k: _mean(estimates, k, name)))
        yield ("accuracy ranking of Table 5.1", verdict,
               f"of {total} pairs, {agree} significantly in the paper's order, {reversed_} significantly reversed, "
               f"{unclear} not significant; ours: {ours}")
    if "fmc_ddpg" in rows and len(rows) >= 2:
        others = [k for k in rows if k != "fmc_ddpg"]
        ds = [difference("fmc_ddpg", figures["fmc_ddpg"][name], k, figures[k][name]) for k in others]
        best = all(d.estimate.mean < 0 for d in ds)
        verdict = ("cannot tell (too few seeds)" if len(study["seeds"]) < MIN_SEEDS else
                   "reproduced" if best and all(d.significant for d in ds) else "partly" if best
                   else "not reproduced")
        beaten = [k for k, d in zip(others, ds) if d.estimate.mean < 0 and d.significant]
        yield ("FMC-DDPG is the most accurate controller", verdict,
               f"FMC-DDPG {_mean(estimates, 'fmc_ddpg', name):.3f} deg; significantly better than "
               f"{', '.join(_label(study, k) for k in beaten) or 'none'} of {len(others)}")
    for a, b, claim in (("lstm_closed", "pi", "the closed-loop LSTM beats the PI"),
                        ("lstm_closed", "lstm_open", "the closed-loop LSTM beats the open-loop LSTM")):
        if a in rows and b in rows:
            d = difference(a, figures[a][name], b, figures[b][name])
            yield (claim, _verdict(d), f"{_mean(estimates, a, name):.3f} vs {_mean(estimates, b, name):.3f} deg, difference "
                                   f"{d.estimate.mean:+.3f} [{d.estimate.low:+.3f}, {d.estimate.high:+.3f}]")


def _validated(study: dict, key: str, n: int) -> str:
    """'k samples with validation' at a row's checkpoint n, mean over seeds."""
    totals = study["checkpoint_samples"].get(key, {}).get(n)
    return f"{np.mean(totals):.0f} with validation" if totals else "validation not recorded"


def _efficiency_claims(study: dict):
    eff, training = study["efficiency"], study["training"]

    def at(key, n):
        return eff.get(key, {}).get(n)

    if at("fmc_ddpg", 400) and at("lstm_closed", study["lstm_samples"]):
        d = difference("fmc_ddpg", at("fmc_ddpg", 400), "lstm_closed", at("lstm_closed", study["lstm_samples"]))
        verdict = ("cannot tell (too few seeds)" if d.significant is None else
                   "reproduced" if not d.significant or d.estimate.mean < 0 else "not reproduced")
        yield ("the FMC needs 400 samples where the LSTM needs 20 000", verdict,
               f"FMC-DDPG after 400 samples ({_validated(study, 'fmc_ddpg', 400)}) "
               f"{np.mean(at('fmc_ddpg', 400)):.3f} deg, closed-loop LSTM on "
               f"{study['lstm_samples']} samples {np.mean(at('lstm_closed', study['lstm_samples'])):.3f} deg "
               f"(difference {d.estimate.mean:+.3f} [{d.estimate.low:+.3f}, {d.estimate.high:+.3f}])")
    for algorithm in ("ddpg", "dqn", "sac"):
        a, b = f"fmc_{algorithm}", f"rl_{algorithm}"
        sa = [samples_with_validation(training[f"{a}/s{s}"]) for s in study["seeds"] if f"{a}/s{s}" in training]
        sb = [samples_with_validation(training[f"{b}/s{s}"]) for s in study["seeds"] if f"{b}/s{s}" in training]
        ea, eb = at(a, 4000), at(b, 4000)
        if ea and eb:
            d = difference(a, ea, b, eb)
            samples = (f"; samples to the kept weights, validation counted, {np.mean(sa):.0f} vs {np.mean(sb):.0f}"
                       if sa and sb else "")
            yield (f"FMC-{algorithm.upper()} learns faster than plain {algorithm.upper()}", _verdict(d),
                   f"test error after 4 000 samples {np.mean(ea):.3f} vs {np.mean(eb):.3f} deg "
                   f"(difference {d.estimate.mean:+.3f} [{d.estimate.low:+.3f}, {d.estimate.high:+.3f}]){samples}")
    for algorithm in ("ddpg", "dqn", "sac"):
        key = f"rl_{algorithm}"
        curves = [c for name, c in study["curves"].items() if name.startswith(f"{key}/")]
        if not curves:
            continue
        rewards = [read_rewards(path) for path in curves]
        n = min(len(r) for r in rewards)
        if n < 20:
            continue
        last, before = [np.mean(r[n - 10:n]) for r in rewards], [np.mean(r[n - 20:n - 10]) for r in rewards]
        d = difference("last", last, "before", before)
        yield (f"plain {algorithm.upper()} has not converged (paper: after 250 episodes)",
               "not tested at 250 episodes",
               f"ours ran {n} episodes; mean reward of the last 10 minus the 10 before: {d.estimate.mean:+.4f} "
               f"[{d.estimate.low:+.4f}, {d.estimate.high:+.4f}] ({'still rising' if d.significant and d.estimate.mean > 0 else 'no significant change'})")


def _timing(timing: dict, study: dict) -> str:
    if not timing:
        return ""
    names = dict(oracle_floors_s="the oracle's floors on the validation references",
                 training_s="trainings (Ray, side by side)", evaluation_s="evaluation runs in the ROS graph (bags)",
                 sample_efficiency_s="sample-efficiency runs (in process)", total_s="in all")
    lines = ["## Where the time went", "",
             "The last invocation's parts; a training it reused ran in an earlier one (the provenance lists every "
             "invocation with its wall time).", "", "| part | wall time [s] |", "|---|---:|"]
    lines += [f"| {names.get(k, k)} | {v:.0f} |" for k, v in timing.items()]
    by_row: dict = {}
    for name, seconds in (study.get("job_seconds") or {}).items():
        if seconds:
            by_row.setdefault(name.split("/")[0], []).append(float(seconds))
    if by_row:
        total = sum(sum(v) for v in by_row.values())
        lines += ["", "The trainings' own time (each on one core; two or more at a time):", "",
                  "| training | jobs | mean per job [s] | sum [s] | share |", "|---|---:|---:|---:|---:|"]
        for key, v in sorted(by_row.items(), key=lambda kv: -sum(kv[1])):
            lines.append(f"| {key} | {len(v)} | {np.mean(v):.0f} | {sum(v):.0f} | {100 * sum(v) / total:.0f} % |")
        lines.append(f"| all | {sum(len(v) for v in by_row.values())} | | {total:.0f} | 100 % |")
    return "\n".join(lines) + "\n"


def _seed_bags(study: dict, files: dict) -> str:
    """Every seed's bags but the first's (those are the report's "Bags" section) with their hashes."""
    first = study["seeds"][0]
    others = {name: f for name, f in files.items() if name.split("/")[1] != f"s{first}"}
    if not others:
        return ""
    lines = ["### The other seeds' bags", "",
             f"The statistics above also read these bags. A committed report keeps seed {first}'s bags alone "
             "(under “Bags”), so these hashes say which recordings the other seeds' figures came from; "
             "`study.json` holds every bag's hash.", "",
             "| controller | seed | reference | bag | sha256 of its .mcap file |", "|---|---:|---|---|---|"]
    for seed in study["seeds"][1:]:
        for key in study["keys"]:
            for ref in ("test", "stress"):
                f = others.get(f"{key}/s{seed}/{ref}")
                if f:
                    lines.append(f"| {_label(study, key)} | {seed} | {ref} | `{f['bag']}` | `{f['mcap_sha256']}` |")
    return "\n".join(lines) + "\n"
