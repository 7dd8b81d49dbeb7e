"""Plugin registry: ``@register(kind, name)``, ``create(kind, name, **cfg)``, ``load_plugins()``.

The registry name is the config option is the CLI token: ``@register("backend", "wrap")`` makes
``python run.py backend=wrap`` work, with a config generated from the class's ``__init__``
signature and stored in Hydra's ConfigStore under group ``backend``, option ``wrap``.

Plugins are discovered through one entry-point group, ``blendforge.plugins``; blendforge's own
``plugins/`` package is loaded through the same group as a third party's.
"""
from __future__ import annotations

import dataclasses
import difflib
import inspect
import types
import typing
from importlib.metadata import entry_points

ENTRY_POINT_GROUP = "blendforge.plugins"
KINDS = ("backend", "extractor", "converter", "miner", "features")

_REGISTRY: dict[str, dict[str, type]] = {k: {} for k in KINDS}
_PLACES: dict[tuple[str, str], str] = {}
_LOADED: set[str] = set()


class RegistryError(KeyError):
    """Unknown kind or name, or a duplicate registration."""

    def __str__(self) -> str:  # KeyError quotes its message; we want it plain
        return str(self.args[0])


def _place(obj) -> str:
    try:
        return f"{inspect.getsourcefile(obj)}:{inspect.getsourcelines(obj)[1]}"
    except (OSError, TypeError):
        return getattr(obj, "__module__", "?")


_SIMPLE = (int, float, str, bool)


def _field_type(annotation):
    """An OmegaConf-friendly type for an annotation (unsupported ones become Any)."""
    if isinstance(annotation, str):
        try:
            annotation = eval(annotation, dict(vars(typing)), {})  # "int | None" from __future__
        except Exception:
            return typing.Any
    if annotation in _SIMPLE:
        return annotation
    origin = typing.get_origin(annotation)
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if origin in (typing.Union, types.UnionType) and len(args) == 1 \
            and args[0] in _SIMPLE:
        return typing.Optional[args[0]]
    if origin in (list, tuple) and args and all(a in _SIMPLE for a in args[:1]):
        return list[args[0]]
    return typing.Any


def config_dataclass(kind: str, name: str, cls: type) -> type:
    """A dataclass mirroring ``cls.__init__``'s keyword arguments and defaults, plus ``_name_``."""
    fields = [("_name_", str, dataclasses.field(default=name))]
    sig = inspect.signature(cls.__init__)
    for pname, p in list(sig.parameters.items())[1:]:
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if p.default is inspect.Parameter.empty:
            raise TypeError(f"{cls.__name__}.__init__ argument '{pname}' needs a default: plugin "
                            f"configs are generated from the signature")
        ftype = _field_type(p.annotation)
        default = p.default
        if isinstance(default, (list, tuple, dict)):
            default = dataclasses.field(default_factory=lambda d=default: type(d)(d) if not isinstance(d, tuple) else list(d))
        else:
            default = dataclasses.field(default=default)
        fields.append((pname, ftype, default))
    return dataclasses.make_dataclass(f"{cls.__name__}Config", fields)


def register(kind: str, name: str):
    """Class decorator: register a plugin of ``kind`` under ``name``.

    Refuses a second registration of the same (kind, name), naming where the first one is.
    Stores the generated config in Hydra's ConfigStore (group ``kind``, option ``name``).
    """
    if kind not in KINDS:
        raise RegistryError(f"unknown plugin kind '{kind}'; known: {', '.join(KINDS)}")

    def deco(cls):
        key = (kind, name)
        if name in _REGISTRY[kind]:
            if _REGISTRY[kind][name] is cls:
                return cls
            raise RegistryError(f"{kind} '{name}' is already registered at {_PLACES[key]}; "
                                f"{cls.__module__}.{cls.__name__} cannot take the same name")
        node = config_dataclass(kind, name, cls)
        _REGISTRY[kind][name] = cls
        _PLACES[key] = _place(cls)
        cls.registry_kind, cls.registry_name = kind, name
        try:
            from hydra.core.config_store import ConfigStore

            ConfigStore.instance().store(group=kind, name=name, node=node)
        except ImportError:  # hydra is a dependency; the registry itself does not need it
            pass
        return cls

    return deco


def load_plugins() -> list[str]:
    """Import every module named by an entry point in the ``blendforge.plugins`` group.

    Idempotent. Returns the entry points' names that loaded. A plugin that fails to import is
    reported with its entry point and the original error.
    """
    loaded = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _LOADED:
            continue
        try:
            ep.load()
        except Exception as e:
            raise ImportError(f"blendforge plugin entry point '{ep.name}' ({ep.value}) failed to "
                              f"load: {type(e).__name__}: {e}") from e
        _LOADED.add(ep.name)
        loaded.append(ep.name)
    return loaded


def available(kind: str) -> list[str]:
    """Registered names of ``kind``, sorted."""
    if kind not in KINDS:
        raise RegistryError(f"unknown plugin kind '{kind}'; known: {', '.join(KINDS)}")
    return sorted(_REGISTRY[kind])


def get(kind: str, name: str) -> type:
    """The class registered as ``name``; unknown names list the known ones."""
    known = available(kind)
    if name not in _REGISTRY[kind]:
        close = difflib.get_close_matches(name, known, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise RegistryError(f"unknown {kind} '{name}'; known: {', '.join(known) or '(none)'}{hint}")
    return _REGISTRY[kind][name]


def check_name(setting: str, kind: str, name: str) -> str:
    """``name`` when a plugin of ``kind`` is registered so (after loading the plugins), else a
    ValueError naming ``setting``: a constructor that makes that plugin later says it when it is made,
    not minutes into the run."""
    load_plugins()
    try:
        get(kind, name)
    except RegistryError as e:
        raise ValueError(f"{setting}: {e}") from None
    return name


def create(kind: str, name: str, **cfg):
    """Instantiate the plugin ``name`` of ``kind`` with keyword arguments ``cfg``.

    ``_name_`` in ``cfg`` (as it comes from a Hydra config) is ignored; unknown keywords are an
    error that lists the accepted ones.
    """
    cls = get(kind, name)
    cfg = {k: v for k, v in cfg.items() if k != "_name_"}
    params = list(inspect.signature(cls.__init__).parameters)[1:]
    unknown = sorted(set(cfg) - set(params))
    if unknown:
        raise TypeError(f"{kind} '{name}' does not take {', '.join(unknown)}; it takes: "
                        f"{', '.join(params) or '(nothing)'}")
    return cls(**cfg)


def default_config(kind: str, name: str) -> dict:
    """The generated config of a plugin as a plain dict (``_name_`` included)."""
    return dataclasses.asdict(config_dataclass(kind, name, get(kind, name))())


def create_from_config(kind: str, node) -> object:
    """Instantiate from a config node (dict or DictConfig) with a ``_name_`` key."""
    try:
        from omegaconf import OmegaConf

        if not isinstance(node, dict):
            node = OmegaConf.to_container(node, resolve=True)
    except ImportError:
        pass
    node = dict(node)
    name = node.pop("_name_", None)
    if name is None:
        raise RegistryError(f"the {kind} config has no '_name_'; choose one of: "
                            f"{', '.join(available(kind))}")
    return create(kind, name, **node)
