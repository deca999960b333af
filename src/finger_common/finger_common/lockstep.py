"""The lockstep protocol without ROS: the simulator's side, the answerer's side, the pressure limit.

The simulator publishes the state stamped t_k and steps only on a ``pressure_cmd`` stamped t_k;
while it waits it republishes that state every ``republish_period``, and after
``lockstep_timeout`` (``startup_timeout`` before its first step) it holds the last pressure or
fails. An answerer answers each stamp once, when it holds the state and the reference of that
stamp; a republished state gets the same answer again. Time is passed in (wall seconds), so both
sides are tested with a fake clock; the nodes only move messages.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Callable, Mapping

REFUSED = "refused"
"""Verdict of `limit_pressure` for a command that is no pressure (NaN, +-inf)."""
STEP_FAILED = "step_failed"
"""Diagnostics key of a step the simulator could not make (the state kept); its value is the reason."""
STEP_FAILED_MESSAGE = "step failed, state kept: "
REFERENCES_KEPT = 200
"""References an answerer keeps while it waits for their states (older ones are dropped)."""

class Do(StrEnum):
    """What `SimulatorSide` asks its node to do (an Action's ``kind``); a StrEnum, so logs and
    comparisons with the plain words still read as before."""

    WAIT = "wait"
    """nothing yet"""
    CLOCK = "clock"
    """publish /clock (references flow meanwhile)"""
    PUBLISH = "publish"
    """publish the new state"""
    REPUBLISH = "republish"
    """publish the last state again (its command may have been lost)"""
    HOLD = "hold"
    """step with the last pressure: no command within the lockstep timeout (timeout_policy hold)"""
    FAIL = "fail"
    """stop the run, with the message"""
    STEP = "step"
    """step with the command taken"""
    REFUSE = "refuse"
    """a command refused (not finite, or below 0): the state unchanged, the message says why"""
    STALE = "stale"
    """a command not stamped for the current state (or after the run's end): dropped"""
    LATEST = "latest"
    """realtime mode: the latest command is what the next step applies"""


WAIT, CLOCK, PUBLISH, REPUBLISH, HOLD, FAIL = Do.WAIT, Do.CLOCK, Do.PUBLISH, Do.REPUBLISH, Do.HOLD, Do.FAIL
STEP, REFUSE, STALE, LATEST = Do.STEP, Do.REFUSE, Do.STALE, Do.LATEST


def limit_pressure(command: float, previous: float, p_max: float, max_rate: float = 0.0,
                   dt: float = 0.0) -> tuple[float, str]:
    """The pressure the finger gets for ``command`` after ``previous``, and the verdict: '' (as asked),
    'rate', 'min' or 'max' (the limit that clamped it last) or `REFUSED` (NaN or +-inf: apply nothing).

    A refused command still gets its clamped value, so +-inf asks for the bounds of the next step.
    """
    p, why = command, ""
    if max_rate > 0:
        dp = max_rate * dt
        if p > previous + dp or p < previous - dp:
            p, why = min(max(p, previous - dp), previous + dp), "rate"
    if p < 0.0:
        p, why = 0.0, "min"
    elif p > p_max:
        p, why = p_max, "max"
    return p, (why if math.isfinite(command) else REFUSED)


def step_failure(values: Mapping[str, str]) -> str | None:
    """The reason of a failed step in a simulator's diagnostics values, None if the step did not fail."""
    return values.get(STEP_FAILED)


@dataclass(frozen=True)
class Action:
    """One thing the simulator's node must do now (``kind``), with what it needs for it."""

    kind: Do
    pressure: float = math.nan
    message: str = ""
    latency: float = math.nan  # wall s from the state's publication to its command (STEP)


class SimulatorSide:
    """The simulator's rules: when to publish, step, hold or fail, and which commands to take.

    ``settings(name)`` reads lockstep_timeout, startup_timeout, timeout_policy, republish_period and
    start_after_subscribers at each decision, so a node's live parameters act at once. The node
    reports what it did (`published`, `stepped`, `step_failed`, `reset`); stamps are ns, k * dt_ns.
    """

    def __init__(self, settings: Callable[[str], Any], dt_ns: int, now: float, realtime: bool = False):
        self.settings, self.dt_ns, self.created, self.realtime = settings, dt_ns, now, realtime
        self.k = 0
        self.last_pressure = 0.0
        self.counts = dict(refused=0, clamped=0, timeouts=0, stale=0, failures=0)
        self.started = False  # a step was made
        self.done = False
        self.published_at: float | None = None  # first publication of the current state
        self.republished_at = 0.0

    @property
    def stamp(self) -> int:
        return self.k * self.dt_ns

    # ---- decisions ---------------------------------------------------------------------
    def watch(self, now: float, subscribers: Callable[[], int] = lambda: 0) -> Action:
        """What the lockstep loop does at ``now``; ``subscribers()`` counts the state's subscribers."""
        if self.done:
            return Action(WAIT)
        s = self.settings
        if self.published_at is None:
            if subscribers() >= s("start_after_subscribers"):
                return Action(PUBLISH)
            if now - self.created > s("startup_timeout"):
                return self._fail(f"no {s('start_after_subscribers')} subscribers on state within startup_timeout")
            if now - self.republished_at > s("republish_period"):
                self.republished_at = now
                return Action(CLOCK)  # references flow meanwhile
            return Action(WAIT)
        limit = s("lockstep_timeout") if self.started else s("startup_timeout")
        if now - self.published_at > limit:
            self.counts["timeouts"] += 1
            what = f"lockstep timeout: no pressure_cmd for t = {self.stamp * 1e-9:.3f} s within {limit:g} s"
            if s("timeout_policy") == "stop" or not self.started:
                return self._fail(what)
            return Action(HOLD, self.last_pressure, f"{what}; holding {self.last_pressure:g} Pa")
        if now - self.republished_at > s("republish_period"):
            return Action(REPUBLISH)
        return Action(WAIT)

    def on_command(self, stamp: int, value: float, now: float) -> Action:
        """What a ``pressure_cmd`` stamped ``stamp`` [ns] asking ``value`` [Pa] does."""
        if not math.isfinite(value) or value < 0.0:
            self.counts["refused"] += 1
            return Action(REFUSE, value, f"refused pressure command {value!r} Pa (stamp {stamp * 1e-9:.3f} s): "
                                         "must be finite and >= 0; state unchanged")
        if self.realtime:
            return Action(LATEST, value)
        if stamp != self.stamp or self.done:
            self.counts["stale"] += 1
            return Action(STALE, value)
        waited = math.nan if self.published_at is None else now - self.published_at  # nan: a command before any state
        return Action(STEP, value, latency=waited)

    def _fail(self, message: str) -> Action:
        self.done = True
        return Action(FAIL, message=message)

    # ---- what the node did -------------------------------------------------------------
    def published(self, now: float, fresh: bool) -> None:
        if fresh:
            self.published_at = now
        self.republished_at = now

    def stepped(self, applied: float, clamped: bool) -> None:
        self.started = True
        self.k += 1
        self.last_pressure = applied
        if clamped:
            self.counts["clamped"] += 1

    def step_failed(self, reason: str) -> tuple[str, dict[str, str]]:
        """(message, diagnostics values) of a step that failed: the state is kept, and published again."""
        self.counts["failures"] += 1
        return STEP_FAILED_MESSAGE + reason, {STEP_FAILED: reason}

    def reset(self) -> None:
        """The finger is back at rest; time never goes back, so the rest state gets the next stamp."""
        self.last_pressure = 0.0
        self.k += 1


ANGLE_LIMIT = 2 * math.pi
"""[rad] the largest tip angle or reference an answerer believes: a finger does not turn round."""
PREVIEW_LIMIT = 1_000
"""Reference points an answerer reads at most (a bound on the work one message can cause)."""
MESSAGE_BYTES_LIMIT = 65_536
"""Serialized size [bytes] above which a controller node refuses a state or reference unread: a
real one is a few hundred bytes, and turning 10^5 points into Python objects would stall the loop."""
HORIZON_NS = 10_000_000_000
"""A state stamped more than this [ns] ahead of the last answer is from the future (refused, not
adopted: it would make every real state look old); one this far behind it is a restarted
simulator (answered: the loop resynchronises). Closer behind, it is a late duplicate (ignored)."""


def state_problem(stamp: int, theta: float) -> str:
    """Why no finger sends this state ('' if one could): every reader of a run (controllers,
    recorder, evaluation, monitor) refuses what this refuses."""
    if not (math.isfinite(theta) and abs(theta) <= ANGLE_LIMIT) or stamp < 0:
        return f"tip angle {theta!r} rad at stamp {stamp} (no finger's)"
    return ""


def reference_problem(stamp: int, preview: list[float]) -> str:
    """Why no reference publisher sends this reference ('' if one could), as `state_problem`."""
    if len(preview) > PREVIEW_LIMIT:
        return f"{len(preview)} points (at most {PREVIEW_LIMIT})"
    if not preview or not all(math.isfinite(v) and abs(v) <= ANGLE_LIMIT for v in preview) or stamp < 0:
        return (f"values beyond a finger's angles (|theta_r| <= {ANGLE_LIMIT:.3f} rad) "
                f"or not numbers at stamp {stamp}")
    return ""


class Answerer:
    """The controller's rules: answer each state stamp once, with that stamp, once its reference is in.

    ``decide(theta, preview) -> pressure`` is called once per answered stamp (it moves the
    controller's memory); a republished state that was answered gets the same answer again without
    it, and states just older than the last answer are ignored. What no finger sends (NaN, inf,
    beyond `ANGLE_LIMIT`, stamps from the future, references far from the states, an answer that is
    no pressure) is refused and counted in ``refused``: it never reaches the controller's memory.
    Each method returns the (stamp, pressure) to publish, or None. A state of another simulator run
    (``run``: the id a simulator writes in its states' frame) not far ahead of the loop is a new
    simulator, however long the run before it (issue 29); a state of no run id more than `HORIZON_NS` behind
    the last answer is one too (a simulator that names no run, or a replayed clock). Either is
    followed; when it is answered (its reference came too), ``on_restart(seconds back)`` comes first:
    its node clears the controller's memory there, so nothing of the stream answered before (a
    stranger's coherent fake one too) reaches the new loop's answers, and a lone old state clears
    nothing. A state of the loop's own run id behind the last answer is a late copy, never a restart.
    """

    def __init__(self, decide: Callable[[float, list[float]], float], keep: int = REFERENCES_KEPT,
                 on_restart: Callable[[float], None] = lambda seconds_back: None):
        self.decide, self.keep, self.on_restart = decide, keep, on_restart
        self.references: OrderedDict[int, list[float]] = OrderedDict()
        self.pending: tuple[int, float] | None = None
        self.answered: tuple[int, float] | None = None  # (stamp, pressure) of the last answer
        self.run = ""  # the simulator run id of the last answer
        self.latest_state: int | None = None
        self.arrivals = 0  # references received so far; `answered_after`: that count at the last answer
        self.arrival: dict[int, int] = {}
        self.answered_after = 0
        self.refused: dict[str, int] = {}
        self.last_refusal = ""

    def refuse(self, what: str, why: str) -> None:
        """Count a refused input (also one its node refused before reading it)."""
        self.refused[what] = self.refused.get(what, 0) + 1
        self.last_refusal = f"{what} refused: {why}"

    def on_state(self, stamp: int, theta: float, run: str = "") -> tuple[int, float] | None:
        problem = state_problem(stamp, theta)
        if problem:
            self.refuse("state", problem)
            return None
        if (self.answered is not None and run and run != self.run
                and stamp - self.answered[0] <= HORIZON_NS):
            # the explicit signal of a new simulator (which starts at 0: never far ahead): followed
            # whatever the length of the run before; the references
            # that came before the last answer were the old loop's
            for old in [s for s, k in self.arrival.items() if k <= self.answered_after]:
                self.references.pop(old, None)
                self.arrival.pop(old, None)
            self.latest_state = stamp
            self.pending = (stamp, theta, run)
            return self._answer()
        # the loop's time: its last answer; before the first, the state it waits with (so a state
        # from the future sent before the loop starts cannot become the loop's time)
        anchor = self.answered[0] if self.answered is not None else self.latest_state
        if anchor is not None:
            ahead = stamp - anchor
            if ahead > HORIZON_NS:
                self.refuse("state", f"stamp {stamp * 1e-9:.3f} s is {ahead * 1e-9:.0f} s ahead of the loop")
                return None
        if self.answered is not None:
            if ahead == 0:
                return self.answered
            if ahead < 0 and (run or ahead >= -HORIZON_NS):
                return None  # a late duplicate of an older state (of this run: however old)
        self.latest_state = stamp
        self.pending = (stamp, theta, run)
        return self._answer()

    def on_reference(self, stamp: int, preview: list[float]) -> tuple[int, float] | None:
        problem = reference_problem(stamp, preview)
        if problem:
            self.refuse("reference", problem)
            return None
        # near the newest state (a restarted simulator's too) or the last answer (a stranger's
        # state stamped long ago must not make the loop's own references look far)
        near = [t for t in (self.latest_state, self.answered[0] if self.answered else None) if t is not None]
        if near and all(abs(stamp - t) > HORIZON_NS for t in near):
            self.refuse("reference", f"stamp {stamp * 1e-9:.3f} s is far from the loop's "
                                      f"{self.latest_state * 1e-9:.3f} s")
            return None
        self.references[stamp] = preview
        self.arrivals += 1
        self.arrival[stamp] = self.arrivals
        while len(self.references) > self.keep:
            self.arrival.pop(self.references.popitem(last=False)[0], None)
        return self._answer()

    def forget_pending(self) -> None:
        """Drop the state waiting for its reference (the controller's memory was cleared)."""
        self.pending = None

    def _answer(self) -> tuple[int, float] | None:
        if self.pending is None:
            return None
        stamp, theta, run = self.pending
        preview = self.references.get(stamp)
        if preview is None:
            return None
        if self.answered is not None and ((run and run != self.run) or stamp < self.answered[0] - HORIZON_NS):
            # a new loop, told when it is answered: a lone old state (a stranger's) never is
            self.on_restart((self.answered[0] - stamp) * 1e-9)
        pressure = self.decide(theta, preview)
        self.pending = None
        if not math.isfinite(pressure):
            self.refuse("answer", f"the controller's pressure {pressure!r} Pa for stamp {stamp}")
            return None
        self.answered, self.run, self.answered_after = (stamp, pressure), run or self.run, self.arrivals
        return self.answered
