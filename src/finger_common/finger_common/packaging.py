"""The files `ros2 run` and `ros2 launch` need beside a pip install, made from a package's console scripts.

pip ignores setup.cfg's ``install_scripts``, so a pip install has no ``lib/<package>/<executable>``
and no ament index marker: ``ros2 run`` and ``ros2 launch`` then report the package not found. Every
setup.py of this project, and a plug-in's (docs/controllers.md), passes its console scripts here and
gets the ``data_files`` that install both, so a node's module is named once, in ``console_scripts``.
Only the standard library: setup.py imports this before anything is installed.

    setup(..., entry_points={"console_scripts": SCRIPTS}, cmdclass=cmdclass(),
          data_files=ros_data_files("my_pkg", SCRIPTS) + [...])
"""
from __future__ import annotations

import os
from pathlib import Path

SHIM = """#!/bin/sh
# `ros2 run {package} {name}`, made by finger_common.packaging from the console script {name} = {target}.
# The Python of the prefix this file is installed in (<prefix>/lib/{package}/{name}), so no venv need
# be first on PATH; python3 on PATH where that prefix has none (a colcon workspace). A signal before
# the node installs its own handlers (while Python imports) ends it at once, without a traceback.
py="$(dirname "$0")/../../bin/python3"
[ -x "$py" ] || py=python3
exec "$py" -c 'import os, signal, sys; sys.argv.pop(0); [signal.signal(s, lambda *_: os._exit(0)) for s in (signal.SIGINT, signal.SIGTERM)]; from {module} import {function}; sys.exit({function}())' "$0" "$@"
"""


def console_script(spec: str) -> tuple[str, str, str]:
    """``"name = module:function"`` as (name, module, function); a malformed one is one line."""
    name, _, target = (part.strip() for part in spec.partition("="))
    module, _, function = (part.strip() for part in target.partition(":"))
    if not (name and module and function.isidentifier()):
        raise ValueError(f"console script {spec!r}: expected 'name = module:function'")
    return name, module, function


def shim_text(package: str, spec: str) -> str:
    name, module, function = console_script(spec)
    return SHIM.format(package=package, name=name, target=f"{module}:{function}", module=module, function=function)


def ros_data_files(package: str, console_scripts: list[str], build: str = "build/ament") -> list[tuple[str, list[str]]]:
    """``data_files`` for the ament index marker, package.xml (if there is one) and a
    ``lib/<package>/<name>`` shim per console script; the generated files go under ``build``
    (relative to the setup.py folder, which pip and colcon run it in)."""
    folder = Path(build) / package
    (folder / "lib").mkdir(parents=True, exist_ok=True)
    marker = folder / package
    marker.write_text("")
    shims = []
    for spec in console_scripts:
        shim = folder / "lib" / console_script(spec)[0]
        shim.write_text(shim_text(package, spec))
        os.chmod(shim, 0o755)
        shims.append(str(shim))
    files = [("share/ament_index/resource_index/packages", [str(marker)]), ("lib/" + package, shims)]
    if Path("package.xml").is_file():
        files.append(("share/" + package, ["package.xml"]))
    return files


def cmdclass() -> dict:
    """setuptools' editable install skips ``data_files`` (it asks the distribution for ``has_data``,
    which has ``has_data_files``), so ``pip install -e`` would leave no shims, markers or share/:
    install them as copies, as a regular install does."""
    from setuptools.command.editable_wheel import editable_wheel

    class EditableWheelWithData(editable_wheel):
        def _run_install(self, category: str) -> None:
            if category == "data" and self.distribution.has_data_files():
                self.run_command("install_data")
            else:
                super()._run_install(category)

    return {"editable_wheel": EditableWheelWithData}
