"""Fixtures shared by every package's tests and the workspace tests (pytest.ini's testpaths)."""

import pytest


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory):
    """A model file of an untrained Q-network (seeded): exercises the DQN path, not its skill."""
    import torch

    from herd_policy.env import EnvConfig
    from herd_policy.model import save_model
    from herd_policy.network import QNetwork

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "tiny.pt"
    save_model(path, QNetwork(), EnvConfig(), train={"note": "untrained, for tests"}, config_hash="test", decisions=0)
    return path
