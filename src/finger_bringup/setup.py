import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "finger_common"))  # its packaging, before it is installed
from finger_common.packaging import cmdclass, ros_data_files  # noqa: E402

package_name = "finger_bringup"
SCRIPTS = [
    "finger = finger_bringup.finger_main:main",
    "recorder = finger_bringup.recorder_node:main",
]  # each also gets lib/<package>/<name> for ros2 run (finger_common.packaging)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=ros_data_files(package_name, SCRIPTS) + [
        # parameter files and run descriptions; the RViz config and the Foxglove layout
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml") + glob("config/*.rviz")
                                                     + glob("config/*.json"))),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=["setuptools", "PyYAML", "numpy", "scipy", "matplotlib", "mcap", "mcap-ros2-support", "zstandard",
                      "lz4", "ray"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="The top of the soft-finger stack: the finger CLI, recorder, evaluation, reproduction, launch files and configs.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": SCRIPTS},
    cmdclass=cmdclass(),
)
