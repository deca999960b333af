"""The checks of a finished soak, from the rules in finger_bringup.soak_checks."""
from __future__ import annotations

import math
import os

from finger_bringup.soak_checks import StampTracker, coverage, memory_trend, merge_intervals, read_bag, value_at, window_rates

from .nodes import DT_NS
from .run import Soak


def recovery_times(soak: Soak) -> None:
    """For each controller or reference fault: the first diagnostic after the restart in which the
    simulator had answered steps again (step - timeouts grew by 2 or more since the kill). For a recorder:
    the new bag's first state."""
    for fault in soak.faults:
        d = soak.observer.diag[fault.finger.ns]
        if fault.kind in ("controller", "reference") and fault.successor is not None:
            t, answered = d["t"], [s - h for s, h in zip(d["step"], d["timeouts"])]
            after_kill = [i for i, ti in enumerate(t) if ti >= fault.t]
            if not after_kill:
                continue
            base = answered[after_kill[0]]
            for i in after_kill:
                if t[i] >= fault.successor.started and answered[i] >= base + 2:
                    fault.recovered = t[i]
                    break


def judge(soak: Soak) -> tuple[list[dict], dict]:
    """Every check as {name, ok, detail}, and the numbers behind them for the report."""
    facts = {"fingers": {}, "bags": [], "memory": [], "rates": {}}
    recovery_times(soak)
    checks = bag_checks(soak, facts)  # the others read the bags' facts, the rate the recorders' recovery
    for check in (live_check, bad_commands_check, hostile_check, recovery_check, memory_check, rate_check,
                  processes_check):
        checks.append(check(soak, facts))
    return checks, facts


def bag_checks(soak: Soak, facts: dict) -> list[dict]:
    """Bags readable, each continuous, and together covering the run."""
    bag_problems, cover_problems, coverage_rows = [], [], []
    for f in soak.fingers:
        checked = []
        for inst in (i for i in f.instances if i.role == "recorder"):
            # a recorder that was killed, or died, left its bag unclosed: repaired as a user would
            unclosed = inst.how == "SIGKILL" or not (inst.bag / "metadata.yaml").is_file()
            bc = read_bag(inst.bag, f.ns, DT_NS, killed=unclosed)
            checked.append(bc)
            facts["bags"].append((f, inst, bc))
            if not bc.readable:
                bag_problems.append(f"{inst.bag}: " + "; ".join(bc.errors))
            if bc.states is not None and not bc.states.continuous:
                cover_problems.append(f"{inst.bag}: " + "; ".join(bc.states.problems()))
        final = soak.observer.diag[f.ns]["done_step"]
        cov = coverage([(bc.states or StampTracker(DT_NS), bc.killed) for bc in checked], final, DT_NS)
        cover_problems += [f"{f.ns}: {p}" for p in cov.problems]
        facts["fingers"][f.ns] = dict(final_step=final, coverage=cov, bags=checked)
        coverage_rows.append((f, cov))
    n_bags = len(facts["bags"])
    n_repaired = sum(1 for _, _, bc in facts["bags"] if bc.killed)
    n_msgs = sum(bc.messages for _, _, bc in facts["bags"])
    unrec = sum(c.unrecorded_steps for _, c in coverage_rows)
    windows = sum(len(c.unrecorded) for _, c in coverage_rows)
    return [dict(name="bags readable", ok=not bag_problems and n_bags > 0,
                 detail="; ".join(bag_problems) or
                 f"{n_bags} bags ({n_repaired} repaired after SIGKILL): every one opened by rosbags' Reader "
                 f"with all {n_msgs} messages deserialised, and by read_run"),
            dict(name="no step lost or duplicated (bags)", ok=not cover_problems,
                 detail="; ".join(cover_problems) or
                 f"every bag continuous at dt; consecutive bags disjoint, from step 0 to each simulator's final "
                 f"step; {unrec} steps unrecorded in {windows} windows, each after a killed recorder")]


