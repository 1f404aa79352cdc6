"""gait_support: ament_python package, installable with pip (``pip install -e .``) or colcon."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "gait_support"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Which muscles hold a walking person up: ROS 2 decomposition of the vertical GRF "
                "(Anderson & Pandy 2003)",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=["gait_support*"]),
    package_data={PACKAGE: ["data/*"]},
    include_package_data=False,
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.xml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.py"))),
    ],
    # Runtime dependencies are pinned in requirements.lock (ROS 2 wheels come from PyPI); they are
    # not repeated here so that `pip install -e .` never re-resolves the ROS stack.
    install_requires=[],
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "gait-support=gait_support.cli:main",
            "gait-support-replay=gait_support.nodes.replay:main",
            "gait-support-decomposition=gait_support.nodes.decomposition:main",
            "gait-support-logger=gait_support.nodes.logger:main",
        ],
    },
)
