"""The lib/ shims and ament marker every setup.py gets from its console scripts (finger_common.packaging)."""
import os
import subprocess
import sys

import pytest

from finger_common.packaging import console_script, ros_data_files, shim_text


def test_a_shim_runs_its_console_scripts_function_with_the_prefixs_python(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "package.xml").write_text("<package/>")
    (tmp_path / "demo_mod.py").write_text("import sys\n\ndef main():\n    print('args', sys.argv[1:])\n    return 3\n")
    files = dict(ros_data_files("demo", ["demo_exe = demo_mod:main"]))
    assert files["share/ament_index/resource_index/packages"] == ["build/ament/demo/demo"]
    assert files["share/demo"] == ["package.xml"]
    [shim] = files["lib/demo"]
    assert os.access(shim, os.X_OK)
    done = subprocess.run([shim, "--ros-args", "-r", "a:=b"], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, PYTHONPATH=str(tmp_path), PATH=os.path.dirname(sys.executable)))
    assert (done.returncode, done.stdout.strip()) == (3, "args ['--ros-args', '-r', 'a:=b']"), done.stderr


@pytest.mark.parametrize("spec", ["demo_exe", "demo_exe = demo_mod", "= demo_mod:main", "x = m:not-a-name"])
def test_a_malformed_console_script_is_one_line(spec):
    with pytest.raises(ValueError, match=r"console script .*: expected 'name = module:function'$"):
        console_script(spec)


def test_the_shim_names_its_console_script():
    text = shim_text("demo", "demo_exe = demo_mod:main")
    assert "from the console script demo_exe = demo_mod:main" in text and "from demo_mod import main;" in text