def live_check(soak: Soak, facts: dict) -> dict:
    """The observer's own view of every state, against the simulator's counter."""
    obs, live_problems = soak.observer, []
    for f in soak.fingers:
        tr, final = obs.states[f.ns], obs.diag[f.ns]["done_step"]
        live_problems += [f"{f.ns}: {p}" for p in tr.problems()]
        if tr.first is not None and tr.first != 0:
            live_problems.append(f"{f.ns}: the observer's first state is step {tr.steps(tr.first)}")
        if final is not None and tr.steps(tr.last) != final:
            live_problems.append(f"{f.ns}: the observer's last state is step {tr.steps(tr.last)}, "
                                 f"the simulator made {final}")
        steps = list(obs.diag[f.ns]["step"])
        if any(b < c for b, c in zip(steps[1:], steps)):
            live_problems.append(f"{f.ns}: the simulator's step counter went back")
    return dict(name="no step lost or duplicated (live observer)", ok=not live_problems,
                detail="; ".join(live_problems) or
                "the soak's own subscriber saw every step of every simulator, 0..K at dt, repeats byte-identical "
                "republications, K equal to the simulator's count")


def bad_commands_check(soak: Soak, facts: dict) -> dict:
    bad = []
    for f in soak.fingers:
        refused = int(soak.observer.diag[f.ns]["last"].get("refused", -1))
        facts["fingers"][f.ns]["refused"] = refused
        if refused != soak.sent[f.ns]["refusable"]:
            bad.append(f"{f.ns}: sent {soak.sent[f.ns]['refusable']} NaN/inf/negative commands, "
                       f"simulator refused {refused}")
    total = sum(s["refusable"] for s in soak.sent.values())
    return dict(name="bad commands refused", ok=not bad,  # a fault-free soak sends none and refuses none
                detail="; ".join(bad) or (f"{total} NaN/inf/negative commands sent, as many refused (the state "
                                          f"untouched); huge ones clamped or stale" if total
                                          else "none sent, none refused"))


JUDGED_WITHIN = 5.0
"""Seconds after a hostile fault in which the loop must show it was ridden out."""


def hostile_check(soak: Soak, facts: dict) -> dict:
    """A stranger's inputs, flood or replay: refused, and the loop not stalled by it (20 or more
    steps answered, not held, in the JUDGED_WITHIN s after; the timeouts there are reported)."""
    problems, counts = [], {}
    for fault in (fa for fa in soak.faults if fa.kind in ("bad_inputs", "flood", "replay")):
        where = f"{fault.finger.ns} {fault.kind} at {fault.t - soak.t0:.1f} s"
        counts[fault.kind] = counts.get(fault.kind, 0) + 1
        if any(fa.finger is fault.finger and fa.kind in ("controller", "reference")
               and 0 <= fa.t - fault.t < JUDGED_WITHIN for fa in soak.faults):
            counts[fault.kind] -= 1  # a loop node was killed right after: the loop's pause is that kill's
            continue
        problems += [f"{where}: {p}" for p in loop_held(soak, fault)]
        if fault.kind == "bad_inputs":
            problems += [f"{where}: {p}" for p in inputs_refused(soak, fault)]
        elif fault.kind == "replay":
            try:
                out, _ = fault.player.communicate(timeout=60)
            except Exception as exc:
                problems.append(f"{where}: finger play did not end ({exc})")
                continue
            if fault.player.returncode == 0 or "is already published by" not in out:
                problems.append(f"{where}: finger play was not refused (exit {fault.player.returncode}): "
                                f"{out.strip().splitlines()[-1:] or ''}")
    judged = ", ".join(f"{n} {k}" for k, n in counts.items()) or "none"
    held = sum(fa.timeouts_after for fa in soak.faults)
    return dict(name="hostile inputs ridden out", ok=not problems,
                detail="; ".join(problems) or f"{judged}: every bad input refused by the controller, every replay "
                                               f"refused by finger play, 20 or more steps answered in the "
                                               f"{JUDGED_WITHIN:g} s after each ({held} lockstep timeouts there)")


