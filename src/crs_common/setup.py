"""ament_python package crs_common: the project's shared core (SE(3) math, validation, pose error) and its ROS layer (interface table, message conversions, node base, diagnostics, test harness)."""

from setuptools import find_packages, setup

package_name = "crs_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"crs_common.ros": ["fastdds_profile.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CRS PBVS simulator developers",
    maintainer_email="dev@crs-pbvs.invalid",
    description="Shared core of the CRS PBVS simulator: SE(3) math, validation, pose error, and the ROS interface table, conversions, node base, diagnostics and test harness.",
    license="Apache-2.0",
)
