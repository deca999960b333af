"""The main job of the simulator: finger_ramp writes its plot and table, and refuses bad input clearly."""
from finger_sim import ramp


def test_ramp_writes_plot_table_and_csv(tmp_path, capsys):
    out = tmp_path / "ramp"
    assert ramp.main(["--nodes", "1200", "--rise", "1", "--hold", "0.5", "--out", str(out)]) == 0
    for name in ("ramp.png", "ramp.md", "ramp.csv"):
        assert (out / name).stat().st_size > 0
    text = capsys.readouterr().out
    assert "| pressure [kPa] | tip angle θ [deg]" in text
    rows = (out / "ramp.csv").read_text().splitlines()
    assert rows[0].startswith("time,pressure,tip_angle") and len(rows) == 1 + 50


def test_ramp_refuses_pressure_beyond_the_limit(tmp_path, capsys):
    assert ramp.main(["--p-max", "1e6", "--out", str(tmp_path)]) == 2
    assert "--p-max" in capsys.readouterr().err


def test_ramp_reports_an_unwritable_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert ramp.main(["--nodes", "1200", "--rise", "0.2", "--hold", "0", "--out", str(blocker / "sub")]) == 2
    assert "cannot write results" in capsys.readouterr().err
