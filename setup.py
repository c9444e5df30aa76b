"""ament_python package `cdam_control` (also pip-installable)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "cdam_control"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    python_requires=">=3.10",
    install_requires=["numpy", "PyYAML", "python-can", "rosbags", "matplotlib", "numba", "scipy", "tqdm", "optuna"],
    extras_require={"postgresql": ["psycopg[binary]"]},
    zip_safe=False,
    maintainer="cdam_control maintainers",
    maintainer_email="maintainers@cdam-control.invalid",
    description="LESO + AST-FONTSMC control of a cable-driven aerial manipulator",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cdam-sim = cdam_control.sim:main",
            "cdam-tune = cdam_control.tune:main",
            "cdam-analyze = cdam_control.analysis:main",
            "cdam-identify = cdam_control.identify:main",
            "controller_node = cdam_control.controller_node:main",
            "reference_node = cdam_control.reference_node:main",
            "plant_sim_node = cdam_control.plant_sim_node:main",
            "driver_node = cdam_driver.driver_node:main",
            "sim_rig = cdam_control.sim_rig:main",
            "bag_recorder_node = cdam_control.bag_recorder_node:main",
        ],
    },
)
