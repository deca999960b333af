"""The animation from a bag: the committed reference bag rendered to a short GIF (few frames)."""
from pathlib import Path

import numpy as np
import pytest

from finger_bringup.animate import AnimationError, animate, frame_times, main, read_meshes

BAG = Path(__file__).resolve().parents[3] / "bags" / "pi_reference"


def test_reads_the_recorded_meshes_and_tip():
    m = read_meshes(BAG)
    # 100 lockstep steps, mesh_every 10: the meshes of steps 0, 10, ..., 100
    assert np.allclose(m.t, np.arange(11) * 0.5)
    assert all(tri.shape == m.triangles[0].shape and tri.shape[1:] == (3, 2) for tri in m.triangles)
    assert m.frame_id == "finger_base"
    # the rest shape is the 0.1 m x 0.02 m finger; at 5 s it has curled towards -y
    assert np.allclose(m.triangles[0].reshape(-1, 2).max(axis=0), [0.1, 0.02])
    assert m.triangles[-1][..., 1].min() < -0.03
    assert len(m.tip_t) == 101 and m.tip_xy.shape == (101, 2)


def test_frame_times():
    assert np.allclose(frame_times(0.0, 1.0, fps=4, speed=1.0), [0, 0.25, 0.5, 0.75, 1.0])
    assert np.allclose(frame_times(0.0, 1.0, fps=2, speed=2.0), [0.0, 1.0])
    with pytest.raises(AnimationError, match="positive"):
        frame_times(0.0, 1.0, fps=0, speed=1.0)
    with pytest.raises(AnimationError, match="before start"):
        frame_times(2.0, 1.0, fps=4, speed=1.0)


def test_gif_of_a_few_frames(tmp_path):
    from PIL import Image

    out = tmp_path / "sub" / "finger.gif"
    info = animate(BAG, out, fps=4, start=3.0, end=4.0, dpi=40)
    assert info["frames"] == 5 and info["simulated"] == (3.0, 4.0)
    with Image.open(out) as im:
        assert im.size == (384, 160) and im.n_frames == 5
        assert im.info["duration"] == 250  # ms per frame at 4 fps
        frames = []
        for i in (0, 4):
            im.seek(i)
            frames.append(np.asarray(im.convert("RGB"), dtype=int))
    assert np.abs(frames[0] - frames[1]).sum() > 0  # the finger moved, the cursor moved


def test_cli(tmp_path, capsys):
    out = tmp_path / "cli.gif"
    assert main([str(BAG), "--out", str(out), "--fps", "2", "--end", "0.5", "--dpi", "30"]) == 0
    assert out.is_file() and "2 frames" in capsys.readouterr().out
    assert main([str(tmp_path / "missing"), "--out", str(out)]) == 1
    assert "no such bag" in capsys.readouterr().err


def test_refuses_unknown_formats(tmp_path):
    with pytest.raises(AnimationError, match="gif or an .mp4"):
        animate(BAG, tmp_path / "x.avi")


def test_mp4_needs_ffmpeg(tmp_path):
    from matplotlib import animation

    if animation.writers.is_available("ffmpeg"):
        info = animate(BAG, tmp_path / "x.mp4", fps=2, end=0.5, dpi=40)
        assert info["frames"] == 2 and (tmp_path / "x.mp4").stat().st_size > 0
    else:
        with pytest.raises(AnimationError, match="ffmpeg"):
            animate(BAG, tmp_path / "x.mp4")


# --- the RViz config and the Foxglove layout (shipped in config/, rendered nowhere here) ------------

CONFIG = Path(__file__).resolve().parents[1] / "config"


def _installed_config_files():
    """share/finger_bringup/config/* as setup.py's data_files lists them (setup.py run in its folder)."""
    import os
    import runpy

    import setuptools

    captured, original, cwd = {}, setuptools.setup, os.getcwd()
    setuptools.setup = lambda **kw: captured.update(kw)
    try:
        os.chdir(CONFIG.parent)
        runpy.run_path("setup.py", run_name="__main__")
    finally:
        setuptools.setup = original
        os.chdir(cwd)
    return [f for dest, files in captured["data_files"] if dest == "share/finger_bringup/config" for f in files]


def test_visualisation_configs_are_installed():
    installed = _installed_config_files()
    assert "config/finger.rviz" in installed and "config/foxglove_layout.json" in installed
    assert "config/run_pi.yaml" in installed


def test_rviz_config_shows_the_mesh_in_its_frame():
    import yaml

    rviz = yaml.safe_load((CONFIG / "finger.rviz").read_text())
    manager = rviz["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == read_meshes(BAG).frame_id == "finger_base"
    displays = {d["Class"]: d for d in manager["Displays"]}
    assert all(c.startswith("rviz_default_plugins/") for c in displays)
    marker = displays["rviz_default_plugins/Marker"]
    assert marker["Topic"]["Value"] == "/finger/mesh" and marker["Enabled"]
    assert marker["Topic"]["Reliability Policy"] == "Reliable"  # what the simulator offers (LATEST_QOS)
    assert marker["Namespaces"] == {"finger": True}  # the Marker's ns
    assert displays["rviz_default_plugins/PointStamped"]["Topic"]["Value"] == "/finger/tip"
    assert manager["Views"]["Current"]["Class"] == "rviz_default_plugins/TopDownOrtho"  # the finger's plane is XY
    assert {p["Class"] for p in rviz["Panels"]} <= {"rviz_common/Displays", "rviz_common/Views"}


def _leaves(node):
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def _evaluate_path(msg, path):
    """A Foxglove message path (``field.sub[0].x``) evaluated on a decoded message."""
    import re

    value = msg
    for name, index in re.findall(r"\.?(\w+)(?:\[(\d+)\])?", path):
        value = getattr(value, name)
        if index:
            value = value[int(index)]
    return value


def test_foxglove_layout_plots_fields_that_the_bag_has():
    import json

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    layout = json.loads((CONFIG / "foxglove_layout.json").read_text())
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)
    three_d = panels["3D!finger"]
    assert three_d["followTf"] == "finger_base" and three_d["topics"]["/finger/mesh"]["visible"]
    paths = [s["value"] for k, p in panels.items() if k.startswith("Plot!") for s in p["paths"]]
    for wanted in ("/finger/state.position[0]", "/finger/reference.points[0].positions[0]",
                   "/finger/state.effort[0]"):
        assert wanted in paths
    # every plotted path resolves to a number on a message of the reference bag
    topics = {p.split(".", 1)[0] for p in paths}
    first = {}
    with open(BAG / "pi_reference_0.mcap", "rb") as f:
        for _s, channel, _m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=sorted(topics)):
            first.setdefault(channel.topic, msg)
            if len(first) == len(topics):
                break
    assert set(first) == topics
    for path in paths:
        topic, field = path.split(".", 1)
        assert isinstance(_evaluate_path(first[topic], field), float), path
