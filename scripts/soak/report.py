"""The soak's report (soak.md) and its summary (soak.json)."""
from __future__ import annotations

import math
import os
import platform
import statistics
import sys
from pathlib import Path

from finger_bringup.soak_checks import md_table

from .run import Soak


def spread(values) -> str:
    """min/median/max, or dashes."""
    return "/".join(fmt(x) for x in ((min(values), statistics.median(values), max(values)) if values else (None,) * 3))


def fmt(x, spec=".0f"):
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def report(soak: Soak, checks: list[dict], facts: dict) -> str:
    lines = checks_section(soak, checks)
    for section in (fingers_section, faults_section, bags_section, memory_section, rate_section):
        lines += section(soak, facts)
    return "\n".join(lines + RULES)


def checks_section(soak: Soak, checks: list[dict]) -> list[str]:
    a = soak.args
    ok = all(c["ok"] for c in checks)
    failed = [c["name"] for c in checks if not c["ok"]]
    return [f"# Soak {a.stamp}: {'PASS' if ok else 'FAIL (' + ', '.join(failed) + ')'}", "",
            f"{len(soak.fingers)} fingers ({', '.join(f'`{f.ns}` {f.controller}' for f in soak.fingers)}), "
            f"{(soak.t_stop - soak.t0) / 60:.2f} min of lockstep after start-up, {len(soak.faults)} faults "
            f"(seed {a.seed}); machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}; "
            f"DDS domain {os.environ.get('ROS_DOMAIN_ID')}. Bags under `{a.bags}`, logs under `{a.out / 'logs'}`.", "",
            f"Command: `{' '.join([Path(sys.argv[0]).name] + sys.argv[1:])}`", "",
            "## Checks", "",
            md_table(["check", "result", "detail"],
                     [(c["name"], "PASS" if c["ok"] else "**FAIL**", c["detail"]) for c in checks], "lll"), ""]


def fingers_section(soak: Soak, facts: dict) -> list[str]:
    rows = []
    for f in soak.fingers:
        last, ff = soak.observer.diag[f.ns]["last"], facts["fingers"][f.ns]
        rows.append((f.ns, f.controller, fmt(ff["final_step"], "d"), last.get("timeouts", "–"), last.get("refused", "–"),
                     last.get("clamped", "–"), last.get("stale", "–"), last.get("failures", "–"),
                     f"{last.get('latency_median_ms', '–')} / {last.get('latency_p99_ms', '–')}", len(ff["bags"]),
                     ff["coverage"].unrecorded_steps))
    return ["## Fingers", "",
            md_table(["finger", "controller", "steps K", "held steps (timeouts)", "refused", "clamped", "stale",
                      "solver failures", "latency median / p99 [ms]", "bags", "unrecorded steps"], rows), "",
            "Held steps are the simulator's lockstep timeouts (`timeout_policy: hold`: it stepped with the last "
            "pressure while a controller or reference publisher was down): expected, counted, not failed.", ""]


def faults_section(soak: Soak, facts: dict) -> list[str]:
    rows = []
    for fault in soak.faults:
        back = "–" if fault.recovered is None else f"{fault.recovered - fault.t:.1f}"
        rows.append((f"{fault.t - soak.t0:.1f}", fault.finger.ns, fault.kind, fault.detail, back))
    return ["## Faults", "", md_table(["t [s]", "finger", "fault", "what", "back after [s]"], rows, "rllll"), "",
            "“Back after”: a controller or reference restart is back at the first diagnostic after it in which the "
            "simulator had answered steps again; a recorder at the first state in its new bag.", ""]


