"""The lockstep protocol without ROS, on a fake clock: the simulator's side, the answerer's side and
the pressure limit they share with the simulator core and the topic backend."""
from __future__ import annotations

import math

import pytest

from finger_common import lockstep as ls

DT_NS = 50_000_000
SETTINGS = dict(lockstep_timeout=1.0, startup_timeout=60.0, timeout_policy="hold", republish_period=0.2,
                start_after_subscribers=0)
T0 = 1000.0  # the fake clock's start (wall seconds)


def simulator(**settings):
    values = {**SETTINGS, **settings}
    return ls.SimulatorSide(values.__getitem__, DT_NS, T0), values


def running(**settings):
    """A simulator side whose first state went out at T0 and that made one step at T0 + 0.1."""
    side, values = simulator(**settings)
    assert side.watch(T0).kind == ls.PUBLISH
    side.published(T0, fresh=True)
    act = side.on_command(0, 5e3, T0 + 0.1)
    assert act.kind == ls.STEP and act.pressure == 5e3 and act.latency == pytest.approx(0.1)
    side.stepped(5e3, clamped=False)
    side.published(T0 + 0.1, fresh=True)
    return side, values


# ---- the pressure limit ----------------------------------------------------------------
@pytest.mark.parametrize("command, expected", [
    (3e3, (3e3, "")), (-5.0, (0.0, "min")), (2e4, (1e4, "max")), (1e4, (1e4, "")), (0.0, (0.0, "")),
])
def test_the_limit_clamps_to_the_range(command, expected):
    assert ls.limit_pressure(command, 0.0, 1e4) == expected


def test_the_rate_limit_acts_first_and_the_range_last():
    # 1e4 Pa/s over 0.05 s: 500 Pa a step
    assert ls.limit_pressure(2e4, 0.0, 1e4, 1e4, 0.05) == (500.0, "rate")
    assert ls.limit_pressure(1e3, 2e3, 1e4, 1e4, 0.05) == (1500.0, "rate")
    assert ls.limit_pressure(2.2e3, 2e3, 1e4, 1e4, 0.05) == (2.2e3, "")
    assert ls.limit_pressure(-1.0, 200.0, 1e4, 1e4, 0.05) == (0.0, "min")  # rate, then the range
    assert ls.limit_pressure(2e4, 9.8e3, 1e4, 1e4, 0.05) == (1e4, "max")
    assert ls.limit_pressure(2e4, 0.0, 1e4, 0.0, 0.05) == (1e4, "max")  # no rate limit


def test_a_command_that_is_no_pressure_is_refused_and_infinity_still_gives_the_bounds():
    value, verdict = ls.limit_pressure(math.nan, 1e3, 1e4)
    assert verdict == ls.REFUSED and math.isnan(value)
    assert ls.limit_pressure(math.inf, 2e3, 1e4, 1e4, 0.05) == (2.5e3, ls.REFUSED)
    assert ls.limit_pressure(-math.inf, 2e3, 1e4, 1e4, 0.05) == (1.5e3, ls.REFUSED)
    assert ls.limit_pressure(-math.inf, 2e3, 1e4) == (0.0, ls.REFUSED)


# ---- the simulator's side ----------------------------------------------------------------
def test_the_first_state_waits_for_subscribers_and_the_clock_keeps_going():
    side, _ = simulator(start_after_subscribers=2)
    assert side.watch(T0 + 0.1, lambda: 1).kind == ls.CLOCK
    assert side.watch(T0 + 0.2, lambda: 1).kind == ls.WAIT  # the clock goes out every republish_period
    assert side.watch(T0 + 0.35, lambda: 1).kind == ls.CLOCK
    assert side.watch(T0 + 0.4, lambda: 2).kind == ls.PUBLISH


def test_too_few_subscribers_within_the_startup_timeout_fail():
    side, _ = simulator(start_after_subscribers=3)
    act = side.watch(T0 + 60.5, lambda: 1)
    assert act.kind == ls.FAIL and act.message == "no 3 subscribers on state within startup_timeout"
    assert side.done and side.watch(T0 + 61.0, lambda: 3).kind == ls.WAIT


