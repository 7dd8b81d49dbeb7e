import dataclasses
from importlib.metadata import EntryPoint

import pytest

from framework import registry
from framework.interfaces import Backend
from framework.registry import RegistryError, create, get, load_plugins, register


@pytest.fixture
def clean_kind():
    saved = {k: dict(v) for k, v in registry._REGISTRY.items()}
    yield
    for k in registry._REGISTRY:
        registry._REGISTRY[k] = saved[k]


def test_register_generates_config_from_signature(clean_kind):
    @register("converter", "affine_test")
    class AffineConverter:
        def __init__(self, ridge: float = 0.1, iters: int = 3, name: str = "x", dims: list[int] = (1, 2)):
            self.ridge = ridge

    from hydra.core.config_store import ConfigStore

    node = ConfigStore.instance().repo["converter"]["affine_test.yaml"].node
    assert node["_name_"] == "affine_test" and node["ridge"] == 0.1 and node["iters"] == 3
    assert list(node["dims"]) == [1, 2]
    obj = create("converter", "affine_test", ridge=0.5, _name_="affine_test")
    assert obj.ridge == 0.5
    with pytest.raises(TypeError, match="does not take alpha; it takes: ridge, iters, name, dims"):
        create("converter", "affine_test", alpha=1)
    cfg = registry.config_dataclass("converter", "affine_test", AffineConverter)
    assert {f.name for f in dataclasses.fields(cfg)} == {"_name_", "ridge", "iters", "name", "dims"}


def test_duplicates_are_refused_with_the_first_place(clean_kind):
    @register("miner", "dup_test")
    class A:
        pass

    with pytest.raises(RegistryError, match=r"miner 'dup_test' is already registered at .*test_registry.py:\d+"):
        @register("miner", "dup_test")
        class B:
            pass


def test_unknown_names_list_the_known_ones():
    load_plugins()
    with pytest.raises(RegistryError, match=r"unknown backend 'wrp'; known: .*wrap.*; did you mean 'wrap'\?"):
        get("backend", "wrp")
    with pytest.raises(RegistryError, match="unknown plugin kind"):
        register("widget", "x")


def test_arguments_need_defaults(clean_kind):
    with pytest.raises(TypeError, match="needs a default"):
        @register("backend", "nodefault_test")
        class C(Backend):
            def __init__(self, k):
                self.k = k


def test_discovery_goes_through_the_entry_point_group(monkeypatch, clean_kind, tmp_path):
    mod = tmp_path / "fake_bf_plugin.py"
    mod.write_text("from framework.registry import register\nfrom framework.interfaces import Backend\n"
                   "@register('backend', 'fake_ep_test')\nclass FakeBackend(Backend):\n"
                   "    def __init__(self, k: int = 1):\n        self.k = k\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    eps = [EntryPoint(name="fake", value="fake_bf_plugin", group=registry.ENTRY_POINT_GROUP)]
    monkeypatch.setattr(registry, "entry_points", lambda group: eps if group == registry.ENTRY_POINT_GROUP else [])
    assert "fake" in load_plugins()
    assert get("backend", "fake_ep_test").__name__ == "FakeBackend"


def test_a_broken_plugin_names_its_entry_point(monkeypatch):
    eps = [EntryPoint(name="broken", value="no_such_module_xyz", group=registry.ENTRY_POINT_GROUP)]
    monkeypatch.setattr(registry, "entry_points", lambda group: eps)
    with pytest.raises(ImportError, match="entry point 'broken' .* failed to load"):
        load_plugins()


def test_builtins_load_like_a_third_party():
    from importlib.metadata import entry_points

    names = {ep.name: ep.value for ep in entry_points(group=registry.ENTRY_POINT_GROUP)}
    assert names.get("builtin") == "plugins"
    load_plugins()
    assert {"wrap", "deformation_transfer"} <= set(registry.available("backend"))
