from glob import glob

from setuptools import find_packages, setup

package_name = "lstm_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/models/default", sorted(glob("models/default/*"))),
        ("lib/" + package_name, ["lib_shims/lstm_controller"]),
    ],
    # torch: the CPU wheel from PyPI; finger_sim only for training and the tests
    install_requires=["setuptools", "numpy", "torch"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="LSTM inverse-model controllers (open and closed loop), their trainer and a default model.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": ["lstm_controller = lstm_controller.node:main"]},
)