def test_a_waiting_state_is_republished_every_republish_period():
    side, _ = running()
    assert side.watch(T0 + 0.2).kind == ls.WAIT
    assert side.watch(T0 + 0.31).kind == ls.REPUBLISH
    side.published(T0 + 0.31, fresh=False)
    assert side.watch(T0 + 0.5).kind == ls.WAIT
    assert side.watch(T0 + 0.52).kind == ls.REPUBLISH
    side.published(T0 + 0.52, fresh=False)
    assert side.published_at == T0 + 0.1  # the wait still counts from the first publication


def test_a_timeout_holds_the_last_pressure():
    side, _ = running()
    act = side.watch(T0 + 1.2)
    assert act.kind == ls.HOLD and act.pressure == 5e3
    assert act.message == "lockstep timeout: no pressure_cmd for t = 0.050 s within 1 s; holding 5000 Pa"
    assert side.counts["timeouts"] == 1 and not side.done


def test_a_timeout_fails_under_the_stop_policy():
    side, _ = running(timeout_policy="stop")
    act = side.watch(T0 + 1.2)
    assert act.kind == ls.FAIL and act.message == "lockstep timeout: no pressure_cmd for t = 0.050 s within 1 s"
    assert side.done and side.counts["timeouts"] == 1


def test_the_policy_is_read_at_each_decision():
    side, values = running()
    values["timeout_policy"] = "stop"  # a live parameter set meanwhile
    assert side.watch(T0 + 1.2).kind == ls.FAIL


def test_no_first_command_within_the_startup_timeout_fails_even_when_holding():
    side, _ = simulator(startup_timeout=5.0)
    side.watch(T0)
    side.published(T0, fresh=True)
    assert side.watch(T0 + 4.9).kind == ls.REPUBLISH  # the lockstep_timeout of 1 s does not apply yet
    act = side.watch(T0 + 5.1)
    assert act.kind == ls.FAIL and act.message.startswith("lockstep timeout: no pressure_cmd for t = 0.000 s within 5 s")


def test_commands_for_another_stamp_are_stale_and_counted():
    side, _ = running()
    assert side.on_command(0, 1e3, T0 + 0.2).kind == ls.STALE  # the state just left
    assert side.on_command(2 * DT_NS, 1e3, T0 + 0.2).kind == ls.STALE  # a stamp not reached
    assert side.counts["stale"] == 2
    assert side.on_command(DT_NS, 1e3, T0 + 0.3).kind == ls.STEP
    side.done = True
    assert side.on_command(DT_NS, 1e3, T0 + 0.3).kind == ls.STALE


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -1.0])
def test_a_command_that_is_not_a_finite_pressure_is_refused_and_counted(bad):
    side, _ = running()
    act = side.on_command(DT_NS, bad, T0 + 0.2)
    assert act.kind == ls.REFUSE and side.counts["refused"] == 1 and side.counts["stale"] == 0
    assert act.message == (f"refused pressure command {bad!r} Pa (stamp 0.050 s): must be finite and >= 0; "
                           "state unchanged")
    assert side.stamp == DT_NS


def test_realtime_takes_the_latest_command_whatever_its_stamp():
    side = ls.SimulatorSide(SETTINGS.__getitem__, DT_NS, T0, realtime=True)
    assert side.on_command(7 * DT_NS, 3e3, T0) == ls.Action(ls.LATEST, 3e3)
    assert side.on_command(0, math.nan, T0).kind == ls.REFUSE


def test_a_step_moves_the_stamp_and_counts_clamps():
    side, _ = running()
    assert side.k == 1 and side.stamp == DT_NS and side.started and side.last_pressure == 5e3
    side.stepped(1e4, clamped=True)
    assert side.stamp == 2 * DT_NS and side.counts["clamped"] == 1


def test_a_failed_step_keeps_the_stamp_and_says_so_in_a_diagnostics_key():
    side, _ = running()
    message, values = side.step_failed("Newton did not converge in 1 iterations")
    assert message == "step failed, state kept: Newton did not converge in 1 iterations"
    assert ls.step_failure(values) == "Newton did not converge in 1 iterations"
    assert ls.step_failure({"step": "3", "failures": "0"}) is None
    assert side.counts["failures"] == 1 and side.stamp == DT_NS
    side.published(T0 + 0.4, fresh=True)  # the kept state goes out again: its wait starts anew
    assert side.watch(T0 + 1.3).kind == ls.REPUBLISH
    assert side.on_command(DT_NS, 5e3, T0 + 1.3).kind == ls.STEP


