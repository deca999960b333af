"""The one tracking plot, in the layouts of `finger run`, `finger evaluate` and the report."""
import numpy as np

from finger_bringup.plots import ANGLE, ERROR, PRESSURE, Curve, tracking_plot

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _curve(label, offset):
    t = 10.0 + np.arange(21) * 0.05
    ref = 0.3 * np.sin(t)
    return Curve(label, t, ref + offset, ref, 1000.0 * t, note=f"offset {offset}")


def test_layouts(tmp_path):
    one, two = _curve("a", 0.01), _curve("b", -0.02)
    fig = tracking_plot(tmp_path / "evaluate.png", [one, two])
    assert [ax.get_ylabel() for ax in fig.axes] == ["tip angle [deg]", "tracking error θ − θʳ [deg]",
                                                    "pressure [kPa]"]
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["reference θʳ", "θ, a", "θ, b"]
    fig = tracking_plot(tmp_path / "run.png", [one], (ANGLE, PRESSURE), title="a: average")
    assert fig.axes[0].get_title() == "a: average" and len(fig.axes) == 2
    fig = tracking_plot(tmp_path / "fig.png", [one, two], (ANGLE,), angle_per_curve=True, from_zero=True)
    assert len(fig.axes) == 2 and fig.axes[0].get_lines()[0].get_xdata()[0] == 0.0
    fig = tracking_plot(tmp_path / "err.png", [one, two], (ERROR,))
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["a (offset 0.01)", "b (offset -0.02)"]
    assert np.allclose(fig.axes[0].get_lines()[0].get_ydata(), np.degrees(0.01))
    for name in ("evaluate.png", "run.png", "fig.png", "err.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC
