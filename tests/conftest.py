import pytest
import torch


@pytest.fixture(autouse=True, scope="session")
def one_thread():
    # Small-MLP work on shared cores is far slower with torch's default threading.
    torch.set_num_threads(1)
