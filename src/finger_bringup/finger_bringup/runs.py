"""The run description `finger run` and `ros2 launch finger_bringup finger.launch.py` both start.

One function builds it from the user's choices (controller, its file, trajectory, steps, plant,
namespace, mode), so the two ways of starting the finger cannot drift apart; the recorder is
added by `with_recorder`. No ROS here: the launch file maps the nodes to launch_ros actions.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from finger_common.files import BINARY_LIMIT, InputFileError, check_regular
from finger_common.paths import config_dir
from finger_common.run_spec import NodeSpec, RunSpec, RunSpecError, load_run_spec

from .controllers import lookup, registry

MODES = ("lockstep", "realtime")
PLANTS = ("physical", "linear")


def with_controller(spec: RunSpec, choice: str, controller_file: Path | None = None) -> RunSpec:
    """The run with its controller node replaced by the chosen one (the default spec has the PI),
    loading ``controller_file`` (weights, model, policy, or for the PI a params file) if given."""
    entries = registry()
    entry = lookup(choice, entries)
    controller_nodes = {e.node for e in entries.values()}
    spec = spec.without_nodes(*[n for n in spec.node_names if n in controller_nodes])
    files = (config_dir() / entry.params,) if entry.params else ()
    inline = dict(entry.inline)
    if controller_file is not None:
        if not Path(controller_file).exists():
            raise RunSpecError(f"--controller-file {controller_file}: no such file or folder")
        if not Path(controller_file).is_dir():
            try:
                check_regular(controller_file, BINARY_LIMIT, "controller file")
            except InputFileError as exc:
                raise RunSpecError(f"--controller-file {exc}") from None
        if entry.file_parameter is None:
            files = files + (Path(controller_file).resolve(),)
        else:
            inline[entry.file_parameter] = str(Path(controller_file).resolve())
    return spec.with_node(NodeSpec(name=entry.node, package=entry.package, executable=entry.executable,
                                   parameters=files + ((inline,) if inline else ())))


LOCKSTEP_TIMEOUT_S = (1e-3, 3600.0)
"""[s] the simulator's range for lockstep_timeout (finger_sim/sim_node.py)."""


def describe_run(*, spec_file: Path | None = None, controller: str = "pi", controller_file: Path | None = None,
                 plant: str = "physical", steps: int | None = None, trajectory: str | None = None,
                 name: str | None = None, namespace: str | None = None, mode: str | None = None,
                 lockstep_timeout: float | None = None) -> RunSpec:
    """The run: config/run_pi.yaml (or ``spec_file``, then controller and file are its own) with the choices.
    ``lockstep_timeout``: the wall seconds the simulator waits for each command before its timeout
    policy (holding the last pressure): a long one where the figure matters more than the pace, as
    in a study's evaluations on a loaded machine."""
    if plant not in PLANTS:
        raise RunSpecError(f"plant {plant!r}: choose one of {', '.join(PLANTS)}")
    if mode is not None and mode not in MODES:
        raise RunSpecError(f"mode {mode!r}: choose one of {', '.join(MODES)}")
    if steps is not None and steps < 1:
        raise RunSpecError(f"steps {steps}: a run needs at least 1 control step")
    if lockstep_timeout is not None and not LOCKSTEP_TIMEOUT_S[0] <= lockstep_timeout <= LOCKSTEP_TIMEOUT_S[1]:
        raise RunSpecError(f"lockstep_timeout {lockstep_timeout:g} s: must be in [{LOCKSTEP_TIMEOUT_S[0]:g}, "
                           f"{LOCKSTEP_TIMEOUT_S[1]:g}] s")
    spec = load_run_spec(spec_file or config_dir() / "run_pi.yaml")
    if spec_file is None:
        spec = with_controller(spec, controller, controller_file)
        spec = spec.with_overrides(name=f"{controller}_test")
    sim = spec.ends_with
    if plant == "linear":  # the simulator and an oracle on the linear model
        from finger_sim.config import LINEAR

        spec = spec.with_parameters(sim, LINEAR)
        if "oracle_controller" in spec.node_names and controller_file is None:
            spec = spec.with_parameters("oracle_controller", {"plant": "linear"})
    if steps is not None:
        spec = spec.with_parameters(sim, {"max_steps": steps})
    if mode is not None:
        spec = spec.with_parameters(sim, {"mode": mode})
    if lockstep_timeout is not None:
        spec = spec.with_parameters(sim, {"lockstep_timeout": float(lockstep_timeout)})
    # the loop starts when the controller and the listener (recorder or monitor) subscribe; a run
    # description with more controllers (config/run_swap.yaml) says how many itself
    if not any(isinstance(p, dict) and "start_after_subscribers" in p for p in spec.node(sim).parameters):
        spec = spec.with_parameters(sim, {"start_after_subscribers": 2})
    if trajectory is not None:
        spec = spec.with_parameters("reference_publisher", {"trajectory": trajectory})
    if name:
        spec = spec.with_overrides(name=name)
    if namespace:
        spec = spec.with_overrides(namespace=namespace)
    return with_simulator_plant(spec)


