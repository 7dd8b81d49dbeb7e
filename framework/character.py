"""The Character: a neutral mesh and what a character brings with it.

The neutral's vertex order is the character's identity: every array here (blendshapes, rig
shapes, animation frames) is in that order, and every output keeps it.
"""
from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

from .landmarks import N_LANDMARKS, SCHEME as LANDMARK_SCHEME  # noqa: F401  (re-exported for the IO)


def triangulate(polygons: np.ndarray) -> np.ndarray:
    """Fan-split polygons into triangles, in order.

    Args:
        polygons: (F, K) int, -1 pads polygons with fewer than K corners.

    Returns:
        (T, 3) int32 triangles; polygon f with k corners gives k-2 consecutive triangles.
    """
    polygons = np.asarray(polygons)
    if polygons.ndim != 2 or polygons.shape[1] < 3:
        raise ValueError(f"polygons must be (F, K>=3), got {polygons.shape}")
    counts = (polygons >= 0).sum(1)
    tris = []
    for k in range(2, polygons.shape[1]):
        sel = counts > k
        t = np.stack([polygons[:, 0], polygons[:, k - 1], polygons[:, k]], 1)
        # keep the polygon index so that the result stays in polygon order
        tris.append((np.nonzero(sel)[0], k, t[sel]))
    order = np.concatenate([np.full(len(i), 0) + i * polygons.shape[1] + k for i, k, _ in tris])
    allt = np.concatenate([t for _, _, t in tris])
    return allt[np.argsort(order, kind="stable")].astype(np.int32)


