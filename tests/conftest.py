import pytest
import torch


@pytest.fixture(autouse=True)
def _single_torch_thread():
    # Two cores are shared by everything in CI: one torch thread keeps tests fast and stable.
    torch.set_num_threads(1)
