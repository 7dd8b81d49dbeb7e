"""Synthetic characters from ICT FaceKit: identities, stylization warps, remeshing, resampling.

Used to build the shipped demo pair and the benchmark's scored cases. A case's target is an ICT
identity, warped smoothly (bigger eyes, smaller nose, shorter jaw ...), remeshed to a new
topology; its ground-truth ARKit shapes are the warp applied to the identity's expressions,
resampled on the new topology by barycentric coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import landmarks as lm
from .character import Character
from .geometry.registration import closest_points
from .io.character_io import split_named_shapes

#: ICT FaceKit's face + head-and-neck region: one connected surface (holes at eyes, mouth, neck).
ICT_FACE_HEAD_VERTICES = 11248
ICT_FACE_HEAD_POLYGONS = 11144



def load_ict(npz_path, identity: int | np.ndarray | None = None, seed: int | None = None,
             face_head_only: bool = True) -> Character:
    """ICT FaceKit as a Character with its 51 ARKit blendshapes and 68 landmarks.

    Args:
        npz_path: ``ict_facekit.npz``.
        identity: None (the generic neutral), an int seed for a random identity
            (coefficients ~ N(0, 1)), or (100,) coefficients.
        seed: alias of an int ``identity``.
        face_head_only: crop to the face + head-and-neck surface (11,248 vertices).
    """
    z = np.load(npz_path)
    N = z["neutral"].astype(np.float64)
    modes = None
    if seed is not None and identity is None:
        identity = seed
    if identity is not None:
        coef = (np.random.default_rng(int(identity)).standard_normal(len(z["identity_names"]))
                if np.isscalar(identity) else np.asarray(identity, np.float64))
        modes = z["identity_modes"]
        N = N + np.tensordot(coef, modes, axes=1)
    deltas = z["expression_deltas"].astype(np.float64)
    P = z["polygons"]
    if face_head_only:
        N = N[:ICT_FACE_HEAD_VERTICES]
        deltas = deltas[:, :ICT_FACE_HEAD_VERTICES]
        P = P[:ICT_FACE_HEAD_POLYGONS]
    named = {str(n): d for n, d in zip(z["expression_names"], deltas)}
    bs, _ = split_named_shapes(N, named, str(npz_path))
    name = "ict_generic" if identity is None else f"ict_identity{identity if np.isscalar(identity) else ''}"
    return Character(name=name, neutral=N.astype(np.float32), polygons=P.astype(np.int32),
                     blendshapes=bs, landmarks=z["landmarks_multipie68"].astype(np.int32),
                     units="cm", source=str(npz_path)).validate(check_mesh=False)


@dataclass
class Warp:
    """A smooth stylization warp: Gaussian-weighted local affine maps around landmark centres.

    p' = p + sum_k g_k(p) (A_k - I)(p - c_k) + g_k(p) t_k, g_k = exp(-|p - c_k|^2 / 2 s_k^2).
    """

    centres: np.ndarray   # (k, 3)
    matrices: np.ndarray  # (k, 3, 3)
    shifts: np.ndarray    # (k, 3)
    sigmas: np.ndarray    # (k,)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, np.float64)
        flat = p.reshape(-1, 3)
        out = flat.copy()
        for c, A, t, s in zip(self.centres, self.matrices, self.shifts, self.sigmas):
            d = flat - c
            g = np.exp(-(d ** 2).sum(1) / (2 * s * s))[:, None]
            out += g * (d @ (A - np.eye(3)).T + t)
        return out.reshape(p.shape).astype(np.float32)


#: stylization presets: factors for eyes, nose, jaw, mouth and head shape.
STYLE_PRESETS: dict[str, dict[str, float]] = {
    "big_eyes": {"eyes": 1.35, "nose": 0.85, "jaw": 0.95, "mouth": 1.0},
    "anime": {"eyes": 1.6, "nose": 0.6, "jaw": 0.8, "mouth": 0.85},
    "cartoon": {"eyes": 1.3, "nose": 1.3, "jaw": 1.1, "mouth": 1.25},
    "chibi": {"eyes": 1.5, "nose": 0.7, "jaw": 0.7, "mouth": 0.8},
    # the held-out cases' proportions (framework.benchmark.HELDOUT_CASES): none of the above has them
    "wide_mouth": {"eyes": 1.2, "nose": 0.9, "jaw": 1.05, "mouth": 1.4},
    "brute": {"eyes": 0.9, "nose": 1.2, "jaw": 1.3, "mouth": 1.1},
}


def stylization_warp(neutral: np.ndarray, landmarks: np.ndarray, preset: str = "big_eyes") -> Warp:
    """A :class:`Warp` for ``preset`` centred on this head's landmarks.

    Args:
        neutral: (V, 3) head facing +Z, Y up.
        landmarks: (68,) vertex ids.
        preset: a key of :data:`STYLE_PRESETS`.
    """
    if preset not in STYLE_PRESETS:
        raise KeyError(f"unknown stylization preset '{preset}'; known: {', '.join(STYLE_PRESETS)}")
    f = STYLE_PRESETS[preset]
    L = np.asarray(neutral, np.float64)[landmarks]
    eye_dist = float(np.linalg.norm(L[lm.EYE_LEFT].mean(0) - L[lm.EYE_RIGHT].mean(0)))
    cs, As, ts, ss = [], [], [], []
    for eye in (lm.EYE_LEFT, lm.EYE_RIGHT):
        cs.append(L[eye].mean(0))
        As.append(np.diag([f["eyes"], f["eyes"], 1.0 + 0.3 * (f["eyes"] - 1)]))
        ts.append(np.zeros(3))
        ss.append(0.28 * eye_dist)
    cs.append(L[lm.NOSE].mean(0) + np.array([0, 0, -0.1 * eye_dist]))
    As.append(np.diag([f["nose"], f["nose"], f["nose"]]))
    ts.append(np.zeros(3))
    ss.append(0.35 * eye_dist)
    cs.append(L[lm.MOUTH].mean(0))
    As.append(np.diag([f["mouth"], 1.0, 1.0]))
    ts.append(np.zeros(3))
    ss.append(0.45 * eye_dist)
    chin = L[lm.CHIN].mean(0)
    cs.append(chin)
    As.append(np.diag([f["jaw"], f["jaw"], 1.0]))
    up = L[lm.NOSE].mean(0) - chin
    ts.append((f["jaw"] - 1.0) * 0.5 * up)
    ss.append(0.6 * eye_dist)
    return Warp(np.array(cs), np.array(As), np.array(ts), np.array(ss))


@dataclass
class Resampling:
    """New vertices as barycentric combinations of an old mesh's vertices."""

    face: np.ndarray   # (n,) old triangle ids
    bary: np.ndarray   # (n, 3)

    def __call__(self, old_positions: np.ndarray, old_triangles: np.ndarray) -> np.ndarray:
        """(…, V_old, 3) -> (…, n, 3)."""
        tri = old_triangles[self.face]
        return np.einsum("...nkc,nk->...nc", np.asarray(old_positions)[..., tri, :], self.bary)


