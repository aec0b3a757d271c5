from glob import glob

from setuptools import find_packages, setup

PACKAGE = "herd_policy"

# Executables: `ros2 run herd_policy <name>` finds lib/herd_policy/<name> (setup.cfg install_scripts).
CONSOLE_SCRIPTS = [
    "train = herd_policy.train:main",
    "policy = herd_policy.policy_node:main",
    "diagnose = herd_policy.diagnose:main",
    "snapshots = herd_policy.snapshots:main",
    "realizability = herd_policy.realizability:main",
    "state_realizability = herd_policy.state_realizability:main",
    "state_dqn = herd_policy.state_dqn:main",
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
    entry_points={
        "console_scripts": CONSOLE_SCRIPTS,
        # Controllers by name (herd_sim.controllers); the DQN ones are hosted by the policy node.
        "herd.controllers": [
            "dqn = herd_policy.controller:DQNController",
            # The DQN with a rule taking over where its training never went (a split or left flock).
            "dqn-fallback = herd_policy.fallback:DQNWithFallback",
            # The rules restricted to the DQN's 8 noisy actions (the demonstrators of DQfD training).
            "snapped-simple = herd_policy.expert:snapped_simple",
            "snapped-complex = herd_policy.expert:snapped_complex",
            # The complex rule's steering target snapped to 64 flock-relative points, tracked (issue 22).
            "snapped-target-complex = herd_policy.expert:snapped_target_complex",
            "snapped-target-complex-group = herd_policy.expert:snapped_target_complex_group",
            "snapped-target-complex-milestone = herd_policy.expert:snapped_target_complex_milestone",
            # An MLP clone on the compact state (state_realizability's clone file), tracked (issue 22).
            "state-mlp = herd_policy.state_policy:StateMLPController",
            # Double DQN on the compact state with such a clone as a fixed prior (state_dqn's policy file).
            "state-dqn = herd_policy.state_policy:StateDQNController",
        ],
        "herd.controller_nodes": [
            "dqn = herd_policy.policy_node:PolicyNode",
            "dqn-fallback = herd_policy.policy_node:PolicyNode",
            "state-mlp = herd_policy.state_policy_node:StatePolicyNode",
            "state-dqn = herd_policy.state_policy_node:StatePolicyNode",
        ],
    },
)
