"""Every registered plugin passes the shipped contract checks (third parties' included)."""
import numpy as np
import pytest

from framework.registry import available, create, load_plugins
from framework.testing import check_backend, check_converter, check_extractor, check_miner

load_plugins()


@pytest.fixture(scope="module")
def small_pair():
    from framework.testing import demo_pair

    return demo_pair(max_shapes=6)


#: built-in backends that train get a CPU-seconds budget here; everything else runs with its defaults
SMALL = {"latent": {"n_frames": 120}, "rig_dictionary": {"n_frames": 200, "iterations": 2},
         "blend": {"latent": {"n_frames": 120}}}
SMALL_PARTS = {"extractor": ("pca", {"latent_dim": 8}), "converter": ("rbf", {}),
               "miner": ("landmark", {"n_pairs": 60}), "features": ("offsets", {})}


def _backend(name):
    b = create("backend", name, **SMALL.get(name, {}))
    if b.components:
        b.use_components({k: create(k, *SMALL_PARTS[k][:1], **SMALL_PARTS[k][1]) for k in b.components})
    return b


@pytest.mark.parametrize("name", available("backend"))
def test_backend_contract(name, small_pair):
    check_backend(lambda: _backend(name), *small_pair)


CONVERTER_SMALL = {"mlp": {"epochs": 150, "lr": 3e-3, "lr_step": 50}}


@pytest.mark.parametrize("name", available("converter"))
def test_converter_contract(name):
    check_converter(lambda: create("converter", name, **CONVERTER_SMALL.get(name, {})))


EXTRACTOR_SMALL = {"vae": {"epochs": 2, "conv_channels": [8, 4, 1], "hidden": 32, "latent_dim": 6}}


@pytest.mark.parametrize("name", available("extractor"))
def test_extractor_contract(name, small_pair):
    from framework.dataset import sample_rig

    s, _ = small_pair
    check_extractor(lambda: create("extractor", name, **EXTRACTOR_SMALL.get(name, {})),
                    sample_rig(s, 60).frames, s)


@pytest.mark.parametrize("name", available("features"))
def test_features_roundtrip(name, small_pair):
    from framework.dataset import sample_rig

    s, _ = small_pair
    X = sample_rig(s, 8).frames
    f = create("features", name).fit(s, X)
    F = f.forward(X)
    assert F.shape == (8, s.n_vertices, f.channels) and F.dtype == np.float32
    err = np.linalg.norm(f.inverse(F) - X, axis=2).max() / s.diagonal
    assert err < 1e-3, f"{name} round trip {err:.1e} of the diagonal"


@pytest.mark.parametrize("name", available("miner"))
def test_miner_contract(name, small_pair):
    from framework.dataset import sample_rig

    s, _ = small_pair
    check_miner(lambda: create("miner", name), s, sample_rig(s, 60).frames)
