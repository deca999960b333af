"""`finger`: run the finger's graph from one YAML description, record it, judge it from its bag.

    finger run                          # PI on the test trajectory, lockstep over DDS, recorded to bags/pi_test
    finger run --steps 400 --trajectory "{kind: sine, amplitude: 0.3}" --name sine_pi
    finger run --spec my_run.yaml       # any run description (see config/run_pi.yaml)
    finger evaluate bags/a bags/b --out results/compare    # tables and overlaid plots from bags
    finger evaluate --live              # the same metrics, listening to a running graph
    finger play bags/pi_test --rate 2 --clock
    finger bag info bags/pi_test | finger bag repair bags/killed_run
    finger sign src/fmc_controller/weights/my_edit.yaml   # accept a hand-edited controller file
    finger animate bags/pi_test --out results/pi_test/animation.gif
    finger reproduce [--quick]          # the paper's results: train, run every controller, report

Every node is its own process (see launcher.py). `run` adds a recorder to the graph; when the
simulator ends the run it prints the average tracking error as the paper defines it (Table
5.1) with the maximum error, computed from the bag, and writes results/<run>/.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from finger_common.launcher import Launcher, LaunchError
from finger_common.paths import child_env
from finger_common.run_spec import RunSpecError, absolute_namespace

from .bag_commands import cmd_bag
from .controllers import RegistryError, registry
from .metrics import markdown_table, tracking_metrics
from .run_report import write_run_report
from .runs import describe_run, free_bag_dir, with_recorder, with_run_key


def cmd_run(args) -> int:
    try:
        spec = describe_run(spec_file=args.spec, controller=args.controller, controller_file=args.controller_file,
                            plant=args.plant, steps=args.steps, trajectory=args.trajectory, name=args.name,
                            namespace=args.namespace, lockstep_timeout=args.lockstep_timeout)
        bag = None if args.no_record else free_bag_dir(args.bags, spec.name)
        if bag is not None:
            spec = with_recorder(spec, bag, args.compression)
    except (RunSpecError, RegistryError) as exc:
        print(f"finger run: {exc}", file=sys.stderr)
        return 2
    import shutil
    import tempfile

    key_folder = None if args.open else tempfile.mkdtemp(prefix="finger-key-")
    try:
        if key_folder is not None:
            spec = with_run_key(spec, Path(key_folder))
        else:
            print("finger run: open run (--open): no run key, so the nodes neither sign nor check what they read; "
                  "the figure is checked only for contamination", file=sys.stderr)
        return _run(args, spec, bag, key_folder)
    finally:
        if key_folder is not None:
            shutil.rmtree(key_folder, ignore_errors=True)


def _run(args, spec, bag, key_folder) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from .monitor_node import Monitor

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # no rclpy signal handlers: Ctrl-C is the launcher's (a KeyboardInterrupt, then its stop)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    taken = namespace_in_use(spec.namespace)
    if taken:
        rclpy.try_shutdown()
        print(f"finger run: {spec.namespace} is in use: {taken}; stop that run or choose another --namespace",
              file=sys.stderr)
        return 2
    key = None
    if key_folder is not None:
        from finger_common import auth

        key = auth.load_key(Path(key_folder) / "run.key")
    monitor = Monitor(spec.namespace, key).start() if bag is None else None
    mode = "authenticated run" if key is not None else "open run"
    t0 = time.monotonic()
    launcher = None
    try:
        with Launcher(spec, env=child_env()) as launcher:
            launcher.run(timeout=args.timeout)
        wall = time.monotonic() - t0
        out = args.out or Path("results") / spec.name
        if bag is None:
            time.sleep(0.2)  # the last state is in flight
            t, theta, ref, u = monitor.series()
            if len(t) == 0:
                raise LaunchError("the monitor received no state with its reference: nothing to evaluate")
            dirty = monitor.contamination
            if dirty and not args.allow_contaminated:
                raise LaunchError(f"the live monitor: contaminated: {dirty}: its figure would not be the run's own "
                                  f"(--allow-contaminated reports it anyway, marked CONTAMINATED)")
            write_run_report(spec, t, theta, ref, u, out, wall, f"the live monitor (no bag: --no-record; {mode})"
                   + (f"; CONTAMINATED: {dirty}" if dirty else ""))
        else:
            from .evaluate import EvaluationError, read_run
            try:
                r = read_run(bag, spec.namespace, allow_contaminated=args.allow_contaminated)
            except EvaluationError as exc:
                raise LaunchError(str(exc)) from None
            write_run_report(spec, r.t, r.theta, r.theta_ref, r.pressure, out, wall, f"the bag {bag} ({mode}"
                   + (f"; CONTAMINATED: {r.contamination}" if r.contamination else "") + ")", r.timeouts)
        return 0
    except LaunchError as exc:
        print(f"finger run: {exc}", file=sys.stderr)
        if bag is not None and remove_if_empty(bag):
            print(f"finger run: removed the empty bag {bag} (the run never started)", file=sys.stderr)
        elif bag is not None:
            print(f"finger run: {bag_outcome(launcher, bag)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("finger run: interrupted; all nodes stopped" + (f"; {bag_outcome(launcher, bag)}" if bag else ""),
              file=sys.stderr)
        return 130
    finally:
        if monitor is not None:
            monitor.stop()
        rclpy.try_shutdown()


def bag_outcome(launcher: Launcher | None, bag: Path) -> str:
    """What became of the run's bag, verified: "bag closed" only when the recorder said it closed
    the bag, ended with code 0 and ``metadata.yaml`` is there (a recorder killed before its close
    may have written neither); else what is left of it."""
    code = None if launcher is None else launcher.returncodes.get("recorder")
    said = launcher is not None and "recorder" in launcher.processes and any(
        line.startswith("bag closed:") for line in launcher.tail("recorder"))
    if code == 0 and said and (bag / "metadata.yaml").is_file():
        return f"bag closed: {bag}"
    if not bag.exists() or not any(bag.iterdir()):
        return "no bag was recorded (the recorder had not started)"
    if code is None:
        how = "did not start" if launcher is None or "recorder" not in launcher.processes else "did not stop"
    elif code < 0:
        how = f"was killed by {signal.Signals(-code).name}" if -code in signal.valid_signals() else f"exited with {code}"
    else:
        how = f"exited with code {code}" + ("" if said else " before it closed the bag")
    return (f"the bag {bag} was NOT closed (the recorder {how}): the run is partial; "
            f"`finger bag repair {bag}` keeps every complete message")


def remove_if_empty(bag: Path) -> bool:
    """Delete a closed bag that holds no message (a run that failed before it began)."""
    import shutil

    import yaml

    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        if int(info["message_count"]) != 0:
            return False
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return False
    shutil.rmtree(bag, ignore_errors=True)
    return True


def namespace_in_use(namespace: str) -> str:
    """Why a run in ``namespace`` would mix its states and commands with another's, or "": this
    machine's claim first (certain, immediate), then the graph (other hosts; waits for discovery)."""
    import rclpy

    from finger_common import claims
    from finger_common import ros_interface as ri

    node = rclpy.create_node("finger_run_probe")
    try:
        prefix = namespace.rstrip("/")
        held = claims.holder(node.context.get_domain_id(), f"{prefix}/{ri.STATE}")
        if held:
            return held
        taken = ri.live_writers(node, [f"{prefix}/{t}" for t in ri.OWNED])
        if taken:
            topic, names = next(iter(taken.items()))
            return f"{topic} is published by {', '.join(names)}"
        return ""
    finally:
        node.destroy_node()


