"""ament_python package 'vbi'. ROS 2 packages come from the ROS install (colcon) or requirements.txt (pip)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "vbi"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Vehicle–bridge interaction simulator (Marchesiello et al., 1999) as ROS 2 nodes",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=["vbi", "vbi.*", "vbi_common", "bridge_sim", "vehicle_sim"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/msg_config",
         sorted(glob("msg_config/*.yaml") + glob("msg_config/*.json") + glob("msg_config/*.xml"))),
        (f"share/{PACKAGE}/msg_config/vehicles", sorted(glob("msg_config/vehicles/*"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=[
        "numpy",
        "scipy",
        "PyYAML",
        "pydantic>=2",
        "matplotlib",
        "tqdm",
        "threadpoolctl",
        "setuptools",
    ],
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "vbi = vbi.cli:main",
            "bridge_node = vbi.ros.bridge_node:main",
            "vehicle_node = vbi.ros.vehicle_node:main",
            "recorder_node = vbi.ros.recorder_node:main",
            "replay_node = vbi.ros.replay_node:main",
        ],
    },
)
