from setuptools import find_packages, setup

package_name = "finger_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["roms/*.npz", "roms/*.yaml"]},  # the shipped reduced models
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("lib/" + package_name, ["lib_shims/finger_sim", "lib_shims/reference_publisher",
                                         "lib_shims/oracle_controller"]),
    ],
    install_requires=["setuptools", "numpy", "scipy", "numba", "triangle", "qdldl", "threadpoolctl", "matplotlib", "PyYAML"],
    zip_safe=False,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="FEM simulation of a pneumatic soft finger whose output is the tip angle.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "finger_ramp = finger_sim.ramp:main",
            "finger_characterize = finger_sim.characterize:main",
            "finger_rom = finger_sim.rom:main",
            "finger_sim = finger_sim.sim_node:main",
            "reference_publisher = finger_sim.reference_node:main",
            "oracle_controller = finger_sim.oracle_node:main",
        ],
    },
)
