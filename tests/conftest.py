import pytest
import torch


@pytest.fixture(autouse=True)
def _single_torch_thread():
    # Two cores are shared by everything in CI: one torch thread keeps tests fast and stable.
    torch.set_num_threads(1)


def pytest_collection_modifyitems(items):
    # The wheel's test (minutes of installs) first: with pytest -n 2 it runs beside the others, not after them.
    items.sort(key=lambda item: item.get_closest_marker("wheel") is None)
