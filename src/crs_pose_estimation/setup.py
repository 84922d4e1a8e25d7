"""ament_python package crs_pose_estimation: POSIT, refined POSIT, EPnP and EKF pose estimators, and the pose_estimator node that selects one by parameter."""

from setuptools import find_packages, setup

package_name = "crs_pose_estimation"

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
    description="POSIT, refined POSIT, EPnP and EKF pose estimators, and the pose_estimator node that selects one by parameter.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "pose_estimator_node = crs_common.ros.entry_points:pose_estimator_node",
        ],
    },
)
