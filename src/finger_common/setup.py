from setuptools import find_packages, setup

package_name = "finger_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "PyYAML", "mcap", "zstandard", "lz4"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="What every part of the soft-finger stack shares: topics, QoS, the controller node, bags, the launcher.",
    license="Apache-2.0",
    tests_require=["pytest"],
)
