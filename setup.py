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
    install_requires=[
        "numpy",
        "PyYAML",
        "python-can",
        "rosbags",
        "matplotlib",
        "numba",
        "scipy",
        "tqdm",
        "optuna",
        "mujoco",
    ],
    extras_require={"postgresql": ["psycopg[binary]"]},
    zip_safe=False,
    maintainer="cdam_control maintainers",
    maintainer_email="maintainers@cdam-control.invalid",
    description="LESO + AST-FONTSMC control of a cable-driven aerial manipulator",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cdam-sim = cdam_control.entry:cdam_sim",
            "cdam-tune = cdam_control.entry:cdam_tune",
            "cdam-analyze = cdam_control.entry:cdam_analyze",
            "cdam-identify = cdam_control.entry:cdam_identify",
            "controller_node = cdam_control.entry:controller_node",
            "reference_node = cdam_control.entry:reference_node",
            "plant_sim_node = cdam_control.entry:plant_sim_node",
            "driver_node = cdam_control.entry:driver_node",
            "sim_rig = cdam_control.entry:sim_rig",
            "control_manager = cdam_control.entry:control_manager",
            "bag_recorder_node = cdam_control.entry:bag_recorder_node",
            "excitation_node = cdam_control.entry:excitation_node",
        ],
    },
)
