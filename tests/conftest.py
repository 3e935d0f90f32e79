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


def pytest_collection_modifyitems(config, items):
    """The tests marked slow first (otherwise in collection order): with pytest-xdist's work
    stealing, the long ones then start at once on the workers and the short ones fill in
    around them, instead of a long test starting last and running alone."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
