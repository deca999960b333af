from setuptools import find_packages, setup

package_name = "trainer"


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("lib/" + package_name, ["lib_shims/trainer"]),
    ],
    install_requires=["setuptools", "numpy", "scipy", "gymnasium", "stable-baselines3", "cma"],
    zip_safe=True,
    maintainer="Soft-finger control stack maintainers",
    maintainer_email="maintainers@soft-finger.invalid",
    description="Gymnasium environments and training of the soft finger's controllers.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": ["trainer = trainer.cli:main"]},
)
