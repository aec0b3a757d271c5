from glob import glob

from setuptools import find_packages, setup

PACKAGE = "herd_policy"

# Executables: `ros2 run herd_policy <name>` finds lib/herd_policy/<name> (setup.cfg install_scripts).
CONSOLE_SCRIPTS = [
    "train = herd_policy.train:main",
    "policy = herd_policy.policy_node:main",
    "diagnose = herd_policy.diagnose:main",
    "dagger = herd_policy.dagger:main",
    "snapshots = herd_policy.snapshots:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/models", glob("models/*.pt") + glob("models/*.md")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="herd developers",
    maintainer_email="herd-dev@example.com",
    description="Local-view renderer, reward, double DQN with prioritized replay, trainer, evaluation, shipped models and the policy node.",
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
