"""Every registered plugin passes the shipped contract checks (third parties' included)."""
import pytest

from framework.registry import available, create, load_plugins
from framework.testing import check_backend, check_converter, check_extractor, check_miner

load_plugins()


@pytest.fixture(scope="module")
def small_pair():
    from framework.testing import demo_pair

    return demo_pair(max_shapes=6)


@pytest.mark.parametrize("name", available("backend"))
def test_backend_contract(name, small_pair):
    check_backend(lambda: create("backend", name), *small_pair)


@pytest.mark.parametrize("name", available("converter"))
def test_converter_contract(name):
    check_converter(lambda: create("converter", name))


@pytest.mark.parametrize("name", available("extractor"))
def test_extractor_contract(name, small_pair):
    from framework.dataset import sample_rig

    s, _ = small_pair
    check_extractor(lambda: create("extractor", name), sample_rig(s, 60).frames, s)


@pytest.mark.parametrize("name", available("miner"))
def test_miner_contract(name, small_pair):
    from framework.dataset import sample_rig

    s, _ = small_pair
    check_miner(lambda: create("miner", name), s, sample_rig(s, 60).frames)