def test_a_reset_gives_the_rest_state_the_next_stamp():
    side, _ = running()
    side.reset()
    assert side.stamp == 2 * DT_NS and side.last_pressure == 0.0


def test_a_command_before_any_state_has_no_latency():
    side, _ = simulator(start_after_subscribers=1)
    act = side.on_command(0, 1e3, T0)
    assert act.kind == ls.STEP and math.isnan(act.latency)


# ---- the answerer's side -----------------------------------------------------------------
class Controller:
    """A controller whose memory is the number of answers it made."""

    def __init__(self):
        self.calls = []

    def __call__(self, theta, preview):
        self.calls.append((theta, preview))
        return 1e3 * len(self.calls)


def test_each_stamp_is_answered_once_with_its_own_stamp():
    c = Controller()
    a = ls.Answerer(c)
    assert a.on_reference(0, [0.1, 0.2]) is None  # no state yet
    assert a.on_state(0, 0.0) == (0, 1e3)
    assert a.on_reference(DT_NS, [0.2, 0.3]) is None
    assert a.on_state(DT_NS, 0.05) == (DT_NS, 2e3)
    assert c.calls == [(0.0, [0.1, 0.2]), (0.05, [0.2, 0.3])]


def test_a_republished_state_gets_the_same_answer_without_touching_memory():
    c = Controller()
    a = ls.Answerer(c)
    a.on_reference(0, [0.1])
    assert a.on_state(0, 0.0) == (0, 1e3)
    assert a.on_state(0, 0.0) == (0, 1e3)
    assert a.on_state(0, 0.0) == (0, 1e3)
    assert len(c.calls) == 1


def test_older_states_are_ignored():
    c = Controller()
    a = ls.Answerer(c)
    a.on_reference(DT_NS, [0.1])
    a.on_reference(0, [0.0])
    assert a.on_state(DT_NS, 0.0) == (DT_NS, 1e3)
    assert a.on_state(0, 0.0) is None  # a late duplicate of a state already left
    assert a.pending is None and len(c.calls) == 1


def test_a_reference_after_its_state_releases_the_answer():
    c = Controller()
    a = ls.Answerer(c)
    assert a.on_state(0, 0.3) is None
    assert a.on_reference(DT_NS, [9.0]) is None  # another stamp's reference
    assert a.on_reference(0, [0.5, 0.6]) == (0, 1e3)
    assert c.calls == [(0.3, [0.5, 0.6])]
    assert a.on_reference(0, [0.5, 0.6]) is None  # answered already: nothing pending


def test_the_reference_cache_is_bounded_oldest_out():
    c = Controller()
    a = ls.Answerer(c, keep=3)
    for k in range(5):
        a.on_reference(k * DT_NS, [float(k)])
    assert list(a.references) == [2 * DT_NS, 3 * DT_NS, 4 * DT_NS]
    assert a.on_state(0, 0.0) is None  # its reference was dropped: it waits
    assert a.on_state(2 * DT_NS, 0.0) == (2 * DT_NS, 1e3)
    assert ls.Answerer(c).keep == ls.REFERENCES_KEPT == 200


def test_forgetting_the_pending_state_after_a_memory_reset():
    c = Controller()
    a = ls.Answerer(c)
    a.on_state(0, 0.0)
    a.forget_pending()
    assert a.on_reference(0, [0.1]) is None and c.calls == []


@pytest.mark.parametrize("theta", [float("nan"), float("inf"), -float("inf"), 7.0, -1e300])
def test_a_state_no_finger_sends_is_refused_and_never_reaches_the_controller(theta):
    c = Controller()
    a = ls.Answerer(c)
    a.on_reference(0, [0.1])
    assert a.on_state(0, theta) is None
    assert a.refused == {"state": 1} and c.calls == []
    assert a.on_state(0, 0.2) == (0, 1e3), "the real state is still answered"