def bags_section(soak: Soak, facts: dict) -> list[str]:
    rows = []
    for f, inst, bc in facts["bags"]:
        st = bc.states
        rows.append((f"`{inst.bag.relative_to(soak.args.bags)}`", inst.how, "yes" if bc.killed else "no",
                     fmt(bc.repaired.get("bytes_discarded") if bc.repaired else None, "d") if bc.repaired else "–",
                     bc.messages, st.distinct if st else 0, st.republished if st else 0,
                     f"{st.steps(st.first)}..{st.steps(st.last)}" if st and st.first is not None else "–",
                     bc.read_run_samples, "ok" if bc.readable and st and st.continuous
                     else "; ".join(bc.errors + (st.problems() if st else []))))
    return ["## Bags", "", md_table(["bag", "recorder ended", "repaired", "bytes discarded", "messages", "states",
                                     "republished", "steps", "read_run samples", "status"], rows, "lllrrrrrrl"), ""]


def memory_section(soak: Soak, facts: dict) -> list[str]:
    a, rows = soak.args, []
    for name, pid, tr in facts["memory"]:
        if tr is None:
            rows.append((name, pid, "–", "–", "–", "–", "–", "–"))
            continue
        rows.append((name, pid, tr["samples"], f"{tr['start_kb'] / 1024:.1f}", f"{tr['end_kb'] / 1024:.1f}",
                     f"{tr['slope_kb_per_min']:+.1f}", f"{tr['growth_pct_per_10min']:+.3f}",
                     fmt(tr.get("cpu_pct"))))
    return ["## Memory of the long-lived processes", "",
            f"VmRSS from /proc/<pid>/status every {a.rss_every:g} s; a least-squares line through the samples after the "
            f"{a.warmup:g} s warm-up; flat when the growth it predicts over 10 min is below {a.rss_limit_pct:g} % of "
            f"the RSS at the start of the fit. Long-lived: the simulators and every first process never restarted, "
            f"and this script.", "",
            md_table(["process", "pid", "samples", "start RSS [MB]", "end RSS [MB]", "slope [kB/min]",
                      "growth per 10 min [%]", "CPU [% of a core]"], rows), "",
            "The simulator's latency statistics use a bounded window (finger_sim.sim_node.LATENCY_WINDOW "
            "steps): it adds nothing after its first minute.", "", *shm_lines(soak)]


def shm_lines(soak: Soak) -> list[str]:
    """Fast DDS's shared memory before and after: a SIGKILLed node's segment is removed by its launcher."""
    if "end" not in soak.shm:
        return []
    (f0, b0, z0), (f1, b1, z1) = soak.shm["start"], soak.shm["end"]
    kills = sum(1 for fa in soak.faults if fa.detail.startswith("SIGKILL"))
    return [f"Fast DDS's /dev/shm: {f0} files, {b0 / 2**20:.1f} MB, {z0} zombie segments at the start; "
            f"{f1} files, {b1 / 2**20:.1f} MB, {z1} zombie segments after every node stopped, across {kills} "
            f"SIGKILLs (each launcher runs `fastdds shm clean` after a node of its died by a signal).", ""]


def rate_section(soak: Soak, facts: dict) -> list[str]:
    a, rows = soak.args, []
    for f in soak.fingers:
        v = facts["rates"][f.ns]
        rws = v["rows"]
        gross = [r["gross"] for r in rws]
        net = [r["net"] for r in rws if r["net"] is not None]
        first = rws[0]["net"] if rws else None
        later = [r["net"] for r in rws[1:] if r["net"] is not None]
        cpu = [r["sim_cpu_ms_per_step"] for r in rws if r.get("sim_cpu_ms_per_step") is not None]
        rows.append((f.ns, len(rws), spread(gross), spread(net),
                     fmt(first), fmt(min(later) / first if later and first else None, ".2f"),
                     f"{sum(b - a_ for a_, b in v['outages']):.1f}",
                     f"{fmt(cpu[0], '.2f')} → {fmt(cpu[-1], '.2f')}" if cpu else "–"))
    return ["## Loop rate", "",
            f"Steps per wall second from the simulator's step counter in /diagnostics, in {a.rate_window:g} s windows "
            f"from the start of the loops; net: outside the outages (a controller or reference publisher down until "
            f"the first answered step), judged against the first, fault-free window (limit {a.rate_min_fraction:g}).", "",
            md_table(["finger", "windows", "gross min/median/max [steps/s]", "net min/median/max [steps/s]",
                      "first window [steps/s]", "worst later / first", "outages [s]",
                      "simulator CPU per step, first → last window [ms]"], rows), "",
            md_table(["window from [s]"] + [f"{f.ns} net steps/s (sim CPU per step)" for f in soak.fingers],
                     per_window_rows(soak, facts)), ""]


