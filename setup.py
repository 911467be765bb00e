"""Build script of the ROS 2 (ament_python) package dov_align_ros.

Two install routes put the executables where ``ros2 run`` looks
(``<prefix>/lib/dov_align_ros/``) and the ament index marker in place:

* ``colcon build``: setup.cfg's ``install_scripts`` sends the console scripts to
  ``lib/dov_align_ros``;
* ``pip install .`` ignores setup.cfg, so the same executables ship as data_files
  (small launchers in ``ros_lib/``) beside the console scripts in ``bin/``.
"""

import subprocess
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

PACKAGE = "dov_align_ros"


class BuildPyWithCommit(build_py):
    """Record the git commit of the source in the built ``core/build_info.py`` (the survey table's
    ``software_commit`` of an installed package, which has no git beside it)."""

    def run(self):
        super().run()
        try:
            commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True,
                                    cwd=Path(__file__).resolve().parent, timeout=10).stdout.strip() or None
        except OSError:
            commit = None
        target = Path(self.build_lib) / PACKAGE / "core" / "build_info.py"
        if commit and target.is_file():
            text = target.read_text().replace("COMMIT: str | None = None", f"COMMIT: str | None = {commit!r}")
            target.write_text(text)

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
        "apsw>=3.40",  # SQLite as rosbags reads it: the reader takes a sqlite3 bag's rows through it directly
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
        # dov-align survey --scheduler ADDRESS: the survey on an existing Dask distributed cluster.
        "dask": ["dask[distributed]>=2024.1"],
    },
    python_requires=">=3.10",
    cmdclass={"build_py": BuildPyWithCommit},
    zip_safe=True,
    maintainer="dov_align_ros developers",
    maintainer_email="dev@dov-align.invalid",
    description="Single-axis rotating SINS alignment with deflection-of-the-vertical estimation",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "imu_sim_node = imu_sim_ros.ros.sim_node:main",
            "alignment_node = dov_align_ros.ros.alignment_node:main",
            "dov-align = dov_align_ros.offline.cli:main",
        ],
    },
)
