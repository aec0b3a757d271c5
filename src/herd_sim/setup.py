from glob import glob

from setuptools import find_packages, setup

PACKAGE = "herd_sim"

# Executables: `ros2 run herd_sim <name>` finds lib/herd_sim/<name> (setup.cfg install_scripts).
CONSOLE_SCRIPTS = [
    "simulator = herd_sim.sim_node:main",
    "bringup = herd_sim.bringup:main",
    # Many episodes through the stack, checked (docs/reliability.md, "Soak").
    "soak = herd_sim.soak:main",
    "record = herd_sim.bag.recorder_node:main",
    "play = herd_sim.bag.player_node:main",
    "bag_info = herd_sim.bag.info_cli:main",
    "bag_recover = herd_sim.bag.info_cli:recover_main",
    "bag_report = herd_sim.bag.report_cli:main",
    # Any installed controller (herd.controllers entry points) as a node, and the batched evaluator.
    "controller = herd_sim.controller_node:main",
    "evaluate = herd_sim.evaluate:main",
    "experiments = herd_sim.experiments:main",
    # The running stack live in Foxglove (Foxglove WebSocket protocol, foxglove-sdk).
    "viz = herd_sim.viz_node:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
        ("share/" + PACKAGE + "/foxglove", glob("foxglove/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="herd developers",
    maintainer_email="herd-dev@example.com",
    description="Flock (Reynolds boids with fear of a shepherd) simulator, the paper's scenes, episodes and metrics, the simulator node and MCAP bag tools.",
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
