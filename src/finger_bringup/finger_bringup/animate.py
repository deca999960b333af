"""An animation of the deforming finger tracking its reference, rendered from a bag (no rclpy).

    finger animate bags/pi_test --out results/pi_test/finger.gif [--fps 20] [--speed 1] [--start 0] [--end 5]

Left: the finger as the simulator published it (the ``mesh`` Marker, a TRIANGLE_LIST in frame
``finger_base``, in its recorded colour) over its rest shape, with the direction of the tip face
(solid) and the direction the reference asks for (dashed) drawn from the tip. Right: θ and θʳ
against time with a cursor at the frame's time, and the applied pressure below. The series are
those of the evaluator (`evaluate.read_run`), so the animation and the metrics agree.

Frames are ``1/fps`` seconds of animation apart and ``speed/fps`` seconds of simulated time apart.
Each shows the newest mesh stamped at or before its time: the simulator publishes the mesh every
``mesh_every`` steps (default 10, i.e. every 0.5 s at dt = 0.05 s), so the finger moves in those
steps while the curves move smoothly; record with ``-p mesh_every:=1`` for a smooth finger.
GIF through Pillow (matplotlib's PillowWriter, which keeps every frame in memory until it writes),
MP4 through ffmpeg where it is installed.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from finger_common.run_spec import absolute_namespace

from .evaluate import EvaluationError, open_bag, read_run, topics_by_type

MARKER_TYPE = "visualization_msgs/msg/Marker"
TIP_TYPE = "geometry_msgs/msg/PointStamped"
TRIANGLE_LIST = 11  # visualization_msgs/Marker.TRIANGLE_LIST


class AnimationError(ValueError):
    """A bag that cannot be animated, or an output the writers cannot make; the message says why."""


@dataclass
class MeshSeries:
    """The recorded meshes: ``t`` [s, simulated] and ``triangles[k]`` of shape (n, 3, 2) [m]."""
    t: np.ndarray
    triangles: list
    color: tuple
    frame_id: str
    tip_t: np.ndarray
    tip_xy: np.ndarray  # (m, 2), empty when the bag has no tip topic


def read_meshes(bag: Path, namespace: str | None = None) -> MeshSeries:
    """The ``mesh`` Markers (TRIANGLE_LIST) and the ``tip`` points of one bag, found by type."""
    bag = Path(bag)
    reader = open_bag(bag)
    t, tris, color, frame = [], [], (0.9, 0.45, 0.2, 1.0), ""
    tip_t, tip_xy = [], []
    try:
        by_type = topics_by_type(reader)
        mesh_topic = _one_topic(bag, by_type.get(MARKER_TYPE, []), "mesh", namespace)
        if mesh_topic is None:
            raise AnimationError(f"{bag}: no mesh topic (of type {MARKER_TYPE})"
                                 f"{' in ' + namespace if namespace else ''}: was mesh_every 0, "
                                 f"or the mesh not recorded?")
        tip_topic = _one_topic(bag, by_type.get(TIP_TYPE, []), "tip", namespace)
        for item in reader.messages([mesh_topic] + ([tip_topic] if tip_topic else []), decode=True):
            msg = item.message
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if item.topic == mesh_topic:
                if msg.type != TRIANGLE_LIST or msg.action != 0 or len(msg.points) % 3:
                    continue  # not a mesh (another marker on the topic, or a DELETE)
                tris.append(np.array([(p.x, p.y) for p in msg.points], float).reshape(-1, 3, 2))
                t.append(stamp)
                color = (msg.color.r, msg.color.g, msg.color.b, msg.color.a or 1.0)
                frame = msg.header.frame_id
            else:
                tip_t.append(stamp)
                tip_xy.append((msg.point.x, msg.point.y))
    except (AnimationError, EvaluationError):
        raise
    except (OSError, ValueError, KeyError, IndexError) as exc:  # a BagError is a ValueError
        raise AnimationError(f"{bag}: cannot read the bag ({type(exc).__name__}: {exc})") from None
    if not tris:
        raise AnimationError(f"{bag}: {mesh_topic} holds no TRIANGLE_LIST marker")
    order = np.argsort(t, kind="stable")
    torder = np.argsort(tip_t, kind="stable")
    return MeshSeries(t=np.asarray(t)[order], triangles=[tris[i] for i in order], color=color, frame_id=frame,
                      tip_t=np.asarray(tip_t, float)[torder],
                      tip_xy=np.asarray(tip_xy, float).reshape(-1, 2)[torder])


def _one_topic(bag, topics, what, namespace):
    if namespace is not None:
        topics = [t for t in topics if t.startswith(namespace.rstrip("/") + "/")]
    named = [t for t in topics if t.rsplit("/", 1)[-1] == what]
    topics = named or topics
    if len(topics) > 1:
        raise AnimationError(f"{bag}: several {what} topics ({', '.join(sorted(topics))}): choose with --namespace")
    return topics[0] if topics else None


def frame_times(t0: float, t1: float, fps: float, speed: float) -> np.ndarray:
    """Simulated times of the frames: t0, t0 + speed/fps, ... up to t1 (inclusive within rounding)."""
    if not (fps > 0 and speed > 0 and math.isfinite(fps) and math.isfinite(speed)):
        raise AnimationError(f"fps ({fps}) and speed ({speed}) must be positive")
    if t1 < t0:
        raise AnimationError(f"end ({t1:g} s) is before start ({t0:g} s)")
    step = speed / fps
    return t0 + step * np.arange(int(math.floor((t1 - t0) / step + 1e-9)) + 1)


def _direction_sign(run, meshes: MeshSeries) -> float:
    """+1 if the tip moves towards +y as θ grows (in the mesh's frame), else -1: which way to turn the arrows."""
    if len(meshes.tip_t) >= 2:
        theta = np.interp(meshes.tip_t, run.t, run.theta)
        dy = meshes.tip_xy[:, 1] - meshes.tip_xy[0, 1]
        s = float(np.sum(theta * dy))
        if s != 0.0:
            return math.copysign(1.0, s)
    return -1.0  # this finger's convention: it curls towards -y (its strain-limiting layer)


def animate(bag, out_path, fps: float = 20, speed: float = 1.0, start: float | None = None,
            end: float | None = None, namespace: str | None = None, dpi: int = 80) -> dict:
    """Render ``bag`` to ``out_path`` (.gif, or .mp4 with ffmpeg); returns what was written.

    ``start``/``end`` [s, simulated] default to the run's first and last sample; ``speed`` is
    simulated seconds per second of animation.
    """
    from matplotlib import animation
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    bag, out_path = Path(bag), Path(out_path)
    suffix = out_path.suffix.lower()
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise AnimationError(f"{out_path}: MP4 needs ffmpeg, which is not installed here; write a .gif instead")
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        raise AnimationError(f"{out_path}: write a .gif or an .mp4 (got {suffix or 'no suffix'})")

    run = read_run(bag, namespace, allow_partial=True)
    meshes = read_meshes(bag, namespace)
    t0 = run.t[0] if start is None else float(start)
    t1 = run.t[-1] if end is None else float(end)
    times = frame_times(t0, t1, fps, speed)
    sign = _direction_sign(run, meshes)

    # limits from every mesh in the animated range (and the rest shape), plus room for the arrows
    rest = meshes.triangles[0]
    shown = [k for k in range(len(meshes.t)) if t0 - 1e-9 <= meshes.t[k] <= t1 + 1e-9] or [0]
    pts = np.concatenate([rest.reshape(-1, 2)] + [meshes.triangles[k].reshape(-1, 2) for k in shown])
    length = float(np.ptp(rest[..., 0])) or 0.1
    arrow = 0.3 * length
    lo, hi = pts.min(axis=0) - arrow, pts.max(axis=0) + arrow

    fig = Figure(figsize=(9.6, 4.0), dpi=dpi)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=[1.05, 1.0], height_ratios=[2.2, 1.0], wspace=0.28, hspace=0.12)
    ax_mesh = fig.add_subplot(grid[:, 0])
    ax_theta = fig.add_subplot(grid[0, 1])
    ax_p = fig.add_subplot(grid[1, 1], sharex=ax_theta)

    ax_mesh.add_collection(PolyCollection(list(rest), facecolors=(0.6, 0.6, 0.6, 0.18), edgecolors="none"))
    body = PolyCollection(list(rest), facecolors=[meshes.color], edgecolors=[meshes.color], linewidths=0.2)
    ax_mesh.add_collection(body)
    (actual,) = ax_mesh.plot([], [], "-", color="C0", lw=2, label="tip direction θ")
    (wanted,) = ax_mesh.plot([], [], "--", color="k", lw=1.5, label="reference θʳ")
    ax_mesh.set_xlim(lo[0], hi[0])
    ax_mesh.set_ylim(lo[1], hi[1])
    ax_mesh.set_aspect("equal")
    ax_mesh.set_xlabel(f"x [m] ({meshes.frame_id or 'finger_base'})")
    ax_mesh.set_ylabel("y [m]")
    ax_mesh.legend(loc="upper left", fontsize=7)
    ax_mesh.grid(alpha=0.25)

    deg = np.degrees
    ax_theta.plot(run.t, deg(run.theta_ref), "k--", lw=1, label="θʳ")
    ax_theta.plot(run.t, deg(run.theta), "C0", lw=1.2, label="θ")
    (dot_ref,) = ax_theta.plot([], [], "ko", ms=4)
    (dot,) = ax_theta.plot([], [], "o", color="C0", ms=5)
    cursor = ax_theta.axvline(t0, color="0.5", lw=0.8)
    ax_theta.set_ylabel("tip angle [deg]")
    ax_theta.legend(loc="upper left", fontsize=7)
    ax_theta.grid(alpha=0.3)
    ax_theta.tick_params(labelbottom=False)
    ax_p.plot(run.t, run.pressure / 1e3, "C1", lw=1)
    cursor_p = ax_p.axvline(t0, color="0.5", lw=0.8)
    ax_p.set_ylabel("pressure [kPa]")
    ax_p.set_xlabel("time [s]")
    ax_p.grid(alpha=0.3)
    ax_theta.set_xlim(run.t[0], run.t[-1])
    title = fig.suptitle("", fontsize=9)

    out_path.parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(fig, str(out_path), dpi):
        for t in times:
            k = max(int(np.searchsorted(meshes.t, t + 1e-9, side="right")) - 1, 0)
            body.set_verts(list(meshes.triangles[k]))
            theta = float(np.interp(t, run.t, run.theta))
            ref = float(np.interp(t, run.t, run.theta_ref))
            if len(meshes.tip_t):
                tip = np.array([np.interp(t, meshes.tip_t, meshes.tip_xy[:, i]) for i in (0, 1)])
                for line, angle in ((actual, theta), (wanted, ref)):
                    d = arrow * np.array([math.cos(sign * angle), math.sin(sign * angle)])
                    line.set_data([tip[0], tip[0] + d[0]], [tip[1], tip[1] + d[1]])
            dot.set_data([t], [deg(theta)])
            dot_ref.set_data([t], [deg(ref)])
            cursor.set_xdata([t, t])
            cursor_p.set_xdata([t, t])
            title.set_text(f"{run.name}: t = {t:5.2f} s   θ = {deg(theta):6.2f}°   θʳ = {deg(ref):6.2f}°   "
                           f"|θ − θʳ| = {abs(deg(theta - ref)):5.2f}°   (mesh of t = {meshes.t[k]:.2f} s)")
            writer.grab_frame()
    return {"path": out_path, "frames": len(times), "fps": fps, "seconds": len(times) / fps,
            "simulated": (float(times[0]), float(times[-1])), "meshes": len(shown)}


