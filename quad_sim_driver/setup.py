from glob import glob

from setuptools import find_packages, setup

package_name = "quad_sim_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*") + glob("../config/sim_driver.yaml")),
        ("share/" + package_name + "/model", glob(package_name + "/assets/*.xml")),
    ],
    package_data={package_name: ["assets/*"]},
    include_package_data=True,
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="G2P maintainers",
    maintainer_email="g2p@example.org",
    description="MuJoCo simulation of the tendon-driven quadruped behind the robot's topics and services.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_driver = quad_sim_driver.sim_driver_node:main",
        ],
    },
)
