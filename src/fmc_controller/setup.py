from glob import glob

from setuptools import find_packages, setup

package_name = "fmc_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/weights", sorted(glob("weights/*.yaml"))),
        ("lib/" + package_name, ["lib_shims/pi_controller", "lib_shims/fmc_controller"]),
    ],
    install_requires=["setuptools", "numpy", "PyYAML"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="Finite memory controllers (the paper's FMC) and the PI as their special case.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": ["pi_controller = fmc_controller.pi_node:main",
                                      "fmc_controller = fmc_controller.fmc_node:main"]},
)
