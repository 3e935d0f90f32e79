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
