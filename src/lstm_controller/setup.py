import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "finger_common"))  # its packaging, before it is installed
from finger_common.packaging import cmdclass, ros_data_files  # noqa: E402

package_name = "lstm_controller"
SCRIPTS = [
    "lstm_controller = lstm_controller.node:main",
]  # each also gets lib/<package>/<name> for ros2 run (finger_common.packaging)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=ros_data_files(package_name, SCRIPTS) + [
        ("share/" + package_name + "/models/default", sorted(glob("models/default/*"))),
    ],
    # torch: the CPU wheel from PyPI; finger_sim only for training and the tests
    install_requires=["setuptools", "numpy", "torch"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="LSTM inverse-model controllers (open and closed loop) and a default model; their training is in trainer.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": SCRIPTS},
    cmdclass=cmdclass(),
)