def main(argv=None) -> int:
    """`finger animate BAG --out x.gif`: the command line of `animate`."""
    p = argparse.ArgumentParser(prog="finger animate", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, help="a bag directory (or its .mcap file)")
    p.add_argument("--out", type=Path, default=None,
                   help="output .gif (or .mp4 with ffmpeg); default results/<bag name>/animation.gif")
    p.add_argument("--fps", type=float, default=20, help="frames per second of animation (default 20)")
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second of animation (default 1)")
    p.add_argument("--start", type=float, default=None, help="first frame's simulated time [s] (default: the run's start)")
    p.add_argument("--end", type=float, default=None, help="last frame's simulated time [s] (default: the run's end)")
    p.add_argument("--namespace", default=None, type=absolute_namespace, help="the finger's namespace when the bag holds several")
    p.add_argument("--dpi", type=int, default=80, help="resolution (default 80: 768 x 320 pixels)")
    args = p.parse_args(argv)
    out = args.out or Path("results") / (args.bag.name if args.bag.is_dir() else args.bag.stem) / "animation.gif"
    try:
        info = animate(args.bag, out, fps=args.fps, speed=args.speed, start=args.start, end=args.end,
                       namespace=args.namespace, dpi=args.dpi)
    except (AnimationError, EvaluationError) as exc:
        print(f"finger animate: {exc}", file=sys.stderr)
        return 1
    a, b = info["simulated"]
    print(f"wrote {info['path']}: {info['frames']} frames at {info['fps']:g} fps ({info['seconds']:.1f} s), "
          f"simulated {a:.2f}-{b:.2f} s, {info['meshes']} recorded meshes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