def loop_held(soak: Soak, fault) -> list[str]:
    d = soak.observer.diag[fault.finger.ns]
    inside = [i for i, t in enumerate(d["t"]) if fault.t <= t <= fault.t + JUDGED_WITHIN]
    before = [i for i, t in enumerate(d["t"]) if t < fault.t]
    if not inside or not before:
        return ["no simulator diagnostics around it"]
    i0, i1 = before[-1], inside[-1]
    fault.timeouts_after = int(d["timeouts"][i1] - d["timeouts"][i0])
    # steps made, not "no timeout": a loaded machine (a fresh-clone CI run) had one 1 s timeout after
    # a flood that the loop then rode out; what the fault must not do is stall the loop
    answered = (d["step"][i1] - d["timeouts"][i1]) - (d["step"][i0] - d["timeouts"][i0])
    if answered < 20:
        return [f"only {answered:.0f} answered steps in the {JUDGED_WITHIN:g} s after it"]
    return []


def inputs_refused(soak: Soak, fault) -> list[str]:
    """The controller's own counts rose by what was sent (counted from 0 by the instance then running)."""
    ctl = next((i for i in fault.finger.instances if i.role == "controller" and i.started <= fault.t
                and (i.ended is None or i.ended > fault.t)), None)
    t, states, refs = soak.observer.refused_inputs[fault.finger.ns]
    base = [k for k in range(len(t)) if ctl is not None and ctl.started <= t[k] < fault.t]
    s0, r0 = (states[base[-1]], refs[base[-1]]) if base else (0.0, 0.0)
    after = [k for k in range(len(t)) if fault.t <= t[k] <= fault.t + JUDGED_WITHIN]
    if any(states[k] >= s0 + fault.sent[0] and refs[k] >= r0 + fault.sent[1] for k in after):
        return []
    seen = f"{states[after[-1]] - s0:.0f} states, {refs[after[-1]] - r0:.0f} references" if after else "no report"
    return [f"sent {fault.sent[0]} states and {fault.sent[1]} references to refuse, the controller reported {seen}"]


def recovery_check(soak: Soak, facts: dict) -> dict:
    """Each restart back within --recover-within; a recorder's at its new bag's first state."""
    a, late = soak.args, []
    for fault in soak.faults:
        if fault.kind == "recorder" and fault.successor is not None:
            bc = next((bc for _, i, bc in facts["bags"] if i is fault.successor), None)
            if bc is not None and bc.states is not None and bc.states.first_time_ns is not None:
                fault.recovered = (bc.states.first_time_ns - soak.wall_epoch_ns) / 1e9
        if fault.kind in ("controller", "recorder", "reference"):
            if fault.recovered is None:
                late.append(f"{fault.finger.ns} {fault.kind} at {fault.t - soak.t0:.1f} s never recovered")
            elif fault.recovered - fault.t > a.recover_within:
                late.append(f"{fault.finger.ns} {fault.kind} at {fault.t - soak.t0:.1f} s took "
                            f"{fault.recovered - fault.t:.1f} s")
    rec = [fa.recovered - fa.t for fa in soak.faults if fa.recovered is not None]
    return dict(name="every restart recovered", ok=not late,
                detail="; ".join(late) or (f"{len(rec)} restarts, back after {min(rec):.1f}-{max(rec):.1f} s "
                                           f"(limit {a.recover_within:g} s)" if rec else "no restart"))


