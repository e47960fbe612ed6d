"""Fixtures of the network tests (helpers live in synthetic.py)."""

import pytest
import torch

from tests.lightning_modules.synthetic import make_shapes


@pytest.fixture(scope="session")
def shapes8() -> list[dict]:
    return make_shapes(8, n_uniform=512, n_near=256, n_surface=256, seed=0)


@pytest.fixture(scope="session")
def shapes4() -> list[dict]:
    return make_shapes(4, n_uniform=512, n_near=256, n_surface=128, seed=1)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny networks run faster on one thread, and far faster on a shared, busy 2-core machine where
    OpenMP threads wait on each other; restore the process setting afterwards. Module scope, so module-scoped
    fixtures (trained networks) run under it too."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