def remesh(ch: Character, edge_length: float, pose: str | None = "jawOpen", iterations: int = 10,
           name: str | None = None) -> tuple[Character, Resampling]:
    """Isotropic remesh (Botsch & Kobbelt, via gpytoolbox) with every shape resampled.

    The remesh is made on ``pose`` (default the jaw open, lips apart) so that no new vertex lands
    between the lips and gets glued to the wrong one; new vertices are located on that pose by
    closest point, and the same barycentric coordinates give every other shape.

    Args:
        ch: the character (its blendshapes and rig are resampled).
        edge_length: target edge length in the character's units.
        pose: blendshape to remesh on, or None for the neutral.

    Returns:
        The remeshed character (landmarks = nearest new vertices) and the resampling.
    """
    try:
        import gpytoolbox
    except ImportError:
        raise ImportError("remeshing needs gpytoolbox: pip install gpytoolbox") from None
    T = ch.triangles
    posed = ch.blendshapes.get(pose, ch.neutral) if pose else ch.neutral
    U, G = gpytoolbox.remesh_botsch(posed.astype(np.float64), T.astype(np.int32), i=iterations,
                                    h=float(edge_length), project=True)
    _, face, _, bary = closest_points(U, posed, T)
    rs = Resampling(face, bary)
    new = lambda X: rs(X, T).astype(np.float32)  # noqa: E731
    neutral = new(ch.neutral)
    lm = None
    if ch.landmarks is not None:
        from scipy.spatial import cKDTree

        ok = ch.landmarks >= 0
        lm = np.full(len(ch.landmarks), -1, np.int32)
        lm[ok] = cKDTree(neutral).query(ch.neutral[ch.landmarks[ok]])[1]
    out = Character(name=name or f"{ch.name}_remeshed", neutral=neutral,
                    polygons=np.asarray(G, np.int32),
                    blendshapes={n: new(s) for n, s in ch.blendshapes.items()},
                    rig={n: new(s) for n, s in ch.rig.items()},
                    animation=None if ch.animation is None else new(ch.animation),
                    landmarks=lm, units=ch.units, source=f"remesh of {ch.source or ch.name}")
    return out.validate(check_mesh=False), rs