def cmd_evaluate(args) -> int:
    from finger_common.bag import BagError

    from .bag_commands import rebuild_unclosed
    from .evaluate import EvaluationError, evaluate

    if args.live:
        return live_evaluate(args)
    if not args.bags:
        print("finger evaluate: name one or more bags, or --live", file=sys.stderr)
        return 2
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        print(f"finger evaluate: --out {args.out} is a file; it names a folder for evaluation.{{md,csv,png}}",
              file=sys.stderr)
        return 2
    try:
        for bag in args.bags:
            note = rebuild_unclosed(bag)
            if note:
                print(f"finger evaluate: {note}", file=sys.stderr)
        rows = evaluate(args.bags, args.out, args.namespace, args.allow_partial, args.allow_contaminated)
    except (EvaluationError, BagError) as exc:
        print(f"finger evaluate: {exc}", file=sys.stderr)
        return 2
    bad = [name for name, m in rows.items() if not np.isfinite(m.get("mean_abs_deg", np.nan))]
    if bad:
        print(f"finger evaluate: {', '.join(bad)}: the average tracking error is not a number", file=sys.stderr)
        return 2
    print(markdown_table(rows))
    if args.out:
        print(f"wrote {args.out / 'evaluation.md'}, {args.out / 'evaluation.csv'}, {args.out / 'evaluation.png'}")
    return 0


