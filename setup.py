"""Build script of the ROS 2 (ament_python) package dov_align_ros.

Two install routes put the executables where ``ros2 run`` looks
(``<prefix>/lib/dov_align_ros/``) and the ament index marker in place:

* ``colcon build``: setup.cfg's ``install_scripts`` sends the console scripts to
  ``lib/dov_align_ros``;
* ``pip install .`` ignores setup.cfg, so the same executables ship as data_files
  (small launchers in ``ros_lib/``) beside the console scripts in ``bin/``.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "dov_align_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    package_dir={"": "src"},
    packages=find_packages("src"),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
        (f"lib/{PACKAGE}", sorted(glob("ros_lib/*"))),
    ],
    install_requires=[
        "numpy>=1.24,<3",
        "scipy>=1.10,<2",
        "PyYAML>=6,<7",
        "rosbags>=0.11,<0.12",
        "matplotlib>=3.7,<4",
        "tqdm>=4.60,<5",
    ],
    extras_require={
        # The ROS 2 Jazzy Python wheels, for a machine without a ROS install.
        "ros": [
            "ros-jazzy-rclpy>=7.1,<8",
            "ros-jazzy-common-interfaces>=5.3,<6",
            "ros-jazzy-rmw-fastrtps-cpp>=8.4,<9",
        ],
        "test": ["pytest>=8,<10", "ruff>=0.5", "mypy>=1.10", "colcon-core>=0.15", "colcon-ros>=0.4"],
    },
    python_requires=">=3.10",
    zip_safe=True,
    maintainer="dov_align_ros developers",
    maintainer_email="dev@dov-align.invalid",
    description="Single-axis rotating SINS alignment with deflection-of-the-vertical estimation",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "imu_sim_node = dov_align_ros.ros.sim_node:main",
            "alignment_node = dov_align_ros.ros.alignment_node:main",
            "dov-align = dov_align_ros.offline.cli:main",
        ],
    },
)
