from glob import glob

from setuptools import find_packages, setup

PACKAGE = "herd_baselines"

# Executables: `ros2 run herd_baselines <name>` finds lib/herd_baselines/<name> (setup.cfg install_scripts).
CONSOLE_SCRIPTS = [
    "simple_rule = herd_baselines.nodes:main_simple",
    "complex_rule = herd_baselines.nodes:main_complex",
    "strombom = herd_baselines.nodes:main_strombom",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="herd developers",
    maintainer_email="herd-dev@example.com",
    description="Rule-based shepherds (simple rule, complex rule, Strombom driving/collecting) and their controller nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": CONSOLE_SCRIPTS,
        # Controllers by name (herd_sim.controllers): evaluate, bringup and the launch file list these.
        "herd.controllers": [
            "simple = herd_baselines.simple_rule:SimpleRule",
            "complex = herd_baselines.complex_rule:ComplexRule",
            "strombom = herd_baselines.strombom:Strombom",
            # The complex rule with track(obs, target) -> force: the tracker of steering-point actions.
            "complex-steering = herd_baselines.steering_tracker:ComplexSteering",
        ],
    },
)
