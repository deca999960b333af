#!/usr/bin/env python3
"""Soak: several fingers in lockstep for minutes while their nodes are killed and restarted, then checks.

    .venv/bin/python scripts/soak.py                          # 3 fingers, 10 minutes, PI
    .venv/bin/python scripts/soak.py --minutes 2 --fingers 2 --controller mixed --seed 3

Each finger lives in its namespace /soak_<i>: finger_sim (lockstep, ``timeout_policy: hold``), the
reference publisher (a sine far longer than any soak), a controller (PI, or the FMC from its default
weights file) and a recorder (bags/soak_<date>/soak_<i>/recorder_<n>/). Every node is its own
process started by finger_bringup's Launcher, so each has its process group and is stopped with
SIGINT, SIGTERM, then SIGKILL, on Ctrl-C and failures too. ``/clock`` is remapped to ``<ns>/clock``:
it is an absolute topic, and fingers in one DDS domain would otherwise all tick each other's
reference publishers and controllers.

After a fault-free warm-up (the rate's reference window), a fault every ``--fault-every`` seconds
on a random finger: SIGKILL of the controller, restarted after a pause; SIGKILL of the recorder,
restarted into a new bag folder (the killed bag is repaired with finger_common.bag.repair at the
end); a restart of the reference publisher (SIGKILL or SIGINT); a burst of bad commands (NaN, ±inf,
negative, huge) on pressure_cmd from a stranger node; and, from that stranger, hostile inputs to
the controller (NaN, inf and 1e300 rad references, a /clock 50 000 s ahead), a flood of 3 000 commands stamped where no step waits, and a replay of
bags/pi_reference into the live namespace (`finger play --remap /finger:=<ns>`, which must be
refused). A hostile fault passes when it is refused and the loop holds no step for it. Simulators are not killed: the checks follow
one simulator's continuity, and a restarted simulator would start a new finger at t = 0. The last
``--quiet`` seconds are fault-free; then each simulator is told to stop cleanly a few steps later
(its live ``max_steps`` parameter), which gives its exact step count.

The pieces live beside this file in scripts/soak/ (nodes, observer, faults, run, judge, report, plot).
The checks (rules in finger_bringup/soak_checks.py) and the report go to stdout and to
results/soak_<date>/soak.md (with soak.json and soak.png). Exit code 0 when every check passes, 1
when one fails (named in the report), 2 for bad arguments, 130 on Ctrl-C.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src" / "finger_bringup"))  # soak_checks may be newer than the installed copy

from finger_common.launcher import LaunchError  # noqa: E402
from soak.judge import judge  # noqa: E402  (scripts/soak/, beside this file)
from soak.plot import plot  # noqa: E402
from soak.report import report, summary_json  # noqa: E402
from soak.run import Soak  # noqa: E402


def parse_args(argv=None):
    stamp = time.strftime("%Y%m%d_%H%M%S")
    ap = argparse.ArgumentParser(description="Soak the finger stack under faults, then check and report.")
    ap.add_argument("--minutes", type=float, default=10.0, help="lockstep time after start-up (default 10)")
    ap.add_argument("--fingers", type=int, default=3, help="fingers, each in /soak_<i> (default 3)")
    ap.add_argument("--controller", choices=["pi", "fmc", "mixed"], default="pi",
                    help="pi, fmc (the default weights file), or mixed (alternating per finger)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the fault schedule and the victims")
    ap.add_argument("--fault-every", type=float, default=15.0, help="mean seconds between faults (default 15)")
    ap.add_argument("--warmup", type=float, default=60.0,
                    help="fault-free seconds at the start; the RSS fit starts after it (default 60)")
    ap.add_argument("--quiet", type=float, default=20.0, help="fault-free seconds at the end (default 20)")
    ap.add_argument("--restart-pause", type=float, nargs=2, default=(0.5, 3.0), metavar=("MIN", "MAX"),
                    help="seconds between a kill and the restart, drawn uniformly (default 0.5 3)")
    ap.add_argument("--recover-within", type=float, default=30.0, help="seconds a restart may take to be back (default 30)")
    ap.add_argument("--lockstep-timeout", type=float, default=1.0, help="finger_sim's lockstep_timeout [s] (default 1)")
    ap.add_argument("--mesh-every", type=int, default=50, help="finger_sim's mesh_every (default 50; the config's 10 "
                    "makes the bags about 6x larger)")
    ap.add_argument("--chunk-kib", type=int, default=256,
                    help="recorder chunk size [KiB]: what a SIGKILL can lose (default 256)")
    ap.add_argument("--rss-every", type=float, default=5.0, help="seconds between RSS samples (default 5)")
    ap.add_argument("--rss-limit-pct", type=float, default=1.0,
                    help="flat: predicted growth per 10 min below this %% of the RSS (default 1)")
    ap.add_argument("--rate-window", type=float, default=None, help="seconds per rate window (default: --warmup)")
    ap.add_argument("--rate-min-fraction", type=float, default=0.7,
                    help="every window's net rate at least this fraction of the first window's (default 0.7)")
    ap.add_argument("--bags", type=Path, default=None, help="bag folder (default bags/soak_<date>)")
    ap.add_argument("--out", type=Path, default=None, help="report folder (default results/soak_<date>)")
    ap.add_argument("--nice", type=int, default=0, help="nice value for the nodes' autogroups and this script (default 0)")
    args = ap.parse_args(argv)
    args.stamp = stamp
    args.bags = args.bags or REPO / "bags" / f"soak_{stamp}"
    args.out = args.out or REPO / "results" / f"soak_{stamp}"
    args.rate_window = args.rate_window or args.warmup
    problems = []
    if args.fingers < 1:
        problems.append("--fingers must be >= 1")
    if args.minutes * 60 <= args.warmup + args.quiet:
        problems.append("--minutes must leave time for faults after --warmup and before --quiet")
    if args.bags.exists() and any(args.bags.iterdir()):
        problems.append(f"--bags {args.bags} is not empty")
    if problems:
        ap.error("; ".join(problems))
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.nice:
        os.nice(args.nice)
    args.bags.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, on_sigterm)
    # Ctrl-C works even when started in the background (where SIGINT comes ignored), and the nodes
    # inherit the default disposition: the launcher stops them with SIGINT first.
    signal.signal(signal.SIGINT, signal.default_int_handler)

    soak = Soak(args)
    try:
        soak.run()
        if soak.t0 is None:
            raise RuntimeError("the soak did not start")
        soak.finish()
    except KeyboardInterrupt:
        soak.say("interrupted: stopping every node")
        return 130
    except (RuntimeError, LaunchError) as exc:
        soak.say(f"soak failed: {exc}")
        return 1
    finally:
        soak.stop_all()
        killed = [str(i.bag) for f in soak.fingers for i in f.instances if i.role == "recorder" and i.how == "SIGKILL"]
        if killed and soak.t_stop is None:
            print("bags of killed recorders, not repaired (finger bag repair DIR): " + " ".join(killed), file=sys.stderr)
    soak.say("checking the bags")
    try:
        checks, facts = judge(soak)
    except KeyboardInterrupt:
        return 130
    text = report(soak, checks, facts)
    (args.out / "soak.md").write_text(text + "\n")
    (args.out / "soak.json").write_text(json.dumps(summary_json(soak, checks, facts), indent=1, default=str))
    try:
        plot(soak, facts, args.out / "soak.png")
    except Exception as exc:  # a figure is a convenience, never a verdict
        print(f"soak: no figure: {exc}", file=sys.stderr)
    print(text)
    print(f"wrote {args.out / 'soak.md'}, soak.json, soak.png")
    failed = [c["name"] for c in checks if not c["ok"]]
    if failed:
        print(f"soak: FAILED: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
