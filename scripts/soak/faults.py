"""The faults: when they come, on which finger, and when the killed node is back."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
from pathlib import Path
from dataclasses import dataclass
from typing import TYPE_CHECKING

from finger_bringup.soak_checks import has_recorded

from finger_common.paths import child_env

from .nodes import Finger, Instance
from .observer import FLOOD, HUGE_VALUE

if TYPE_CHECKING:
    from .run import Soak

FAULT_KINDS = ("controller", "recorder", "reference", "bad_commands", "bad_inputs", "flood", "replay")
FAULT_WEIGHTS = (3, 2, 2, 2, 2, 1, 1)
HOSTILE = ("bad_inputs", "flood", "replay")
"""Faults from a stranger in the namespace, judged by what the loop did next: they come to a finger
whose nodes are all up (a restart's lockstep timeouts would look like the fault's)."""
REPLAY_BAG = Path(__file__).resolve().parents[2] / "bags" / "pi_reference"
"""The committed bag a replay fault plays into a live namespace (from /finger, by --remap)."""


@dataclass(eq=False)
class Fault:
    """One fault; a kill's victim and successor are the stopped and the restarted instance."""

    t: float
    """Soak time [s] of the kill (or of the burst)."""
    finger: Finger
    kind: str
    detail: str
    back_seen: bool = False
    """Whether the successor was seen back live (one fault at a time per finger)."""
    victim: Instance | None = None
    restart_due: float | None = None
    """Soak time [s] at which the successor starts."""
    successor: Instance | None = None
    recovered: float | None = None
    """Soak time [s] at which the successor was back, by the checks' rule."""
    sent: tuple[int, int] = (0, 0)
    """What a bad-inputs fault sent to be refused: (states, references)."""
    step_before: int | None = None
    """The loop's newest step when a hostile fault came."""
    player: subprocess.Popen | None = None
    timeouts_after: int = 0
    """Lockstep timeouts in the 5 s after a hostile fault (reported, judged by the steps made)."""
    """A replay fault's `finger play`, refused (we hope) by the time the soak judges."""


def fault_schedule(rng: random.Random, start: float, stop: float, every: float) -> list[tuple[float, str]]:
    """Fault times roughly `every` s apart in [start, stop); every kind comes once before any repeats."""
    times, i = [], 0
    while True:
        t = start + every * (i + 0.5) + rng.uniform(-every / 3, every / 3)
        if t >= stop:
            break
        times.append(t)
        i += 1
    first = list(FAULT_KINDS)
    rng.shuffle(first)
    kinds = first + rng.choices(FAULT_KINDS, weights=FAULT_WEIGHTS, k=max(0, len(times) - len(first)))
    return list(zip(times, kinds))


def recorded(inst: Instance, ns: str) -> bool:
    """Whether a recorder's bag holds a state in a complete record (a kill now leaves something to read)."""
    return has_recorded(inst.bag / f"{inst.bag.name}_0.mcap", f"{ns}/state")


def inject(soak: Soak, kind: str) -> bool:
    """Inject one fault on a random finger that can take it; False when none can (yet)."""
    t = soak.t()
    busy = {fa.finger for fa in soak.faults if fa.victim is not None and not back(soak, fa)}
    candidates = [f for f in soak.fingers if f not in busy or kind == "bad_commands"]
    if kind in HOSTILE:
        candidates = [f for f in candidates if f.current.get("controller") is not None]
    if kind == "recorder":  # a recorder killed before a state reached its file leaves nothing to read
        candidates = [f for f in candidates if f.current.get("recorder") is not None
                      and recorded(f.current["recorder"], f.ns)]
    if not candidates:
        return False
    f = soak.rng.choice(candidates)
    if kind in HOSTILE:
        fault = hostile(soak, f, kind, t)
    else:
        fault = send_bad_commands(soak, f, t) if kind == "bad_commands" else kill(soak, f, kind, t)
    soak.faults.append(fault)
    return True


def send_bad_commands(soak: Soak, f: Finger, t: float) -> Fault:
    refusable, huge = soak.observer.send_bad_commands(f.ns)
    soak.sent[f.ns]["refusable"] += refusable
    soak.sent[f.ns]["huge"] += huge
    fault = Fault(t, f, "bad_commands", f"{refusable} refusable (NaN, inf, -inf, -1000 Pa) + {huge} huge "
                                        f"({HUGE_VALUE:g} Pa)")
    soak.say(f"{f.ns}: bad commands: {fault.detail}")
    return fault


def hostile(soak: Soak, f: Finger, kind: str, t: float) -> Fault:
    """A stranger's messages into the live loop: bad inputs to the controller, a flood of commands,
    or a bag replayed into the namespace (which `finger play` must refuse)."""
    fault = Fault(t, f, kind, "", step_before=soak.observer.last_step(f.ns))
    if kind == "bad_inputs":
        fault.sent = soak.observer.send_bad_inputs(f.ns)
        fault.detail = f"{fault.sent[1]} references (NaN, inf, 1e300 rad) into the controller, a /clock 50 000 s ahead"
    elif kind == "flood":
        fault.detail = f"{soak.observer.flood(f.ns)} commands of {FLOOD} stamped where no step waits, at once"
    else:
        cmd = [sys.executable, "-m", "finger_bringup.cli", "play", str(REPLAY_BAG), "--remap", f"/finger:={f.ns}"]
        fault.player = subprocess.Popen(cmd, env={**os.environ, **child_env()}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, text=True)
        fault.detail = f"finger play {REPLAY_BAG.name} --remap /finger:={f.ns} (into the live loop)"
    soak.say(f"{f.ns}: {kind}: {fault.detail}")
    return fault


def kill(soak: Soak, f: Finger, kind: str, t: float) -> Fault:
    """Stop the finger's node of this kind (SIGKILL; a reference publisher half the time SIGINT), its restart due."""
    victim = f.current[kind]
    sig = signal.SIGKILL if kind != "reference" or soak.rng.random() < 0.5 else signal.SIGINT
    how = "SIGKILL" if sig == signal.SIGKILL else "SIGINT"
    pause = soak.rng.uniform(*soak.args.restart_pause)
    f.end(victim, how, soak.epoch, sig=sig)
    fault = Fault(t, f, kind, f"{how} {victim.name}, restart after {pause:.1f} s", victim=victim,
                  restart_due=soak.t() + pause)
    soak.pending.append(fault)
    soak.say(f"{f.ns}: {fault.detail}")
    return fault


def all_back(soak: Soak) -> bool:
    """Every restarted node has taken over, or the last one is past --recover-within (then the check fails)."""
    waiting = [fa for fa in soak.faults if fa.victim is not None and not back(soak, fa)]
    return not waiting or soak.t() > max(fa.t for fa in waiting) + soak.args.recover_within


def back(soak: Soak, fault: Fault) -> bool:
    """Whether a killed node's successor has taken over (seen live): one fault at a time per finger,
    so each recovery time belongs to one fault."""
    if fault.back_seen or fault.successor is None:
        return fault.back_seen
    if fault.kind == "recorder":
        fault.back_seen = recorded(fault.successor, fault.finger.ns)
        return fault.back_seen
    d = soak.observer.diag[fault.finger.ns]
    t, step, held = d["t"], d["step"], d["timeouts"]
    before = next((i for i in range(len(t) - 1, -1, -1) if t[i] < fault.successor.started), None)
    if before is not None:
        fault.back_seen = (step[-1] - held[-1]) - (step[before] - held[before]) >= 2
    return fault.back_seen
