import os

# The tests build losses without target updaters on purpose; TorchRL warns about that.
os.environ.setdefault("RL_WARNINGS", "False")

import pytest
import torch

# With 2 threads a busy neighbour slows torch by 3-4x on the shared CI machine.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield


@pytest.fixture
def one_ray_instance():
    """One local Ray instance (2 CPUs) for every benchmark command a test runs: each command
    joins it instead of starting and stopping its own (several seconds each)."""
    from benchmarks.common.runner import ray_session

    with ray_session(workers=2) as ray:
        yield ray
