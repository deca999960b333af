from glob import glob

from setuptools import find_packages, setup

package_name = "trainer"


def shipped(folder):
    """(share/trainer/<sub>, [files]) for every folder of shipped trained controllers."""
    out = {}
    for path in glob(f"{folder}/**/*", recursive=True):
        if not path.endswith("/") and "/." not in path and not glob(path + "/*"):
            out.setdefault("share/" + package_name + "/" + path.rsplit("/", 1)[0], []).append(path)
    return sorted(out.items())


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("lib/" + package_name, ["lib_shims/trainer", "lib_shims/rl_controller"]),
    ] + shipped("policies"),
    install_requires=["setuptools", "numpy", "gymnasium", "stable-baselines3", "cma"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="Gymnasium environments and training of the soft finger's controllers; the plain RL controller node.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": ["trainer = trainer.cli:main",
                                      "rl_controller = trainer.policy_node:main"]},
)
