from glob import glob

from setuptools import find_packages, setup

package_name = "quad_hw_bridge"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
    ],
    package_data={package_name: ["assets/*"]},
    include_package_data=True,
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="G2P maintainers",
    maintainer_email="g2p@example.org",
    description="Robot link over ZeroMQ: DAQ-side server, ROS-side bridge, PI tendon tension controller.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hw_bridge = quad_hw_bridge.hw_bridge_node:main",
            "daq_server = quad_hw_bridge.daq_server_node:main",
            "tension_controller = quad_hw_bridge.tension_controller_node:main",
        ],
    },
)