def live_evaluate(args) -> int:
    """Listen to a running graph and print the metrics every few seconds, and at Ctrl-C."""
    import rclpy

    from .monitor_node import Monitor

    rclpy.init()
    monitor = Monitor(args.namespace or "/finger").start()
    rows = {}
    try:
        end = time.monotonic() + args.duration if args.duration else None
        while end is None or time.monotonic() < end:
            time.sleep(args.every)
            t, theta, ref, u = monitor.series()
            if len(t):
                dirty = monitor.contamination
                rows = {"live (CONTAMINATED)" if dirty else "live": tracking_metrics(t, theta, ref, u)}
                if dirty:
                    print(f"finger evaluate --live: CONTAMINATED: {dirty}", flush=True)
                print(markdown_table(rows), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        monitor.stop()
        rclpy.try_shutdown()
    return 0 if rows else 1


def cmd_play(args) -> int:
    from finger_common.bag import BagError

    from .bag_commands import rebuild_unclosed
    from .evaluate import EvaluationError
    from .player_node import play

    import rclpy

    bad = [r for r in args.remap if ":=" not in r or not all(r.split(":=", 1))]
    if bad:
        print(f"finger play: --remap {bad[0]!r}: expected FROM:=TO, e.g. /finger:=/replay", file=sys.stderr)
        return 2
    remaps = dict(r.split(":=", 1) for r in args.remap)
    try:
        note = rebuild_unclosed(args.bag)
    except BagError as exc:
        print(f"finger play: {exc}", file=sys.stderr)
        return 2
    if note:
        print(f"finger play: {note}", file=sys.stderr)
    rclpy.init()
    try:
        n = play(args.bag, rate=args.rate, loop=args.loop, topics=args.topics or None, remaps=remaps, clock=args.clock,
                 force=args.force, allow_partial=args.allow_partial)
        print(f"published {n} messages from {args.bag}")
        return 0
    except EvaluationError as exc:
        print(f"finger play: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    finally:
        rclpy.try_shutdown()


def cmd_sign(args) -> int:
    """Accept a hand-edited controller file on purpose: its manifest written anew, then loaded as
    its node would (so that a sign never hides a file the node refuses)."""
    from finger_common.checksum import SignError, sign
    from finger_common.files import InputFileError

    try:
        signed = sign(args.path)
    except (SignError, InputFileError, OSError) as exc:
        print(f"finger sign: {exc}", file=sys.stderr)
        return 2
    problem = load_problem(signed)
    if problem:
        print(f"finger sign: signed {signed}, but it does not load: {problem}", file=sys.stderr)
        return 1
    print(f"signed {signed}: its manifest now covers what it holds")
    return 0


def load_problem(meta: Path) -> str:
    """Why the controller file ``meta`` (signed) does not load, or ""."""
    try:
        if meta.name == "model.json":
            from lstm_controller.io import load_model

            load_model(meta.parent)
        elif meta.name == "policy.json":
            from rl_controller.policy import load_policy

            load_policy(meta.parent)
        else:
            from fmc_controller.weights import load_weights

            load_weights(meta)
    except ValueError as exc:
        return str(exc)
    return ""


def positive_seconds(text: str) -> float:
    """An argparse type: a finite number of seconds > 0 (argparse turns the error into one line)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number of seconds > 0")
    return value


def main(argv=None) -> int:
    """The command line; a Ctrl-C that comes before a command's own handling (while it imports or
    reads its inputs) is one line and code 130, never a traceback."""
    # the lib/ shim's start-up handlers end the process at once: from here on Ctrl-C is Python's own
    # (a KeyboardInterrupt, which stops a run's nodes); one ignored by a background shell stays ignored
    if signal.getsignal(signal.SIGINT) not in (signal.SIG_IGN, signal.default_int_handler):
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if signal.getsignal(signal.SIGTERM) not in (signal.SIG_IGN, signal.SIG_DFL):
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        return _main(argv)
    except (KeyboardInterrupt, ImportError) as exc:
        # a Ctrl-C inside a C extension's initialisation (scipy's, while finger_sim imports) comes out
        # as "ImportError: initialization failed" caused by the KeyboardInterrupt
        if isinstance(exc, ImportError) and not isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            raise
        # interrupted and stopped: another Ctrl-C (two 1 ms apart) must not land in the interpreter's
        # exit, where it prints a traceback from an atexit callback
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("finger: interrupted", file=sys.stderr)
        return 130


def _main(argv=None) -> int:
    try:
        controllers = registry()
    except RegistryError as exc:
        print(f"finger: {exc}", file=sys.stderr)
        return 2
    ap = argparse.ArgumentParser(prog="finger", description="The soft finger's graph: run it, record it, judge it.")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="start the graph, record it, then print and plot the tracking error")
    run.add_argument("--spec", type=Path, help="run description YAML (default: config/run_pi.yaml)")
    run.add_argument("--controller", choices=sorted(controllers), default="pi",
                     help="the controller node (finger_bringup/controllers.py's registry)")
    run.add_argument("--controller-file", type=Path,
                     help="the controller's file: " + "; ".join(f"{e.name}: {e.file_kind}" for e in controllers.values()))
    run.add_argument("--steps", type=int, help="control steps before the simulator ends the run")
    run.add_argument("--plant", choices=("physical", "linear"), default="physical",
                     help="the simulator's plant: the physical finger (default) or the faster linear model "
                          "(not the finger's physics: for quick experiments)")
    run.add_argument("--trajectory", help="reference: 'test' (default), 'stress' or a YAML mapping, e.g. \"{kind: sine}\"")
    run.add_argument("--name", help="run name: names bags/<name> and results/<name>")
    run.add_argument("--namespace", type=absolute_namespace, help="the finger's namespace (default /finger); one run per namespace")
    run.add_argument("--out", type=Path, help="folder for tracking.{md,csv,png} (default results/<name>)")
    run.add_argument("--bags", type=Path, default=Path("bags"), help="folder of the run's bag (default bags/)")
    run.add_argument("--no-record", action="store_true", help="no bag; evaluate from a live monitor instead")
    run.add_argument("--compression", choices=["", "zstd", "lz4"], default="zstd", help="bag chunk compression")
    run.add_argument("--timeout", type=positive_seconds, default=600.0, help="wall seconds before the run is abandoned")
    run.add_argument("--lockstep-timeout", type=positive_seconds,
                     help="wall seconds the simulator waits for each command before it holds the last pressure "
                          "(default 1, finger_sim.yaml); a run whose simulator timed out says so")
    run.add_argument("--open", action="store_true",
                     help="no run key: nothing signed or checked (a node of your own that takes no run_key_file)")
    run.add_argument("--allow-contaminated", action="store_true",
                     help="report a run whose topics hold strangers' messages (marked CONTAMINATED) instead of refusing it")
    ev = sub.add_parser("evaluate", help="tracking errors, tables and plots from bags (or --live)")
    ev.add_argument("bags", nargs="*", type=Path)
    ev.add_argument("--out", type=Path, help="folder for evaluation.{md,csv,png}")
    ev.add_argument("--namespace", type=absolute_namespace, help="the finger's namespace when a bag holds several")
    ev.add_argument("--allow-partial", action="store_true",
                    help="evaluate a bag that misses samples of its run (its row marked PARTIAL) instead of refusing it")
    ev.add_argument("--allow-contaminated", action="store_true",
                    help="evaluate a bag whose topics hold messages that are not the run's (marked CONTAMINATED)")
    ev.add_argument("--live", action="store_true", help="listen to a running graph instead of reading bags")
    ev.add_argument("--every", type=float, default=2.0, help="--live: seconds between reports")
    ev.add_argument("--duration", type=float, default=0.0, help="--live: stop after this many seconds (0: Ctrl-C)")
    pl = sub.add_parser("play", help="republish a bag with its recorded timing")
    pl.add_argument("bag", type=Path)
    pl.add_argument("--rate", type=float, default=1.0)
    pl.add_argument("--loop", action="store_true")
    pl.add_argument("--topics", nargs="*", help="only these topics (full names)")
    pl.add_argument("--remap", nargs="*", default=[], help="FROM:=TO topic prefixes")
    pl.add_argument("--clock", action="store_true", help="publish /clock (from the log times if the bag has none)")
    pl.add_argument("--force", action="store_true", help="publish even into a namespace where a live run publishes")
    pl.add_argument("--allow-partial", action="store_true",
                    help="replay a bag that a repair recorded as partial (what is left of its run)")
    bg = sub.add_parser("bag", help="bag tools")
    bg.add_argument("action", choices=["info", "repair"])
    bg.add_argument("path", type=Path)
    sg = sub.add_parser("sign", help="accept a hand-edited controller file on purpose: write its manifest anew")
    sg.add_argument("path", type=Path, help="an FMC weights YAML, an LSTM model folder or an RL policy folder")
    sub.add_parser("reproduce", add_help=False, help="the paper's reproduction (see --help)")
    sub.add_parser("animate", add_help=False, help="a GIF of the deforming finger from a bag (see --help)")
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["reproduce"]:
        from .reproduce import main as reproduce_main

        return reproduce_main(argv[1:])
    if argv[:1] == ["animate"]:
        from .animate import main as animate_main

        return animate_main(argv[1:])
    args = ap.parse_args(argv)
    return {"run": cmd_run, "evaluate": cmd_evaluate, "play": cmd_play, "bag": cmd_bag, "sign": cmd_sign}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
