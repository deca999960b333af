from glob import glob

from setuptools import find_packages, setup

package_name = "finger_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # parameter files and run descriptions; the RViz config and the Foxglove layout
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml") + glob("config/*.rviz")
                                                     + glob("config/*.json"))),
        ("share/" + package_name + "/launch", sorted(glob("launch/*.launch.py"))),
        ("lib/" + package_name, ["lib_shims/finger", "lib_shims/recorder"]),
    ],
    install_requires=["setuptools", "PyYAML", "numpy", "scipy", "matplotlib", "mcap", "mcap-ros2-support", "zstandard",
                      "lz4", "ray"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="Topics, QoS, launcher, evaluation, launch files and configs of the soft-finger graph.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": ["finger = finger_bringup.finger_main:main",
                                      "recorder = finger_bringup.recorder_node:main"]},
)
