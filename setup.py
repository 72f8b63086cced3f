"""ament_python / setuptools build of dmp_handover.

Works with ``colcon build`` (executables in ``lib/dmp_handover`` for ``ros2 run``) and with
``pip install`` (console scripts in the environment's ``bin``).
"""

from glob import glob
from os.path import isfile

from setuptools import find_packages, setup

PACKAGE = "dmp_handover"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={
        PACKAGE: ["kinematics/urdf/*.urdf", "data/*.yaml"],
    },
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),  # ROS parameter files only
        (f"share/{PACKAGE}/urdf", glob(f"{PACKAGE}/kinematics/urdf/*.urdf")),
        # every file under bags/, in its folder (the bags, bags/kth/ and its bags, licences)
        *[
            (f"share/{PACKAGE}/{d}", [f for f in glob(f"{d}/*") if isfile(f)])
            for d in sorted({p.rsplit("/", 1)[0] for p in glob("bags/**/*", recursive=True)
                             if isfile(p)})
        ],
    ],
    install_requires=["setuptools"],
    extras_require={
        "bench": [
            "movement_primitives==0.9.1", "pytransform3d==3.18.0", "lxml==6.2.1",
            "pydmps==0.2", "threadpoolctl==3.6.0", "pyinstrument==5.1.3",
        ],
    },
    zip_safe=False,
    maintainer="dmp_handover developers",
    maintainer_email="dev@dmp-handover.invalid",
    description="Human-robot handover with Dynamic Movement Primitives on a KUKA LWR 4+",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "dmp-handover = dmp_handover.cli:main",
            "skeleton_adapter = dmp_handover.nodes.skeleton_adapter:main",
            "dmp_node = dmp_handover.nodes.dmp_node:main",
            "lwr_driver = dmp_handover.nodes.lwr_driver:main",
            "bag_replay = dmp_handover.nodes.bag_replay:main",
            "robot_recorder = dmp_handover.nodes.recorder:main",
            "robot_description = dmp_handover.nodes.robot_description:main",
            "joint_trajectory_controller_mock = "
            "dmp_handover.nodes.joint_trajectory_controller_mock:main",
            "forward_command_controller_mock = "
            "dmp_handover.nodes.forward_command_controller_mock:main",
        ],
    },
)