def per_window_rows(soak: Soak, facts: dict) -> list[tuple]:
    """One row a window, one cell a finger: its net rate and the simulator's CPU per step."""
    per_window = []
    for i in range(max((len(v["rows"]) for v in facts["rates"].values()), default=0)):
        cells = []
        for f in soak.fingers:
            rws = facts["rates"][f.ns]["rows"]
            cpu = rws[i].get("sim_cpu_ms_per_step") if i < len(rws) else None
            cells.append("–" if i >= len(rws) else fmt(rws[i]["net"]) + (f" ({cpu:.2f} ms)" if cpu is not None else ""))
        start = next(v["rows"][i]["start"] for v in facts["rates"].values() if i < len(v["rows"]))
        per_window.append((f"{start:.0f}", *cells))
    return per_window


RULES = [
    "## Rules", "",
    "- *Bag continuity*: in log order each new state stamp is the previous one + dt; a repeated stamp must be "
    "byte-identical (the simulator republishing the state it waits on), otherwise it is a step taken twice.",
    "- *Coverage*: the bags of a finger, in recording order, hold disjoint stamp ranges; the first starts at "
    "step 0 and the last ends at the simulator's final step K (its `done after K steps` diagnostic); "
    "unrecorded steps between two bags are allowed only after a recorder that was SIGKILLed (from its last "
    "complete chunk to the next recorder's first state).",
    "- *Live observer*: the soak's own state subscriber, alive the whole run, must see 0..K by the same rule.",
    "- *Bad commands*: the simulator's `refused` count equals the NaN, ±inf and negative commands sent.",
    "- *Flat memory* and *loop rate*: as stated in their sections.", ""]


def summary_json(soak: Soak, checks: list[dict], facts: dict) -> dict:
    return dict(
        ok=all(c["ok"] for c in checks), checks=checks,
        faults=[dict(t=fa.t - soak.t0, finger=fa.finger.ns, kind=fa.kind, detail=fa.detail,
                     recovered_after=None if fa.recovered is None else fa.recovered - fa.t) for fa in soak.faults],
        bags=[dict(path=str(inst.bag), killed=bc.killed, readable=bc.readable, messages=bc.messages,
                   first_step=bc.states.steps(bc.states.first) if bc.states else None,
                   last_step=bc.states.steps(bc.states.last) if bc.states else None) for _, inst, bc in facts["bags"]],
        fingers={ns: dict(final_step=v["final_step"], unrecorded_steps=v["coverage"].unrecorded_steps,
                          held_steps=int(soak.observer.diag[ns]["last"].get("timeouts", -1)), refused=v.get("refused"))
                 for ns, v in facts["fingers"].items()},
        memory=[dict(process=n, pid=p, **(tr or {})) for n, p, tr in facts["memory"]],
        shm={k: dict(files=v[0], bytes=v[1], zombie_segments=v[2]) for k, v in soak.shm.items()},
        rates={ns: v["rows"] for ns, v in facts["rates"].items()},
        diagnostics={ns: dict(t=[round(x - soak.t0, 3) for x in d["t"]], step=list(d["step"]),
                              timeouts=list(d["timeouts"])) for ns, d in soak.observer.diag.items()},
        rss={i.name: dict(t=[round(x - soak.t0, 2) for x in i.rss_t], kb=list(i.rss_kb))
             for f in soak.fingers for i in f.instances})