@pytest.mark.parametrize("preview", [[float("nan"), 0.1], [1e300], [0.1, float("inf")], [], [0.1] * 1001])
def test_a_reference_no_finger_follows_is_refused_and_the_real_one_kept(preview):
    c = Controller()
    a = ls.Answerer(c)
    a.on_reference(0, [0.1, 0.2])
    assert a.on_reference(0, preview) is None
    assert a.refused == {"reference": 1}
    assert a.on_state(0, 0.0) == (0, 1e3) and c.calls == [(0.0, [0.1, 0.2])]


def test_a_state_from_the_future_is_refused_not_adopted():
    """Adopted, it would make every real state look old and stall the loop for good."""
    c = Controller()
    a = ls.Answerer(c)
    for k in range(3):
        a.on_reference(k * DT_NS, [0.1])
    assert a.on_state(0, 0.0) == (0, 1e3)
    assert a.on_state(50_000 * 10**9, 0.3) is None and a.refused == {"state": 1}
    assert a.on_state(DT_NS, 0.0) == (DT_NS, 2e3)
    assert a.on_reference(50_000 * 10**9, [0.1]) is None and a.refused == {"state": 1, "reference": 1}


def test_a_state_from_the_future_before_the_first_answer_does_not_become_the_loops_time():
    """A stranger's state 50 000 s ahead, sent before the loop starts (bench_attack.py's flood had
    it adopted: every real reference then looked far from the loop, and no state was answered)."""
    c = Controller()
    a = ls.Answerer(c)
    future = 50_000 * 10**9
    assert a.on_state(future, 0.3) is None  # nothing to tell it by yet: it waits for its reference
    assert a.on_state(0, 0.0) is None  # the real one, 50 000 s back, is followed
    assert a.on_state(future, 0.3) is None and a.refused == {"state": 1}
    assert a.on_reference(0, [0.1]) == (0, 1e3) and c.calls == [(0.0, [0.1])]


def test_a_state_stamped_long_ago_does_not_make_the_loops_references_look_far():
    c = Controller()
    a = ls.Answerer(c)
    t = 100 * 10**9
    a.on_reference(t, [0.1])
    assert a.on_state(t, 0.0) == (t, 1e3)
    assert a.on_state(0, 0.5) is None  # 100 s back: a restart, as far as anyone can tell; waits
    assert a.on_reference(t + DT_NS, [0.1]) is None and a.refused == {}  # the loop's next one is kept
    assert a.on_state(t + DT_NS, 0.0) == (t + DT_NS, 2e3)


def test_a_restarted_simulator_is_followed_but_a_late_duplicate_is_not():
    c = Controller()
    a = ls.Answerer(c)
    a.on_reference(30 * 10**9, [0.1])
    a.on_reference(30 * 10**9 - DT_NS, [0.1])
    a.on_reference(0, [0.2])
    assert a.on_state(30 * 10**9, 0.0) == (30 * 10**9, 1e3)
    assert a.on_state(30 * 10**9 - DT_NS, 0.0) is None, "a late duplicate"
    assert a.on_state(0, 0.0) == (0, 2e3), "30 s back: the simulator was reset"


def test_a_followed_restart_is_told_once_it_is_answered_and_nothing_else_is():
    """on_restart (where a node clears its controller's memory) hears of an answered state far
    behind the last answer, with how far, before the controller decides; not of the next step, a
    republished state, a late duplicate, or a lone old state without its reference (a stranger's:
    clearing the memory there would change the run)."""
    backs = []

    def decide(theta, preview):
        return 1e3 * (len(backs) + 1)  # which side of on_restart the controller decided on

    a = ls.Answerer(decide, on_restart=backs.append)
    t = 100 * 10**9
    a.on_reference(t, [0.1])
    a.on_reference(t + DT_NS, [0.1])
    assert a.on_state(t, 0.0) == (t, 1e3)
    assert a.on_state(t, 0.0) == (t, 1e3) and a.on_state(t - DT_NS, 0.0) is None and backs == []
    assert a.on_state(0, 0.5) is None and backs == []  # 100 s back, no reference: a stranger's, or not yet
    assert a.on_state(t + DT_NS, 0.0) == (t + DT_NS, 1e3) and backs == []  # the loop goes on, memory kept
    # a new loop, as the loop sends it: the state, then its tick's references
    assert a.on_state(0, 0.0) is None and backs == []
    assert a.on_reference(0, [0.2]) == (0, 2e3) and backs == [pytest.approx(100.05)]  # told, then decided
    a.on_reference(DT_NS, [0.2])
    assert a.on_state(DT_NS, 0.0) == (DT_NS, 2e3) and len(backs) == 1


