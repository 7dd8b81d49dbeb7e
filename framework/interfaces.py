"""The four plugin interfaces: Extractor, Converter, PairMiner, Backend.

Numpy float32 at the boundaries. The public methods (``fit``, ``encode``, ``transfer`` ...)
validate their inputs once, here, then call the subclass's ``_fit``, ``_encode`` ... . Following
scikit-learn, ``__init__`` only stores its keyword arguments, ``fit`` returns ``self`` and learned
attributes end in ``_``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

import numpy as np

from . import arkit
from .character import Character
from .errors import InputError, NotFittedError, ShapeError, check_is_fitted


def _frames(obj, what: str, frames, n_vertices: int | None = None) -> np.ndarray:
    a = np.asarray(frames, dtype=np.float32)
    v = "V" if n_vertices is None else str(n_vertices)
    if a.ndim != 3 or a.shape[2] != 3 or (n_vertices is not None and a.shape[1] != n_vertices):
        raise ShapeError(f"{type(obj).__name__}.{what} expects frames (N, {v}, 3)"
                         f"{' (V fixed by fit)' if n_vertices is not None else ''}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{type(obj).__name__}.{what}: frames hold NaN or infinite values")
    return a


def _codes(obj, what: str, z, dim: int | None) -> np.ndarray:
    a = np.asarray(z, dtype=np.float32)
    d = "d" if dim is None else str(dim)
    if a.ndim != 2 or (dim is not None and a.shape[1] != dim):
        raise ShapeError(f"{type(obj).__name__}.{what} expects codes (N, {d}), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{type(obj).__name__}.{what}: codes hold NaN or infinite values")
    return a


#: attributes that are not a plugin's settings: they change where a result is kept, not the result
_NOT_SETTINGS = ("log", "features", "cache_dir", "cache_max_bytes")


def _settings(obj) -> list[tuple[str, str]]:
    """A plugin's ``__init__`` arguments as sorted (name, repr) pairs, for a cache key (learned
    attributes end in ``_``)."""
    return sorted((k, repr(v)) for k, v in vars(obj).items()
                  if not k.endswith("_") and not k.startswith("_") and k not in _NOT_SETTINGS)


def _cache_of(obj):
    """The :class:`framework.cache.Cache` a plugin keeps its results in, or None (``cache_dir`` "off")."""
    from .cache import Cache

    cache = Cache(obj.cache_dir)
    return cache if cache.enabled else None


def _character_key(ch: Character) -> tuple:
    """What a geometric result on ``ch`` can depend on, for a cache key: its mesh, landmarks,
    units and every motion it carries (rig, blendshapes, animation), not its textures or file."""
    lm = np.asarray(ch.landmarks) if ch.landmarks is not None else np.zeros(0, np.int32)
    anim = np.asarray(ch.animation) if ch.animation is not None else np.zeros((0, 0, 3), np.float32)
    rig, bs = sorted(ch.rig), sorted(ch.blendshapes)
    return (np.asarray(ch.neutral), np.asarray(ch.polygons), lm, ch.units, tuple(rig), tuple(bs),
            *(np.asarray(ch.rig[k]) for k in rig), *(np.asarray(ch.blendshapes[k]) for k in bs), anim)


class _Recording:
    """Records what a fit logs (and passes it on), so that a cached fit can replay it."""

    def __init__(self, obj):
        self.obj, self.logged = obj, []
        self.own = "log" in obj.__dict__
        self.log = obj.log

    def __enter__(self):
        def recording(k, value, step=None):
            self.logged.append((str(k), float(value), -1 if step is None else int(step)))
            self.log(k, value, step)

        self.obj.log = recording
        return self

    def __exit__(self, *exc):
        if self.own:
            self.obj.log = self.log
        else:
            del self.obj.log

    def arrays(self) -> dict[str, np.ndarray]:
        return {"_log_keys": np.array([k for k, _, _ in self.logged], str),
                "_log_values": np.array([v for _, v, _ in self.logged], np.float64),
                "_log_steps": np.array([s for _, _, s in self.logged], np.int64)}


def _replay(obj, got: dict[str, np.ndarray]) -> None:
    """Log again what the fit that stored ``got`` logged (its training curves)."""
    for k, v, step in zip(got["_log_keys"], got["_log_values"], got["_log_steps"]):
        obj.log(str(k), float(v), None if step < 0 else int(step))


class Features:
    """Per-vertex features of a character's frames, and back.

    Contract: ``fit(character, frames)`` returns self; ``forward(frames (N, V, 3)) -> (N, V, C)``
    float32 with ``C == channels``; ``inverse(features (N, V, C)) -> (N, V, 3)`` float32 with
    ``inverse(forward(x)) ~= x`` for the character's own frames.
    """

    channels: int = 3

    def fit(self, character: Character, frames=None) -> "Features":
        self._fit(character, None if frames is None else _frames(self, "fit", frames, character.n_vertices))
        self.n_vertices_ = character.n_vertices
        return self

    def forward(self, frames) -> np.ndarray:
        check_is_fitted(self, "n_vertices_")
        return np.asarray(self._forward(_frames(self, "forward", frames, self.n_vertices_)), np.float32)

    def inverse(self, features) -> np.ndarray:
        check_is_fitted(self, "n_vertices_")
        f = np.asarray(features, np.float32)
        if f.ndim != 3 or f.shape[1:] != (self.n_vertices_, self.channels):
            raise ShapeError(f"{type(self).__name__}.inverse expects features (N, {self.n_vertices_}, "
                             f"{self.channels}), got {f.shape}")
        return np.asarray(self._inverse(f), np.float32)

    def _fit(self, character: Character, frames: np.ndarray | None) -> None:
        raise NotImplementedError

    def _forward(self, frames: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _inverse(self, features: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class FeatureStore:
    """The features of a character's training frames, computed once, in chunks, for an extractor
    that reads them in batches (its ``_fit_store``).

    Held as deviations from the rest pose's feature (DR's rest is (0, I), offsets' 0), in float32,
    or in float16 where float32 would take ``half_above`` bytes or more (1 GiB): 4,800 frames of
    ICT's 11,248-vertex head are 1.9 GB of DR features in float32, 1.0 in float16, and a deviation
    keeps 11 significant bits of its own size there (the absolute features near 1 would keep 3
    decimals). ``mean`` (V, C) and the one global ``scale`` are those of
    :func:`plugins.extractors.pca.feature_scaling`, accumulated over the chunks in float64.

    Args:
        features: fitted :class:`Features`.
        frames: (N, V, 3) frames.
        rest: (V, 3) the rest pose (the character's neutral).
        half_above: bytes from which the store is float16.
        chunk: frames per forward call.
    """

    def __init__(self, features: "Features", frames: np.ndarray, rest: np.ndarray,
                 half_above: int = 2**30, chunk: int = 64):
        N, V, C = len(frames), len(rest), features.channels
        self.rest = features.forward(np.asarray(rest, np.float32)[None])[0]          # (V, C)
        self.dtype = self.storage_dtype(N * V * C, half_above)
        self.data = np.empty((N, V, C), self.dtype)
        s1, s2 = np.zeros((V, C)), 0.0
        for s in range(0, N, chunk):
            d = features.forward(frames[s:s + chunk]) - self.rest[None]
            self.data[s:s + len(d)] = d
            d = self.data[s:s + len(d)].astype(np.float64)                          # what is held
            s1 += d.sum(0)
            s2 += float(np.einsum("nvc,nvc->", d, d))
        m = s1 / max(N, 1)
        self.mean_deviation = m.astype(np.float32)
        self.mean = (self.rest + m).astype(np.float32)
        var = s2 / max(N * V * C, 1) - float((m ** 2).mean())
        self.scale = float(np.sqrt(max(var, 0.0))) or 1.0

    @staticmethod
    def storage_dtype(n_values: int, half_above: int = 2**30) -> np.dtype:
        """float16 where ``n_values`` float32 numbers would take ``half_above`` bytes or more."""
        return np.dtype(np.float16 if 4 * n_values >= half_above else np.float32)

    def __len__(self) -> int:
        return len(self.data)

    @property
    def nbytes(self) -> int:
        return int(self.data.nbytes)

    def normalized(self, index) -> np.ndarray:
        """Frames ``index`` (a slice or ids) as (features - mean) / scale, float32."""
        return (self.data[index].astype(np.float32) - self.mean_deviation) / np.float32(self.scale)


class Extractor:
    """A latent space of one character's expressions.

    Contract (checked by :mod:`framework.testing` for every registered extractor):
    - ``fit(frames (N, V, 3), character)`` learns from the character's frames and returns self;
    - ``encode(frames (N, V, 3)) -> (N, d)`` float32, with ``d == latent_dim_`` after fit;
    - ``decode(codes (N, d)) -> (N, V, 3)`` float32 absolute positions;
    - before fit both raise :class:`NotFittedError`; a frame with another V raises ShapeError;
    - the same ``seed`` gives the same result.

    Subclasses work in feature space: ``_fit(F (N, V, C), character)``, ``_encode(F) -> (N, d)``,
    ``_decode(codes) -> F``; the base class turns frames into features and back with
    ``self.features`` (a :class:`Features`, set by the backend that composes the extractor;
    Deformation Representation when unset). After fit, ``codes_`` holds the training frames'
    codes and ``log`` (a ``callable(key, value, step)``) receives training curves.

    An extractor that trains in batches may implement ``_fit_store(store, character) -> codes``
    instead of ``_fit``: it gets a :class:`FeatureStore` (half the memory for big inputs, no
    normalised copy) and returns the training frames' codes. ``memory_estimate`` says how many
    bytes fitting takes beyond the frames themselves, so that a backend can refuse at once.
    """

    features: "Features | None" = None
    log: Callable[..., None] = staticmethod(lambda key, value, step=None: None)
    #: a FeatureStore of at least this many bytes in float32 is held in float16
    half_precision_bytes: int = 2**30
    #: where fitted states are kept (:meth:`fit`): an extractor that implements ``_state`` and
    #: ``_restore`` takes ``cache_dir`` in its ``__init__`` (None: the default cache; "off": none)
    cache_dir: "str | None" = "off"
    #: the most bytes the cache keeps of fitted extractors; the least recently used go first
    cache_max_bytes: int = 4 * 2**30

    def memory_estimate(self, n_frames: int, n_vertices: int, channels: int) -> int:
        """Bytes that fit() takes beyond the frames: by default the features and two working copies."""
        return 3 * 4 * n_frames * n_vertices * channels

    def fit(self, frames, character: Character) -> "Extractor":
        """Learn the latent space of ``character``'s ``frames``.

        An extractor that can be cached (``_state`` / ``_restore``, and ``cache_dir`` not "off")
        first looks for a fit of the same frames, character, settings and code in the cache
        (:func:`framework.cache.content_key` of all of them): found, it takes that fit's weights,
        codes and training curves (replayed to ``log``) instead of training, and ``from_cache_`` is
        True; the outputs are those of the fit that stored it, bit for bit. The features are fitted
        anew either way (deterministic, and cheap beside training)."""
        frames = _frames(self, "fit", frames, character.n_vertices)
        feats = self.features
        if feats is None:
            from .registry import create, load_plugins

            load_plugins()
            feats = create("features", "dr")
        cache, key = self._fit_cache(feats, frames, character)
        self.features_ = feats.fit(character, frames)
        self.from_cache_ = False
        got = cache.get(key) if cache is not None else None
        if got is not None:
            self._restore({k: v for k, v in got.items() if not k.startswith("_")}, character)
            self.n_vertices_ = character.n_vertices
            self.codes_ = got["_codes"]
            _replay(self, got)
            self.from_cache_ = True
            return self
        with _Recording(self) as rec:
            if hasattr(self, "_fit_store"):
                store = FeatureStore(self.features_, frames, character.neutral, self.half_precision_bytes)
                codes = self._fit_store(store, character)
                del store
            else:
                F = self.features_.forward(frames)
                self._fit(F, character)
                codes = self._encode(F)
        self.n_vertices_ = character.n_vertices
        self.codes_ = np.asarray(codes, np.float32)
        if cache is not None:
            cache.put(key, compress=False, max_bytes=self.cache_max_bytes, _codes=self.codes_, **self._state(),
                      **rec.arrays())
        return self

    def _fit_cache(self, feats: "Features", frames: np.ndarray, character: Character):
        """(cache, key) for this fit, or (None, None) where this extractor is not cached."""
        cache = _cache_of(self)
        if cache is None or type(self)._state is Extractor._state:
            return None, None
        from .cache import content_key

        key = content_key("extractor-fit", type(self).__module__, type(self).__qualname__, _settings(self),
                          type(feats).__module__, type(feats).__qualname__, _settings(feats),
                          self.half_precision_bytes, _code_version(type(self), type(feats)),
                          np.asarray(character.neutral, np.float32), np.asarray(character.triangles),
                          frames)
        return cache, f"extractor-{key}"

    def _state(self) -> dict[str, np.ndarray]:
        """The fitted state as arrays (beyond ``codes_`` and ``features_``), for the cache."""
        raise NotImplementedError

    def _restore(self, state: dict[str, np.ndarray], character: Character) -> None:
        """Take a fitted state that ``_state`` gave (``features_`` is fitted already)."""
        raise NotImplementedError

    def encode(self, frames) -> np.ndarray:
        check_is_fitted(self, "n_vertices_")
        F = self.features_.forward(_frames(self, "encode", frames, self.n_vertices_))
        return np.asarray(self._encode(F), dtype=np.float32)

    def decode(self, codes) -> np.ndarray:
        check_is_fitted(self, "n_vertices_")
        F = self._decode(_codes(self, "decode", codes, self.latent_dim_))
        return self.features_.inverse(F)

    def _fit(self, features: np.ndarray, character: Character) -> None:
        raise NotImplementedError

    def _encode(self, features: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _decode(self, codes: np.ndarray) -> np.ndarray:
        raise NotImplementedError


@lru_cache(maxsize=None)
def _code_version(*classes, whole: bool = False) -> str:
    """A digest of the code a fit depends on: the modules of ``classes`` (the extractor's, the
    features'), this one, the geometry (DR, operators) and the frame choices of training, and
    the numerical libraries' versions: a changed line there is another key, not a stale fit.
    ``whole``: every module of ``framework`` and ``plugins`` too (a miner's pairs run a whole
    geometric backend: registration, landmarks, solves)."""
    import hashlib
    import inspect
    from pathlib import Path

    here = Path(__file__).resolve().parent
    files = {Path(inspect.getsourcefile(c)).resolve() for c in classes}
    files |= {here / "interfaces.py", here / "dataset.py", *sorted((here / "geometry").glob("*.py"))}
    if whole:
        import plugins

        for package in (here, Path(plugins.__file__).resolve().parent):
            files |= {f.resolve() for f in package.rglob("*.py")}
    h = hashlib.blake2b(digest_size=16)
    for f in sorted(files):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    import scipy

    h.update(f"numpy {np.__version__} scipy {scipy.__version__}".encode())
    from importlib import metadata

    try:  # the installed version, without importing torch (seconds) in a run that needs none
        h.update(f"torch {metadata.version('torch')}".encode())
    except metadata.PackageNotFoundError:
        pass
    return h.hexdigest()


class Converter:
    """A map between two latent spaces, learned from paired codes.

    Contract: ``fit(z_source (M, d), z_target (M, d2))`` returns self; ``predict((K, d)) ->
    (K, d2)`` float32; NotFittedError before fit; ShapeError on a wrong d.
    """

    log: Callable[..., None] = staticmethod(lambda key, value, step=None: None)
    #: where fitted states are kept (:meth:`fit`): a converter that implements ``_state`` and
    #: ``_restore`` takes ``cache_dir`` in its ``__init__`` (None: the default cache; "off": none)
    cache_dir: "str | None" = "off"
    #: the most bytes the cache keeps of fitted converters; the least recently used go first
    cache_max_bytes: int = 2**30

    def fit(self, z_source, z_target) -> "Converter":
        """Learn the map from the paired codes. A converter that can be cached first looks for a
        fit of the same codes, settings and code in the cache: found, it takes that fit's state
        and training curves (replayed to ``log``), ``from_cache_`` is True, and it predicts as the
        fit that stored it, bit for bit."""
        zs = _codes(self, "fit", z_source, None)
        zt = _codes(self, "fit", z_target, None)
        if len(zs) != len(zt) or len(zs) == 0:
            raise ShapeError(f"{type(self).__name__}.fit needs as many target codes as source codes "
                             f"(at least one), got {len(zs)} and {len(zt)}")
        cache = _cache_of(self) if type(self)._state is not Converter._state else None
        key = None
        if cache is not None:
            from .cache import content_key

            key = "converter-" + content_key("converter-fit", type(self).__module__, type(self).__qualname__,
                                             _settings(self), _code_version(type(self)), zs, zt)
        got = cache.get(key) if cache is not None else None
        self.from_cache_ = got is not None
        if got is not None:
            self._restore({k: v for k, v in got.items() if not k.startswith("_")})
            _replay(self, got)
        else:
            with _Recording(self) as rec:
                self._fit(zs, zt)
            if cache is not None:
                cache.put(key, compress=False, max_bytes=self.cache_max_bytes, **self._state(), **rec.arrays())
        self.dims_ = (zs.shape[1], zt.shape[1])
        return self

    def _state(self) -> dict[str, np.ndarray]:
        """The fitted state as arrays, for the cache."""
        raise NotImplementedError

    def _restore(self, state: dict[str, np.ndarray]) -> None:
        """Take a fitted state that ``_state`` gave."""
        raise NotImplementedError

    def predict(self, z_source) -> np.ndarray:
        check_is_fitted(self, "dims_")
        out = self._predict(_codes(self, "predict", z_source, self.dims_[0]))
        return np.asarray(out, dtype=np.float32)

    def _fit(self, zs: np.ndarray, zt: np.ndarray) -> None:
        raise NotImplementedError

    def _predict(self, zs: np.ndarray) -> np.ndarray:
        raise NotImplementedError


@dataclass
class FrameSet:
    """One character's side of pair mining.

    Attributes:
        character: the character (mesh, landmarks).
        frames: (N, V, 3) float32 absolute positions.
    """

    character: Character
    frames: np.ndarray


@dataclass
class Pairs:
    """Matched frames: ``source[i]`` shows the same expression as ``target[j]``.

    Attributes:
        source: (M,) int source frame ids.
        target: (M,) int target frame ids: into ``target_frames`` where the miner made the
            target's side of the pairs, else into the target's frames.
        distance: (M,) float32, the miner's distance of each kept pair.
        report: what the miner did (counts, thresholds, histograms), for logs.
        target_frames: (K, V_t, 3) target poses the miner made (e.g. each source frame's
            geometric transfer), or None when it picked frames of the target's own.
    """

    source: np.ndarray
    target: np.ndarray
    distance: np.ndarray
    report: dict[str, Any] = field(default_factory=dict)
    target_frames: np.ndarray | None = None

    def __len__(self) -> int:
        return int(len(self.source))


class PairMiner:
    """Finds pairs of matching expressions between two characters' frames.

    Contract: ``mine(source FrameSet, target FrameSet) -> Pairs`` with ids in range, and
    ``len(pairs) > 0`` or a clear error saying why nothing matched.
    """

    #: a miner whose pairs depend on nothing but its settings and the two characters' meshes,
    #: landmarks, motions and frames (not their textures) sets this and takes ``cache_dir`` in its
    #: ``__init__``: :meth:`mine` then keeps its pairs in the cache (None: the default cache; "off": none)
    cache_pairs: bool = False
    cache_dir: "str | None" = "off"
    #: the most bytes the cache keeps of mined pairs; the least recently used go first
    cache_max_bytes: int = 2 * 2**30

    def mine(self, source: FrameSet, target: FrameSet) -> Pairs:
        """The pairs of ``source``'s and ``target``'s frames. A miner that caches its pairs
        (``cache_pairs``) first looks for those of the same frames, characters, settings and
        code (every module of blendforge) in the cache: found, they are the stored pairs, bit for
        bit, and ``from_cache_`` is True."""
        for side, fs in (("source", source), ("target", target)):
            _frames(self, f"mine ({side})", fs.frames, fs.character.n_vertices)
        cache = _cache_of(self) if self.cache_pairs else None
        key = None
        if cache is not None:
            from .cache import content_key

            key = "miner-" + content_key(
                "miner-pairs", type(self).__module__, type(self).__qualname__, _settings(self),
                _code_version(type(self), whole=True), *_character_key(source.character),
                np.asarray(source.frames, np.float32), *_character_key(target.character),
                np.asarray(target.frames, np.float32))
        got = cache.get(key) if cache is not None else None
        self.from_cache_ = got is not None
        if got is not None:
            from .cache import from_json_array

            pairs = Pairs(got["source"], got["target"], got["distance"], from_json_array(got["report"]),
                          got["target_frames"] if "target_frames" in got else None)
        else:
            pairs = self._mine(source, target)
            if cache is not None:
                from .cache import json_array

                made = {} if pairs.target_frames is None else {"target_frames": pairs.target_frames}
                cache.put(key, compress=False, max_bytes=self.cache_max_bytes, source=np.asarray(pairs.source),
                          target=np.asarray(pairs.target), distance=np.asarray(pairs.distance),
                          report=json_array(pairs.report), **made)
        made = pairs.target_frames
        if made is not None:
            _frames(self, "mine (made target frames)", made, target.character.n_vertices)
        for ids, n, side in ((pairs.source, len(source.frames), "source"),
                             (pairs.target, len(target.frames) if made is None else len(made), "target")):
            if len(ids) and (np.min(ids) < 0 or np.max(ids) >= n):
                raise AssertionError(f"{type(self).__name__} returned a {side} frame id out of range")
        return pairs

    def _mine(self, source: FrameSet, target: FrameSet) -> Pairs:
        raise NotImplementedError


class Backend:
    """Maps (source, target) to the target's ARKit blendshapes.

    Contract (checked by :mod:`framework.testing` for every registered backend, third parties'
    included):
    - ``transfer(source, target) -> {arkitName: (V_t, 3) float32}`` absolute positions in the
      target's vertex order, one per ARKit blendshape of the source;
    - the source must have ARKit blendshapes (InputError otherwise);
    - results are finite; the same seed gives the same result;
    - ``report_`` (a dict) says what the backend did, for the logs.

    ``log`` is set by the pipeline to a ``callable(key, value, step=None)`` that records metrics
    (loss curves ...); it is a no-op by default.
    """

    log: Callable[..., None] = staticmethod(lambda key, value, step=None: None)
    #: plugin kinds this backend is built from, with their default names (e.g. the latent
    #: backend's {"extractor": "vae", ...}); the pipeline creates them from the config groups
    #: of the same names and hands them to ``use_components``.
    components: dict[str, str] = {}

    def use_components(self, parts: dict[str, Any]) -> None:
        """Receive the configured component plugins (kind -> instance)."""
        for kind, obj in parts.items():
            setattr(self, kind, obj)

    def transfer(self, source: Character, target: Character) -> dict[str, np.ndarray]:
        if not source.blendshapes:
            raise InputError(source.source or source.name,
                             "the source has no ARKit blendshapes to transfer; give it "
                             "blendshapes/<arkitName>.obj files (or ARKit-named morph targets)")
        if source.landmarks is None and getattr(self, "needs_landmarks", False):
            raise InputError(source.source or source.name, "needs landmarks.json (68-point multipie scheme)")
        self.report_ = {}
        out = self._transfer(source, target)
        result = {}
        for name in arkit.sort_arkit(out):
            shape = np.asarray(out[name], dtype=np.float32)
            if shape.shape != (target.n_vertices, 3):
                raise ShapeError(f"{type(self).__name__} returned '{name}' with shape {shape.shape}, "
                                 f"the target has ({target.n_vertices}, 3)")
            if not np.isfinite(shape).all():
                raise FloatingPointError(f"{type(self).__name__} returned NaN/inf in '{name}'")
            result[name] = shape
        return result

    def _transfer(self, source: Character, target: Character) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def transfer_expressions(self, source: Character, target: Character,
                             expressions: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Transfer arbitrary source poses (the seed's expression transfer, section 6.3).

        Args:
            source: the source, with its ARKit blendshapes (backends that learn use them).
            target: the target.
            expressions: name -> (V_s, 3) absolute source positions (a frame, a weight mix, an OBJ).

        Returns:
            name -> (V_t, 3) float32 target positions.
        """
        for n, x in expressions.items():
            if np.asarray(x).shape != (source.n_vertices, 3):
                raise ShapeError(f"expression '{n}' has shape {np.asarray(x).shape}, the source "
                                 f"has ({source.n_vertices}, 3)")
        self.report_ = {}
        out = self._transfer_expressions(source, target, {n: np.asarray(x, np.float32)
                                                          for n, x in expressions.items()})
        return {n: np.asarray(out[n], np.float32) for n in expressions}

    def _transfer_expressions(self, source, target, expressions):
        # backends that map each source shape on its own (the geometric ones) map any pose alike
        return self._transfer(source.replace(blendshapes=dict(expressions)), target)


__all__ = ["Features", "FeatureStore", "Extractor", "Converter", "PairMiner", "Backend", "FrameSet", "Pairs",
           "NotFittedError", "ShapeError"]