@dataclass
class Character:
    """A head: neutral mesh, optional blendshapes, rig shapes, animation and landmarks.

    Attributes:
        name: a short name (file stem), used for output file names.
        neutral: (V, 3) float32 vertex positions of the rest pose.
        polygons: (F, K) int32 vertex ids, -1 pads polygons with fewer than K corners.
        blendshapes: ARKit name -> (V, 3) float32 absolute positions.
        rig: controller name -> (V, 3) float32 absolute positions (the character's own rig shapes).
        animation: (N, V, 3) float32 absolute positions, or None.
        landmarks: (68,) int32 multi-PIE 68 vertex ids, -1 where unknown, or None.
        units: "m", "cm", "mm", "dm" or "unknown".
        texcoords: (T, 2) float32 UVs and face_texcoords (F, K) int32 (-1 pads), or None: kept so
            written OBJs carry the artist's UVs.
        source: the file or folder it was read from.
        meshes: the other meshes of its file (a glTF avatar's teeth, eyes, hair ...), each a
            :class:`framework.parts.Mesh` with its own vertices; the character is its skin mesh.
        file_mesh: where the character sits in its glTF file (``index``, ``name``, ``matrix``,
            ``primitive_sizes``, ``target_names`` as the file spells them; ``blender_file``: the
            .fbx/.blend it came from), so that an output can put shapes back into a copy of the file.
        groups: (name, first polygon) of an OBJ's objects (``o`` / ``g``), kept in outputs and
            naming the parts.
        appearance: its materials and base-colour textures
            (:class:`framework.appearance.Appearance`), or None: renders are then grey.
        turn: the quarter turn (3, 3) its positions were given since they were read, so that the
            head faces +Z with Y up (:mod:`framework.orientation`), or None: as read.
    """

    name: str
    neutral: np.ndarray
    polygons: np.ndarray
    blendshapes: dict[str, np.ndarray] = field(default_factory=dict)
    rig: dict[str, np.ndarray] = field(default_factory=dict)
    animation: np.ndarray | None = None
    landmarks: np.ndarray | None = None
    units: str = "unknown"
    texcoords: np.ndarray | None = None
    face_texcoords: np.ndarray | None = None
    source: str = ""
    meshes: list = field(default_factory=list)
    file_mesh: dict = field(default_factory=dict)
    groups: list = field(default_factory=list)
    appearance: object = None
    turn: np.ndarray | None = None

    @property
    def n_vertices(self) -> int:
        return int(self.neutral.shape[0])

    @property
    def triangles(self) -> np.ndarray:
        """(T, 3) int32, the polygons fan-split in order (cached)."""
        cached = self.__dict__.get("_triangles")
        if cached is None or cached[0] is not self.polygons:
            cached = (self.polygons, triangulate(self.polygons))
            self.__dict__["_triangles"] = cached
        return cached[1]

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal of the neutral."""
        return float(np.linalg.norm(self.neutral.max(0) - self.neutral.min(0)))

    def replace(self, **changes) -> "Character":
        """A copy with some fields changed (arrays are shared, not copied)."""
        return dataclasses.replace(self, **changes)

    def deltas(self, names=None) -> dict[str, np.ndarray]:
        """ARKit name -> (V, 3) offsets from the neutral."""
        names = list(self.blendshapes) if names is None else names
        return {n: self.blendshapes[n] - self.neutral for n in names}

    def validate(self, check_mesh: bool = True) -> "Character":
        """Check every array against the neutral; raise :class:`InputError` naming the problem.

        Warnings (not errors) for degenerate faces and non-manifold edges.

        Returns:
            self, with arrays cast to float32 / int32.
        """
        where = self.source or self.name
        self.neutral = _finite(np.asarray(self.neutral, dtype=np.float32), where, "neutral")
        if self.neutral.ndim != 2 or self.neutral.shape[1] != 3 or len(self.neutral) == 0:
            raise InputError(where, f"neutral must be (V, 3) with V > 0, got {self.neutral.shape}")
        V = self.n_vertices
        self.polygons = np.asarray(self.polygons, dtype=np.int32)
        if self.polygons.ndim != 2 or self.polygons.shape[1] < 3 or len(self.polygons) == 0:
            raise InputError(where, f"the mesh has no faces (polygons {self.polygons.shape})")
        bad = np.nonzero((self.polygons >= V).any(1))[0]
        if len(bad):
            f = int(bad[0])
            raise InputError(where, f"face {f} references vertex {int(self.polygons[f].max())} "
                                    f"but the file has {V} vertices")
        if ((self.polygons[:, :3] < 0).any()):
            raise InputError(where, "a face has fewer than 3 corners")
        area, scale = _face_areas(self.neutral, self.triangles)
        _has_extent(area, scale, V, where)
        for kind in ("blendshapes", "rig"):
            shapes = getattr(self, kind)
            for n, s in list(shapes.items()):
                s = np.asarray(s, dtype=np.float32)
                if s.shape != (V, 3):
                    raise InputError(where, f"{kind[:-1] if kind == 'blendshapes' else 'rig shape'} "
                                            f"'{n}' has {s.shape[0] if s.ndim else 0} vertices but "
                                            f"the neutral has {V}; every shape must keep the "
                                            f"neutral's vertex count and order")
                shapes[n] = _finite(s, where, f"{kind} '{n}'")
        if self.animation is not None:
            a = np.asarray(self.animation, dtype=np.float32)
            if a.ndim != 3 or a.shape[1:] != (V, 3):
                raise InputError(where, f"animation frames must be (N, {V}, 3), got {a.shape}")
            self.animation = _finite(a, where, "animation")
        if self.appearance is not None and len(self.appearance.face_materials) != len(self.polygons):
            raise InputError(where, f"the appearance names materials for {len(self.appearance.face_materials)} "
                                    f"faces but the mesh has {len(self.polygons)}")
        if self.landmarks is not None:
            lm = np.asarray(self.landmarks, dtype=np.int64)
            if lm.shape != (N_LANDMARKS,):
                raise InputError(where, f"landmarks must list {N_LANDMARKS} vertex ids "
                                        f"(-1 where unknown), got {lm.shape}")
            if (lm >= V).any() or (lm < -1).any():
                raise InputError(where, f"landmark vertex {int(lm.max())} is out of range: the "
                                        f"neutral has {V} vertices")
            self.landmarks = lm.astype(np.int32)
        if check_mesh:
            _mesh_warnings(area, scale, self.triangles, where)
        return self


def _finite(a: np.ndarray, where: str, what: str) -> np.ndarray:
    if not np.isfinite(a).all():
        n = int((~np.isfinite(a)).any(-1).sum()) if a.ndim >= 2 else 1
        raise InputError(where, f"{what} has NaN or infinite coordinates at {n} vertices")
    return a


def _face_areas(V: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, float]:
    """(T,) twice each triangle's area, and the neutral's box diagonal."""
    area = np.linalg.norm(np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]]), axis=1)
    return area, float(np.linalg.norm(V.max(0) - V.min(0)))


def _has_extent(area: np.ndarray, scale: float, n_vertices: int, where: str) -> None:
    """Raise InputError where the neutral is no surface (:func:`_face_areas`' ``area``, ``scale``):
    every vertex at one point (a compressed file's positions read as zeros) or on one line, so that
    no face has any area."""
    if scale == 0.0:
        raise InputError(where, f"all {n_vertices} vertices of the neutral lie at one point; a head needs a surface")
    if area.sum() <= 1e-9 * scale * scale:
        raise InputError(where, "no face of the neutral has any area (its vertices lie on a line); a head "
                                "needs a surface")


def _mesh_warnings(area: np.ndarray, scale: float, T: np.ndarray, where: str) -> None:
    """Warn of zero-area faces (by :func:`_face_areas`' ``area`` and ``scale``) and non-manifold edges."""
    degenerate = int((area <= 1e-12 * scale * scale).sum()) + int(
        ((T[:, 0] == T[:, 1]) | (T[:, 1] == T[:, 2]) | (T[:, 0] == T[:, 2])).sum())
    if degenerate:
        warnings.warn(f"{where}: {degenerate} degenerate (zero-area) faces", stacklevel=3)
    edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    nonmanifold = int((counts > 2).sum())
    if nonmanifold:
        warnings.warn(f"{where}: {nonmanifold} non-manifold edges (shared by more than two faces)",
                      stacklevel=3)