def test_an_answer_that_is_no_pressure_is_not_published():
    a = ls.Answerer(lambda theta, preview: float("nan"))
    a.on_reference(0, [0.1])
    assert a.on_state(0, 0.0) is None and a.refused == {"answer": 1}
    assert "the controller's pressure nan Pa" in a.last_refusal


# ---- a restart is a restart (issue 29): the simulator's run id in its states ----------------
def run_loop(a: ls.Answerer, run: str, steps: int, theta: float = 0.0) -> list[tuple[int, float]]:
    """One simulator run of ``steps`` steps as the loop sends it: each tick's references (t and
    t + dt), then the state stamped t; a state left unanswered gets its tick's reference again (the
    simulator republishes its tick while it waits; a first reference far from the old loop is
    refused until its state has come)."""
    answers = []
    for k in range(steps + 1):
        a.on_reference(k * DT_NS, [theta])
        a.on_reference((k + 1) * DT_NS, [theta])
        answer = a.on_state(k * DT_NS, theta, run)
        answers.append(answer if answer is not None else a.on_reference(k * DT_NS, [theta]))
    return answers


@pytest.mark.parametrize("steps", [5, 50, 500])
def test_a_new_simulator_run_is_followed_whatever_the_length_of_the_one_before(steps):
    """Before, a run shorter than the 10 s horizon (200 steps) left the controller taking the new
    simulator's states for late copies: the new simulator waited at stamp 0 for ever."""
    backs = []
    c = Controller()
    a = ls.Answerer(c, on_restart=backs.append)
    first = run_loop(a, "aaaa", steps)
    assert all(x is not None for x in first) and backs == []
    second = run_loop(a, "bbbb", 5, theta=0.3)
    assert [s for s, _ in second] == [k * DT_NS for k in range(6)], "every state of the new run is answered"
    assert len(backs) == 1, "the memory is cleared once, when the new run's first state is answered"
    assert c.calls[steps + 1] == (0.3, [0.3]), "the new run's first answer uses its own reference"


def test_an_old_state_of_the_loops_own_run_is_a_copy_never_a_restart():
    """A replayed (or late) state of the run the loop follows, however old, restarts nothing."""
    backs = []
    a = ls.Answerer(Controller(), on_restart=backs.append)
    run_loop(a, "aaaa", 400)  # 20 s
    assert a.on_state(0, 0.0, "aaaa") is None and backs == []
    a.on_reference(401 * DT_NS, [0.0])
    assert a.on_state(401 * DT_NS, 0.0, "aaaa") is not None and backs == []


def test_a_new_runs_state_alone_clears_nothing_and_the_loop_goes_on():
    """A lone state naming another run (a stranger's, in an open run) without its reference is
    never answered, and the loop's next state is answered as before."""
    backs = []
    a = ls.Answerer(Controller(), on_restart=backs.append)
    run_loop(a, "aaaa", 10)
    assert a.on_state(50_000 * 10**9, 0.1, "ffff") is None
    a.on_reference(11 * DT_NS, [0.0])
    assert a.on_state(11 * DT_NS, 0.0, "aaaa") == (11 * DT_NS, pytest.approx(12e3)) and backs == []


def test_the_shared_checks_refuse_what_the_answerer_refuses():
    assert ls.state_problem(0, 0.5) == "" and ls.reference_problem(0, [0.5, 0.6]) == ""
    assert ls.state_problem(0, math.nan) and ls.state_problem(0, 7.0) and ls.state_problem(-1, 0.0)
    assert ls.reference_problem(0, [7.0]) and ls.reference_problem(0, [math.nan]) and ls.reference_problem(0, [])
    assert "points" in ls.reference_problem(0, [0.0] * (ls.PREVIEW_LIMIT + 1))
