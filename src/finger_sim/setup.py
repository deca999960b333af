import sys
from pathlib import Path

from setuptools import find_packages, setup

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "finger_common"))  # its packaging, before it is installed
from finger_common.packaging import cmdclass, ros_data_files  # noqa: E402

package_name = "finger_sim"
SCRIPTS = [
    "finger_ramp = finger_sim.ramp:main",
    "finger_characterize = finger_sim.characterize:main",
    "finger_rom = finger_sim.rom:main",
    "finger_sim = finger_sim.sim_node:main",
    "reference_publisher = finger_sim.reference_node:main",
    "oracle_controller = finger_sim.oracle_node:main",
]  # each also gets lib/<package>/<name> for ros2 run (finger_common.packaging)

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["roms/*.npz", "roms/*.yaml"]},  # the shipped reduced models
    data_files=ros_data_files(package_name, SCRIPTS),
    install_requires=["setuptools", "numpy", "scipy", "numba", "triangle", "qdldl", "threadpoolctl", "matplotlib", "PyYAML"],
    zip_safe=False,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="FEM simulation of a pneumatic soft finger whose output is the tip angle.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": SCRIPTS},
    cmdclass=cmdclass(),
)