def memory_check(soak: Soak, facts: dict) -> dict:
    """The RSS of the long-lived processes, fitted after the warm-up."""
    a, mem_bad = soak.args, []
    long_lived = [i for f in soak.fingers for i in f.instances if i.number == 1 and i.how == "end"]
    series = [(i.name, i.pid, i.rss_t, i.rss_kb, i.cpu_s) for i in long_lived]
    series.append(("soak.py (observer, injector)", os.getpid(), *soak.self_rss))
    for name, pid, ts, kb, cpu in series:
        trend = memory_trend(ts, kb, soak.t0 + a.warmup)
        if trend is not None and len(ts) > 1:
            trend["cpu_pct"] = 100.0 * (cpu[-1] - cpu[0]) / (ts[-1] - ts[0])
        facts["memory"].append((name, pid, trend))
        if trend is None:
            mem_bad.append(f"{name}: too few samples after the warm-up")
        elif trend["growth_pct_per_10min"] >= a.rss_limit_pct:
            mem_bad.append(f"{name}: {trend['slope_kb_per_min']:+.0f} kB/min = "
                           f"{trend['growth_pct_per_10min']:+.2f} % per 10 min")
    worst = max((tr["growth_pct_per_10min"] for _, _, tr in facts["memory"] if tr), default=math.nan)
    return dict(name="memory flat", ok=not mem_bad,
                detail=("; ".join(mem_bad) + f" (limit {a.rss_limit_pct:g} % per 10 min)") if mem_bad else
                f"{len(series)} processes alive the whole run, worst {worst:+.2f} % per 10 min after the "
                f"{a.warmup:g} s warm-up (limit {a.rss_limit_pct:g} %)")


def rate_check(soak: Soak, facts: dict) -> dict:
    """Every window's rate outside the outages, against the first window's."""
    a, rate_bad = soak.args, []
    for f in soak.fingers:
        rows = finger_rates(soak, f)
        facts["rates"][f.ns] = dict(rows=rows, outages=merge_intervals(outages(soak, f)))
        if not rows or rows[0]["net"] is None:
            rate_bad.append(f"{f.ns}: no full first window")
            continue
        ref = rows[0]["net"]
        for r in rows[1:]:
            if r["net"] is not None and r["net"] < a.rate_min_fraction * ref:
                rate_bad.append(f"{f.ns}: {r['net']:.0f} steps/s in the window at {r['start']:.0f} s, "
                                f"{r['net'] / ref:.2f} of the first window's {ref:.0f}")
    ratios = [r["net"] / v["rows"][0]["net"] for v in facts["rates"].values() if v["rows"] and v["rows"][0]["net"]
              for r in v["rows"][1:] if r["net"] is not None]
    held = (f"every {a.rate_window:g} s window's rate outside outages at least {min(ratios):.2f} of the first "
            f"window's (limit {a.rate_min_fraction:g})") if ratios else "no windows"
    return dict(name="loop rate held", ok=not rate_bad and bool(ratios), detail="; ".join(rate_bad) or held)


def outages(soak: Soak, f) -> list[tuple[float, float]]:
    """A controller or reference publisher down, from the kill to its recovery (or the end)."""
    return [(fa.t, fa.recovered if fa.recovered is not None else soak.t_end) for fa in soak.faults
            if fa.finger is f and fa.kind in ("controller", "reference")]


def finger_rates(soak: Soak, f) -> list[dict]:
    """The finger's rate windows, each with the simulator's CPU per step: what a slower loop would come from."""
    a, d = soak.args, soak.observer.diag[f.ns]
    rows = window_rates(d["t"], d["step"], soak.t0, soak.t_stop, a.rate_window, outages(soak, f))
    sim = next(i for i in f.instances if i.role == "finger_sim")
    for r in rows:
        w0, w1 = soak.t0 + r["start"], soak.t0 + r["start"] + a.rate_window
        cpu = value_at(sim.rss_t, sim.cpu_s, w1) - value_at(sim.rss_t, sim.cpu_s, w0) if len(sim.rss_t) > 1 else 0
        usable = r["steps"] > 0 and len(sim.rss_t) > 1 and r["outage_s"] == 0  # holds would inflate it
        r["sim_cpu_ms_per_step"] = 1e3 * cpu / r["steps"] if usable else None
    return rows


def processes_check(soak: Soak, facts: dict) -> dict:
    proc = soak.unexpected + soak.stop_problems
    return dict(name="processes", ok=not proc,
                detail="; ".join(proc) or "no node exited by itself; simulators ended cleanly at max_steps, "
                                          "recorders closed their bags on SIGINT; no process left")
