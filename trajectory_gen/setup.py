from glob import glob

from setuptools import find_packages, setup

package_name = "trajectory_gen"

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
    description="Cyclic joint-space tasks (trot, closed orbits) for the quadruped's legs.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "trajectory_generator = trajectory_gen.trajectory_node:main",
        ],
    },
)
