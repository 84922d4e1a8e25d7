"""ament_python package crs_robot_sim: DH kinematics and Jacobian of the CRS Catalyst-5T arm, and the robot_sim node that integrates joint velocities."""

from setuptools import find_packages, setup

package_name = "crs_robot_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CRS PBVS simulator developers",
    maintainer_email="dev@crs-pbvs.invalid",
    description="DH kinematics and Jacobian of the CRS Catalyst-5T arm, and the robot_sim node that integrates joint velocities.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "robot_sim_node = crs_common.ros.entry_points:robot_sim_node",
        ],
    },
)
