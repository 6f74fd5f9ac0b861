from glob import glob

from setuptools import find_packages, setup

package_name = "g2p_learner"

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
    description="G2P learner: motor babbling, per-leg inverse maps, refinement; MCAP recorder, replay and report.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "learner = g2p_learner.learner_node:main",
            "recorder = g2p_learner.recorder_node:main",
            "replay = g2p_learner.replay_node:main",
            "g2p_train_offline = g2p_learner.offline_train:main",
            "report = g2p_learner.report:main",
            "g2p_stack = g2p_learner.stack_node:main",
            "sweep = g2p_learner.sweep:main",
            "visualizer = g2p_learner.visualizer_node:main",
        ],
    },
)
