"""`ros2 launch finger_bringup finger.launch.py`: the same run as `finger run`, for a normal ROS 2 install.

The nodes come from the run description `finger run` starts (finger_bringup.runs.describe_run), so
the two cannot drift apart. Arguments (`--show-args` lists them): controller, controller_file,
trajectory, max_steps, record, bag, namespace, mode, plant, open (no run key: see docs/ros-graph.md). The launch ends when the simulator
finishes the run (every node stopped, the bag closed); it exits non-zero when a node dies.
Every node's executable is found before any starts, and each starts through
finger_common.parent_death, so a launch that fails or is killed leaves no node behind.
"""
import atexit
import shlex
import shutil
import signal
import tempfile
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from finger_bringup.controllers import registry
from finger_bringup.runs import MODES, PLANTS, describe_run, free_bag_dir, with_recorder, with_run_key
from finger_common.launcher import is_recorder
from finger_common.parent_death import prefix

ARGUMENTS = (
    ("controller", "pi", "the controller node", sorted(registry())),
    ("controller_file", "", "the controller's file (weights, model or policy folder, params YAML); '' its default", None),
    ("trajectory", "test", "reference: test, stress or a YAML mapping, e.g. \"{kind: sine}\"", None),
    ("max_steps", "400", "control steps before the simulator ends the run (400: the test trajectory)", None),
    ("record", "true", "record the run to an MCAP bag", ["true", "false"]),
    ("bag", "", "the bag folder ('' : bags/<controller>_test, or _2, _3 ... if taken)", None),
    ("namespace", "/finger", "the finger's namespace", None),
    ("mode", "lockstep", "lockstep: step on each command; realtime: on a wall timer", list(MODES)),
    ("plant", "physical", "the simulator's plant", list(PLANTS)),
    ("open", "false", "true: no run key, nothing signed or checked (for a node of your own that takes no key)",
     ["true", "false"]),
)


def _steps(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"max_steps:={text!r}: expected a whole number of control steps") from None


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name, *_ in ARGUMENTS}
    spec = describe_run(controller=arg["controller"], controller_file=Path(arg["controller_file"]) if arg["controller_file"] else None,
                        plant=arg["plant"], steps=_steps(arg["max_steps"]), trajectory=arg["trajectory"],
                        namespace=arg["namespace"], mode=arg["mode"])
    if arg["record"] == "true":
        spec = with_recorder(spec, Path(arg["bag"]) if arg["bag"] else free_bag_dir(Path("bags"), spec.name), "zstd")
    if arg["open"] != "true":  # the run's key, as finger run makes it: a file of mode 600, removed at exit
        folder = tempfile.mkdtemp(prefix="finger-key-")
        atexit.register(shutil.rmtree, folder, True)
        spec = with_run_key(spec, Path(folder))
    else:
        print("[finger.launch.py] open run: no run key; the nodes neither sign nor check what they read")
    for n in spec.nodes:  # all before any starts: a missing one must not leave the others running
        _find(n.package, n.executable)
    actions = []
    for n in spec.nodes:
        death = signal.SIGTERM if is_recorder(n) else signal.SIGKILL  # the recorder closes its bag on SIGTERM
        node = Node(package=n.package, executable=n.executable, name=n.name, namespace=spec.namespace,
                    exec_name=n.name,  # its output's label: the prefix's python would name them all 'python'
                    prefix=" ".join(shlex.quote(word) for word in prefix(death)),
                    parameters=[str(p) if isinstance(p, Path) else p for p in n.parameters],
                    remappings=list(n.remappings.items()), arguments=list(n.arguments), output="screen")
        actions += [node, RegisterEventHandler(OnProcessExit(target_action=node, on_exit=_on_exit(n.name, spec.ends_with)))]
    return actions


def _find(package: str, executable: str) -> None:
    """What launch_ros looks up (the ament index, then lib/<package>/<executable>), as one line."""
    try:
        found = Path(get_package_prefix(package)) / "lib" / package / executable
    except PackageNotFoundError:
        raise RuntimeError(f"package {package!r} not found in the ament index (AMENT_PREFIX_PATH); a pip-installed "
                           f"package gets its marker and lib/ shims from finger_common.packaging "
                           f"(docs/controllers.md)") from None
    if not found.is_file():
        raise RuntimeError(f"{found} not found: declare {executable!r} in the console scripts of {package}'s setup.py")


def _on_exit(name: str, ends_with: str):
    """The simulator's clean end shuts the launch down; any node's failure fails it (non-zero exit)."""
    def handler(event, context):
        if context.is_shutdown:
            return None
        if event.returncode != 0:
            raise RuntimeError(f"node {name} exited with code {event.returncode}")
        if name == ends_with:
            return [EmitEvent(event=Shutdown(reason=f"{name} finished the run"))]
        raise RuntimeError(f"node {name} exited before {ends_with} finished the run")
    return handler


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text, choices=choices)
         for name, default, text, choices in ARGUMENTS] + [OpaqueFunction(function=_nodes)])
