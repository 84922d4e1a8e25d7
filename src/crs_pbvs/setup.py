"""ament_python package crs_pbvs: PBVS control law and controller node, rosbag2 MCAP recording and replay, scenario runner, plots and the crs-pbvs command line."""

from setuptools import find_packages, setup

package_name = "crs_pbvs"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    package_data={"crs_pbvs.experiment": ["scenarios/*.yaml"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CRS PBVS simulator developers",
    maintainer_email="dev@crs-pbvs.invalid",
    description="PBVS control law and controller node, rosbag2 MCAP recording and replay, scenario runner, plots and the crs-pbvs command line.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "pbvs_controller_node = crs_common.ros.entry_points:pbvs_controller_node",
            "bag_recorder_node = crs_common.ros.entry_points:bag_recorder_node",
            "bag_player_node = crs_common.ros.entry_points:bag_player_node",
            "scene_node = crs_common.ros.entry_points:scene_node",
            "foxglove_bridge_node = crs_common.ros.entry_points:foxglove_bridge_node",
            "crs-pbvs = crs_pbvs.cli:main",
        ],
    },
)
