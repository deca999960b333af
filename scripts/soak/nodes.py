"""The soak's processes: one finger's node specs, and each process that ran one of them."""
from __future__ import annotations

import array
import json
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

from finger_bringup.runs import run_config
from finger_common.launcher import Launcher
from finger_common.paths import child_env, config_dir
from finger_common.run_spec import NodeSpec, RunSpec

DT_NS = 50_000_000
"""The simulator's solver.dt in finger_sim.yaml (the soak does not change it)."""
REFERENCE = "{kind: sine, amplitude: 0.3, offset: 0.7, frequency: 0.2, duration: 1000000}"
CONTROLLERS = {"pi": ("pi_controller", "pi_controller", "pi_controller.yaml"),
               "fmc": ("fmc_controller", "fmc_controller", "fmc_controller.yaml")}


def now() -> float:
    return time.monotonic()


@dataclass(eq=False)
class Instance:
    """One process of one node: a restart is a new instance."""

    finger: "Finger"
    role: str
    number: int
    launcher: Launcher
    pid: int
    started: float
    log: Path
    bag: Path | None = None
    ended: float | None = None
    how: str | None = None
    """'SIGKILL', 'SIGINT' (stopped by the soak mid-run), 'end' (stopped at the end), 'exited N' (by itself)."""
    returncode: int | None = None
    out: object = None
    """The log file the launcher writes the node's output to."""
    rss_t: array.array = field(default_factory=lambda: array.array("d"))
    rss_kb: array.array = field(default_factory=lambda: array.array("d"))
    cpu_s: array.array = field(default_factory=lambda: array.array("d"))
    """CPU time at each RSS sample [s]."""

    @property
    def name(self) -> str:
        return f"{self.finger.ns}/{self.role} #{self.number}"

    @property
    def process(self):
        return next(iter(self.launcher.processes.values()))


class Finger:
    """One finger's node specs and the processes that run them, current and past."""

    def __init__(self, index: int, controller: str, args, bags_dir: Path, logs_dir: Path):
        self.index = index
        self.ns = f"/soak_{index}"
        self.controller = controller
        self.args = args
        self.bags_dir = bags_dir / self.ns.strip("/")
        self.logs_dir = logs_dir / self.ns.strip("/")
        self.current: dict[str, Instance | None] = {}
        self.instances: list[Instance] = []
        self.counts: dict[str, int] = {}
        clock = {"/clock": f"{self.ns}/clock"}
        ctl_name, ctl_exe, ctl_params = CONTROLLERS[controller]
        cfg = config_dir()
        self.specs = {
            "finger_sim": NodeSpec(
                name="finger_sim", package="finger_sim", executable="finger_sim", remappings=clock,
                parameters=(cfg / "finger_sim.yaml", {
                    "timeout_policy": "hold", "lockstep_timeout": args.lockstep_timeout, "startup_timeout": 120.0,
                    "start_after_subscribers": 3,  # controller, recorder and the soak's observer
                    "mesh_every": args.mesh_every, "diagnostics_every": 20})),
            "reference": NodeSpec(name="reference_publisher", package="finger_sim", executable="reference_publisher",
                                  remappings=clock,
                                  parameters=(cfg / "reference_publisher.yaml", {"trajectory": REFERENCE})),
            "controller": NodeSpec(name=ctl_name, package="fmc_controller", executable=ctl_exe, remappings=clock,
                                   parameters=(cfg / ctl_params,)),
        }
        self.run = RunSpec(name=f"soak_{index}", namespace=self.ns, ends_with="finger_sim",
                           nodes=tuple(self.specs.values()), source="scripts/soak.py")

    def recorder_spec(self, bag: Path) -> NodeSpec:
        return NodeSpec(name="recorder", package="finger_bringup", executable="recorder",
                        remappings={"/clock": f"{self.ns}/clock"},
                        parameters=({"bag": str(bag.resolve()), "compression": "zstd",
                                     "chunk_size": self.args.chunk_kib * 1024,
                                     "run_config": json.dumps(run_config(self.run))},))

    def start(self, role: str, epoch: float) -> Instance:
        """Start a new process for `role` (from the main thread: the children's death signal follows it)."""
        n = self.counts[role] = self.counts.get(role, 0) + 1
        bag = None
        if role == "recorder":
            bag = self.bags_dir / f"recorder_{n}"
            spec = self.recorder_spec(bag)
        else:
            spec = self.specs[role]
        run = RunSpec(name=f"soak_{self.index}_{role}_{n}", namespace=self.ns, ends_with=spec.name, nodes=(spec,),
                      source="scripts/soak.py")
        self.logs_dir.mkdir(parents=True, exist_ok=True)
        log = self.logs_dir / f"{spec.name}_{n}.log"
        out = open(log, "w", buffering=1)
        launcher = Launcher(run, env=child_env(), output=out)
        launcher.start()
        inst = Instance(self, role, n, launcher, launcher.processes[spec.name].pid, now() - epoch, log, bag, out=out)
        if self.args.nice:
            try:  # each node is its own session, hence its own autogroup: nice the group
                Path(f"/proc/{inst.pid}/autogroup").write_text(str(self.args.nice))
            except OSError:
                pass
        self.current[role] = inst
        self.instances.append(inst)
        return inst

    def end(self, inst: Instance, how: str, epoch: float, sig: int | None = None) -> None:
        """Stop `inst`: SIGKILL its group (a crash), or the launcher's SIGINT, SIGTERM, SIGKILL sequence."""
        if sig == signal.SIGKILL:
            try:
                os.killpg(inst.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        inst.launcher.stop()  # reaps, and stops whatever is left
        inst.returncode = inst.process.returncode
        inst.ended, inst.how = now() - epoch, how
        inst.out.close()
        if self.current.get(inst.role) is inst:
            self.current[inst.role] = None
