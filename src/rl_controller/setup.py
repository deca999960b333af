from glob import glob

from setuptools import find_packages, setup

package_name = "rl_controller"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("lib/" + package_name, ["lib_shims/rl_controller"]),
    ] + [("share/" + package_name + "/" + folder, sorted(glob(folder + "/*")))
         for folder in sorted(glob("policies/*"))],
    install_requires=["setuptools", "numpy", "stable-baselines3"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="The paper's plain RL controllers (SB3 policies) as a deployable node, without the trainer.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": ["rl_controller = rl_controller.node:main"]},
)
