"""Arbitrary source expressions for transfer: OBJ poses, ARKit weight mixes, the six emotions.

``python run.py expressions=SPEC`` transfers them with the chosen backend and writes
``expressions/<name>.obj`` and ``expressions.png`` into the run folder. SPEC is one of:
- ``emotions``: the six basic emotions mixed from the source's own ARKit shapes;
- a folder of ``<name>.obj`` (the source in some expressions, same vertex order) or one ``.obj``;
- a ``.json`` of weight mixes: ``{"smirk": {"mouthSmileLeft": 0.8, "eyeSquintLeft": 0.3}, ...}``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import arkit
from .character import Character
from .dataset import EMOTIONS
from .errors import InputError
from .io import read_obj


def mix(source: Character, weights: dict[str, float], where: str = "") -> np.ndarray:
    """The source's neutral plus its ARKit shapes mixed by ``weights`` (aliases allowed)."""
    out = source.neutral.astype(np.float64).copy()
    for raw, w in weights.items():
        n = arkit.normalize_name(raw)
        if n is None or n not in source.blendshapes:
            raise InputError(where or source.name, f"'{raw}' is not one of the source's ARKit shapes")
        out += float(w) * (source.blendshapes[n] - source.neutral)
    return out.astype(np.float32)


def load_expressions(spec: str, source: Character) -> dict[str, np.ndarray]:
    """name -> (V_s, 3) source poses from a spec (see the module docstring)."""
    if spec == "emotions":
        return {e: mix(source, {n: w for n, w in t.items() if n in source.blendshapes})
                for e, t in EMOTIONS.items()}
    path = Path(spec).expanduser()
    if not path.exists():
        raise InputError(path, "no such file or folder (expressions=emotions, a folder of OBJs, an "
                               ".obj or a .json of ARKit weight mixes)")
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise InputError(path, f"not valid JSON ({e})") from None
        if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
            raise InputError(path, 'expected {"name": {"arkitName": weight, ...}, ...}')
        return {k: mix(source, v, str(path)) for k, v in data.items()}
    files = sorted(path.glob("*.obj")) if path.is_dir() else [path]
    out = {}
    for f in files:
        V = read_obj(f, vertices_only=True).vertices
        if len(V) != source.n_vertices:
            raise InputError(f, f"has {len(V)} vertices but the source has {source.n_vertices}")
        out[f.stem] = V
    if not out:
        raise InputError(path, "holds no .obj files")
    return out


def expressions_picture(source: Character, target: Character, poses: dict[str, np.ndarray],
                        results: dict[str, np.ndarray], size: int = 192, title: str = ""):
    """Rows source / target, one column per expression (a PIL image)."""
    from .render import Camera, grid_image, render

    names = list(poses)
    cs = Camera.fit_face(source.neutral, source.landmarks, size)
    ct = Camera.fit_face(target.neutral, target.landmarks, size)
    rows = [[render(poses[n], source.triangles, cs) for n in names],
            [render(results[n], target.triangles, ct) for n in names]]
    return grid_image(rows, ["source", "target"], names, title)