def apply_warp(ch: Character, warp: Warp, name: str | None = None) -> Character:
    """The character with ``warp`` applied to its neutral and every shape (absolute positions)."""
    return ch.replace(name=name or f"{ch.name}_warped", neutral=warp(ch.neutral),
                      blendshapes={n: warp(s) for n, s in ch.blendshapes.items()},
                      rig={n: warp(s) for n, s in ch.rig.items()},
                      animation=None if ch.animation is None else warp(ch.animation))


def hidden_rig(ch: Character, seed: int = 0, amplitude: tuple[float, float] = (0.7, 1.3),
               return_key: bool = False):
    """Turn a character's ARKit blendshapes into an opaque rig: shuffled, renamed, rescaled.

    The target of a benchmark case must not see ARKit names; its rig controllers are the same
    motions under names like ``ctrl_07`` in a shuffled order, each at its own amplitude (style).

    Returns:
        A copy with ``rig`` set and ``blendshapes`` empty; with ``return_key`` also the key
        ``{controller: (arkitName, amplitude)}`` (what only the benchmark knows).
    """
    rng = np.random.default_rng(seed)
    names = list(ch.blendshapes)
    order = rng.permutation(len(names))
    amp = rng.uniform(*amplitude, len(names))
    rig, key = {}, {}
    for k, i in enumerate(order):
        n = names[i]
        rig[f"ctrl_{k:02d}"] = (ch.neutral + amp[i] * (ch.blendshapes[n] - ch.neutral)).astype(np.float32)
        key[f"ctrl_{k:02d}"] = (n, float(amp[i]))
    out = ch.replace(blendshapes={}, rig=rig)
    return (out, key) if return_key else out


def arkit_weights(rig_names: list[str], weights: np.ndarray, key: dict) -> tuple[list[str], np.ndarray]:
    """Rig controller weights (N, K) -> the ARKit weights they amount to (amplitudes applied).

    ``key`` maps a controller to ``(arkitName, amplitude)`` (:func:`hidden_rig`) or to
    ``{arkitName: weight}`` (a controller mixing several motions, :mod:`framework.rigs`).
    """
    mixes = {c: ({key[c][0]: key[c][1]} if isinstance(key[c], tuple) else key[c]) for c in rig_names}
    names = sorted({n for m in mixes.values() for n in m})
    W = np.zeros((len(weights), len(names)), np.float32)
    for k, c in enumerate(rig_names):
        for n, a in mixes[c].items():
            W[:, names.index(n)] += a * weights[:, k]
    return names, W


def make_stylized_target(ict_npz, identity_seed: int = 7, preset: str = "big_eyes",
                         edge_length: float = 0.8, rig_seed: int = 0) -> tuple[Character, dict[str, np.ndarray]]:
    """A stylized target made from an ICT identity, and its ground truth.

    Returns:
        (target with a hidden rig and landmarks, ground truth ARKit name -> (V, 3) absolute).
    """
    ident = load_ict(ict_npz, identity=identity_seed)
    warp = stylization_warp(ident.neutral, ident.landmarks, preset)
    styl = apply_warp(ident, warp, name=f"ict{identity_seed}_{preset}")
    remeshed, _ = remesh(styl, edge_length, name=f"ict{identity_seed}_{preset}")
    gt = dict(remeshed.blendshapes)
    target = hidden_rig(remeshed, seed=rig_seed)
    return target.validate(check_mesh=False), gt


__all__ = ["load_ict", "Warp", "STYLE_PRESETS", "stylization_warp", "remesh", "apply_warp",
           "hidden_rig", "make_stylized_target", "Resampling"]
