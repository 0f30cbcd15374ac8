"""Fixtures shared by the test modules."""
import pytest
import torch


@pytest.fixture(scope="session")
def model():
    """The default Anny model (13,718 vertices), loaded once for the whole test run."""
    torch.set_num_threads(1)
    from data_tools.bodies import anny_model

    return anny_model()
