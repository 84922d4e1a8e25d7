"""ament_python package crs_vision_sim: Pinhole camera and object model, and the vision_sim node that projects the object into image features."""

from setuptools import find_packages, setup

package_name = "crs_vision_sim"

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
    description="Pinhole camera and object model, and the vision_sim node that projects the object into image features.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "vision_sim_node = crs_common.ros.entry_points:vision_sim_node",
        ],
    },
)