def simulator_config(spec: RunSpec):
    """The run's simulator's FingerConfig from its parameters (files, then inline), or None when
    they do not make a valid plant (the simulator itself then says why, at start-up)."""
    import yaml

    from finger_sim.config import ConfigError, FingerConfig, setting_table

    known = {name for name, _, _ in setting_table()}
    flat: dict = {}

    def walk(node, prefix=""):
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
            elif f"{prefix}{key}" in known:
                flat[f"{prefix}{key}"] = value

    for item in spec.node(spec.ends_with).parameters:
        if isinstance(item, Path):
            for section in _ros_parameter_sections(yaml.safe_load(item.read_text())):
                walk(section)
        else:
            walk(item)
    try:
        return FingerConfig().replace(**flat)
    except (ConfigError, TypeError, ValueError):
        return None


def _ros_parameter_sections(data) -> list[dict]:
    if not isinstance(data, dict):
        return []
    found = []
    for key, value in data.items():
        if key == "ros__parameters" and isinstance(value, dict):
            found.append(value)
        elif isinstance(value, dict):
            found += _ros_parameter_sections(value)
    return found


def with_simulator_plant(spec: RunSpec) -> RunSpec:
    """Every controller node told the simulator's dt and p_max (finger_common.ros.plant_check refuses a
    controller file made for others; the PI takes them as its own); the reference publisher told
    the dt (its preview points are the simulator's steps) and the angles the plant can hold."""
    config = simulator_config(spec)
    if config is None:
        return spec
    dt, p_max = float(config.solver.dt), float(config.limits.p_max)
    controllers = {e.node for e in registry().values()}
    for node in spec.node_names:
        if node in controllers:
            spec = spec.with_parameters(node, {"simulator_dt": dt, "simulator_p_max": p_max})
    if "reference_publisher" in spec.node_names:
        from finger_sim.errors import FingerSimError
        from finger_sim.reach import static_reach

        values = {"dt": dt}
        try:
            reach = static_reach(config)
            values.update(reachable_min=reach.low, reachable_max=reach.high)
        except (FingerSimError, RuntimeError):  # a plant that cannot be built or settle: the simulator says why
            pass
        spec = spec.with_parameters("reference_publisher", values)
    return spec


def free_bag_dir(root: Path, name: str) -> Path:
    """bags/<name>, or bags/<name>_2, _3, ... if it is taken: a run never overwrites a bag."""
    path, k = root / name, 1
    while path.exists() and any(path.iterdir()):
        k += 1
        path = root / f"{name}_{k}"
    return path


def run_config(spec: RunSpec) -> dict:
    """What produced the run, stored in its bag: nodes, parameters (file contents and hashes), remaps."""
    nodes = []
    for n in spec.nodes:
        params = []
        for item in n.parameters:
            if isinstance(item, dict):
                params.append(item)
            else:
                data = Path(item).read_bytes()
                params.append({"file": str(item), "sha256": hashlib.sha256(data).hexdigest(),
                               "content": data.decode("utf-8", "replace")})
        nodes.append(dict(name=n.name, package=n.package, executable=n.executable, parameters=params,
                          remappings=dict(n.remappings)))
    return {"run_name": spec.name, "namespace": spec.namespace, "nodes": nodes}


def with_run_key(spec: RunSpec, folder: Path) -> RunSpec:
    """The run with a new key (a file of mode 600 in ``folder``, which the caller removes after the
    run) named to every node: each signs what it publishes and takes only what is signed with it
    (finger_common.auth). `finger run` and the launch file both call this; the key never goes over DDS."""
    from finger_common import auth

    key = auth.new_key_file(folder)
    for node in spec.node_names:
        spec = spec.with_parameters(node, {auth.KEY_PARAMETER: str(key)})
    return spec


def with_recorder(spec: RunSpec, bag: Path, compression: str) -> RunSpec:
    """The run with a recorder of its namespace writing ``bag`` (the run's description in the bag)."""
    recorder = NodeSpec(name="recorder", package="finger_bringup", executable="recorder",
                        parameters=({"bag": str(bag.resolve()), "compression": compression,
                                     "run_config": json.dumps(run_config(spec))},))
    return spec.with_node(recorder)
