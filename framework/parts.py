"""Whole heads: the parts of a character besides its skin, found, classified and moved.

A head is several pieces: the skin that carries the face, and teeth, gums, tongue, eyeballs,
lashes, brows, occlusion shells ... They come as disconnected pieces of the character's own mesh
(ICT FaceKit's full head, an OBJ with several objects, a glTF mesh with several primitives) or as
other meshes of its glTF file (a Ready Player Me avatar's Wolf3D_Teeth, EyeLeft, EyeRight).

The backends transfer the skin only; every other piece then gets every shape by the rule of its
kind, found from the skin's landmarks (so, without ground truth):

- ``jaw`` (lower teeth, lower gums, tongue: the mouth's pieces below the gap between the rows):
  the rigid motion of the skin's chin in that shape (a rotation about the jaw's hinge plus a
  small translation) in the jaw* shapes (the mouth's shapes move lips and chin, not the bone),
  faded to nothing across the rows' gap where a piece spans both rows;
- ``eye`` (a round piece at an eye): turned about its fitted centre; the rotation is the
  source's own eye rotation in that shape when the source has moving eyes, else the ARKit
  convention (``eyeLookIn/Out/Up/Down``: ``eye_degrees`` at weight 1) in the face's frame;
- ``bound`` (thin pieces on the skin: lashes, brows, occlusion and tear shells): each vertex
  follows the nearest skin triangle (barycentric binding of the displacement);
- ``static`` (upper teeth, the skull, anything else near the face) stays;
- ``untouched`` (meshes away from the face: hair, body, outfit) get no shapes at all.

A glTF mesh's own ARKit-named morph targets win over the rules (the artist's motion); so does its
own rig where the head shares it: a jaw piece whose mesh has the head's controllers (a Ready Player
Me avatar's teeth and head both carry the visemes) takes, in each jaw* shape, the mix of them that
makes the skin's chin motion, when that mix explains at least 80% of it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from . import arkit
from .character import Character

KINDS = ("skin", "jaw", "eye", "bound", "static", "untouched")
#: eyeLook* at weight 1, in degrees, where the source has no moving eyes (ARKit states no angle;
#: trackers map a full eyeLook to about 30 degrees of gaze)
EYE_DEGREES = 30.0
#: the ARKit shapes that move the jaw bone (the mouth's shapes move lips and chin, not the teeth);
#: poses that are not ARKit shapes (expressions) follow the chin whatever their name
JAW_SHAPES = ("jawOpen", "jawForward", "jawLeft", "jawRight")
#: the values of the run's ``parts`` setting
MODES = ("auto", "off")
_EYE_LOOK = {"eyeLookUp": (-1, 0), "eyeLookDown": (1, 0), "eyeLookIn": (0, -1), "eyeLookOut": (0, 1)}


@dataclass
class Mesh:
    """A mesh of the character's file other than the one it was read from (glTF: another mesh).

    Attributes:
        name: the mesh's name in the file (unique within the character).
        neutral: (V, 3) float32 positions, in the character's (world) space.
        triangles: (T, 3) int32.
        blendshapes: its own ARKit-named morph targets, name -> (V, 3) absolute positions.
        rig: its other morph targets, name -> (V, 3) absolute positions.
        index: the mesh's index in the file (where the output puts its shapes back).
        matrix: (4, 4) its node's world transform (the file's targets are in mesh space).
        primitive_sizes: vertex counts of its primitives, in order (their concatenation is ``neutral``).
        uv: (V, 2) its UVs (v up) or None; triangle_materials: (T,) ids into its character's
            ``appearance.materials`` (-1: none), or None: how it renders.
    """

    name: str
    neutral: np.ndarray
    triangles: np.ndarray
    blendshapes: dict[str, np.ndarray] = field(default_factory=dict)
    rig: dict[str, np.ndarray] = field(default_factory=dict)
    index: int = -1
    matrix: np.ndarray = field(default_factory=lambda: np.eye(4))
    primitive_sizes: list[int] = field(default_factory=list)
    uv: np.ndarray | None = None
    triangle_materials: np.ndarray | None = None


@dataclass
class Part:
    """A piece of the head and the rule that moves it.

    Attributes:
        name: ``<mesh>`` or ``<mesh>/piece<k>`` (``character`` for the character's own mesh).
        kind: one of :data:`KINDS`.
        mesh: None for the character's own mesh, else the :class:`Mesh`'s name.
        ids: (n,) vertex ids in that mesh.
        reason: how the kind was found, for the report.
        side: "Left" / "Right" for an eye (the character's own left and right).
        centre: an eye's fitted centre (3,).
        weight: a jaw piece's per-vertex share of the jaw's motion (n,).
    """

    name: str
    kind: str
    mesh: str | None
    ids: np.ndarray
    reason: str = ""
    side: str = ""
    centre: np.ndarray | None = None
    weight: np.ndarray | None = None


@dataclass
class FaceFrame:
    """The face's axes from its landmarks: x to the character's left, y up, z out of the face;
    ``size`` is the distance between the eye centres."""

    origin: np.ndarray
    axes: np.ndarray            # (3, 3) rows x, y, z
    size: float
    eyes: dict[str, np.ndarray]  # "Left"/"Right" -> centre of the eye's six landmarks
    mouth: np.ndarray           # centre of the 20 mouth landmarks
    lip_line: np.ndarray        # midpoint of the inner lips (62, 66)
    chin: np.ndarray
    eye_widths: dict[str, float]  # "Left"/"Right" -> the eye's corner distance / size

    def local(self, P: np.ndarray) -> np.ndarray:
        """Points (n, 3) in the frame's axes, in units of ``size``, from ``origin``."""
        return (np.asarray(P, np.float64) - self.origin) @ self.axes.T / self.size


def face_frame(neutral: np.ndarray, landmarks: np.ndarray) -> FaceFrame | None:
    """The face's frame, or None where the eye or mouth landmarks are unknown."""
    if landmarks is None:
        return None
    lm = np.asarray(landmarks)
    need = list(range(36, 48)) + list(range(48, 68)) + [8]
    if (lm[need] < 0).any():
        return None
    P = np.asarray(neutral, np.float64)
    right, left = P[lm[36:42]].mean(0), P[lm[42:48]].mean(0)   # multi-PIE 36-41: the character's right eye
    mouth = P[lm[48:68]].mean(0)
    x = left - right
    size = float(np.linalg.norm(x))
    if size <= 0:
        return None
    x /= size
    up = (left + right) / 2 - mouth
    y = up - x * (up @ x)
    if np.linalg.norm(y) <= 0:
        return None
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    return FaceFrame(origin=(left + right + 2 * mouth) / 4, axes=np.stack([x, y, z]), size=size,
                     eyes={"Left": left, "Right": right}, mouth=mouth,
                     lip_line=(P[lm[62]] + P[lm[66]]) / 2, chin=P[lm[8]],
                     eye_widths={"Right": float(np.linalg.norm(P[lm[36]] - P[lm[39]])) / size,
                                 "Left": float(np.linalg.norm(P[lm[42]] - P[lm[45]])) / size})


def pieces(vertices: np.ndarray, triangles: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Connected pieces (V,) int labels, with vertices at the same place (within ``tol`` of the
    diagonal) joined: a head split into primitives by material stays one piece."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    V = np.asarray(vertices, np.float64)
    n = len(V)
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) or 1.0
    _, weld = np.unique(np.round(V / (tol * diag)).astype(np.int64), axis=0, return_inverse=True)
    weld = weld.ravel()
    T = np.asarray(triangles, np.int64)
    i = np.concatenate([T[:, 0], T[:, 1], np.arange(n)])
    j = np.concatenate([T[:, 1], T[:, 2], n + weld])
    G = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n + int(weld.max()) + 1,) * 2)
    _, labels = connected_components(G, directed=False)
    _, labels = np.unique(labels[:n], return_inverse=True)
    return labels.ravel()


def skin_piece(labels: np.ndarray, landmarks: np.ndarray | None) -> np.ndarray:
    """Ids of the skin: the piece holding most landmarks (the biggest where none are known)."""
    if landmarks is not None and (np.asarray(landmarks) >= 0).any():
        lm = np.asarray(landmarks)
        best = np.bincount(labels[lm[lm >= 0]], minlength=labels.max() + 1).argmax()
    else:
        best = np.bincount(labels).argmax()
    return np.nonzero(labels == best)[0]


def fit_sphere(P: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares sphere through points: (centre, radius, rms distance from it / radius)."""
    P = np.asarray(P, np.float64)
    A = np.c_[2 * P, np.ones(len(P))]
    sol, *_ = np.linalg.lstsq(A, (P ** 2).sum(1), rcond=None)
    c = sol[:3]
    r = float(np.sqrt(max(sol[3] + c @ c, 1e-30)))
    rms = float(np.sqrt(np.mean((np.linalg.norm(P - c, axis=1) - r) ** 2)))
    return c, r, rms / r


def _skin_distance(P: np.ndarray, skin_V: np.ndarray, skin_T: np.ndarray) -> np.ndarray:
    import igl

    d, _, _ = igl.point_mesh_squared_distance(np.asarray(P, np.float64), np.asarray(skin_V, np.float64),
                                              np.asarray(skin_T, np.int64))
    return np.sqrt(d)


def _away(u: np.ndarray) -> str | None:
    """Why points ``u`` (in the face frame's units) are away from the face, or None."""
    centre, extent = float(np.linalg.norm(u.mean(0))), float((u.max(0) - u.min(0)).max())
    if centre > 2.5 or extent > 3.0:
        return f"away from the face (centre {centre:.1f}, extent {extent:.1f} eye distances)"
    return None


def classify(P: np.ndarray, frame: FaceFrame, skin_V: np.ndarray, skin_T: np.ndarray,
             own_mesh: bool, dist: np.ndarray | None = None) -> tuple[str, str, dict]:
    """Kind of a piece with points ``P`` (n, 3), why, and what its rule needs (side, centre);
    ``dist``: the points' distances to the skin where already known."""
    u = frame.local(P)
    ext = u.max(0) - u.min(0)
    centroid = u.mean(0)
    away = _away(u)
    if away:
        return ("static" if own_mesh else "untouched"), away, {}
    c, r, rms = fit_sphere(P)
    for side, e in frame.eyes.items():
        near = np.linalg.norm((c - e) @ frame.axes[:2].T) / frame.size
        if rms < 0.1 and 0.1 < r / frame.size < 0.6 and near < 0.5 and ext.min() * frame.size >= 0.9 * r:
            return "eye", f"round (radius {r / frame.size:.2f}, fit {rms:.3f}) at the {side.lower()} eye", \
                {"side": side, "centre": c}
        # a cap of a sphere over the eye's opening (an anime eye's white, iris, highlight), bulging
        # towards the viewer: turned about its sphere's centre; lash strips are thinner than the opening
        ce = frame.local(e[None])[0]
        width = frame.eye_widths[side]
        if rms < 0.05 and 0.1 < r / frame.size < 0.8 and near < 0.35 and \
                np.linalg.norm(centroid[:2] - ce[:2]) < 0.35 and ext[0] >= 0.7 * width and ext[1] >= 0.45 * width \
                and frame.local(c[None])[0][2] < centroid[2] - 0.5 * r / frame.size:
            return "eye", f"a cap of a sphere (radius {r / frame.size:.2f}, fit {rms:.3f}) over the {side.lower()} eye", \
                {"side": side, "centre": c}
    mouth, lip = frame.local(frame.mouth[None])[0], frame.local(frame.lip_line[None])[0]
    in_mouth = abs(centroid[0] - mouth[0]) < 0.8 and abs(centroid[1] - mouth[1]) < 0.6 and centroid[2] < lip[2] + 0.05
    if in_mouth:  # teeth, gums, tongue: which row, decided with the mouth's other pieces
        return "mouth", "inside the mouth", {}
    dist = (_skin_distance(P, skin_V, skin_T) if dist is None else dist) / frame.size
    on_skin = float(np.mean(dist < 0.12))
    if on_skin >= 0.6:
        return "bound", f"{on_skin:.0%} of it within 0.12 eye distances of the skin", {}
    return "static", f"near the face, off the skin ({on_skin:.0%} on it), neither round at an eye nor in the mouth", {}


@dataclass
class Head:
    """A character's skin and its other parts.

    Attributes:
        skin: the skin as a character of its own (``character`` itself when it has no other piece).
        skin_ids: the skin's vertex ids in the character.
        parts: every other piece, with its kind.
        frame: the face frame (None without eye and mouth landmarks: then nothing but the skin moves).
    """

    character: Character
    skin: Character
    skin_ids: np.ndarray
    parts: list[Part]
    frame: FaceFrame | None

    def report(self) -> dict:
        return {p.name: {"kind": p.kind, "vertices": int(len(p.ids)), "why": p.reason,
                         **({"side": p.side} if p.side else {})} for p in self.parts}


def find_parts(ch: Character, kinds: dict[str, str] | None = None) -> Head:
    """Split a character into its skin and classified parts.

    Args:
        ch: the character; its ``meshes`` (other meshes of its file) are classified too.
        kinds: part name -> kind, overriding what is found (``target.parts={Wolf3D_Teeth: jaw}``).
    """
    kinds = dict(kinds or {})
    for k, v in kinds.items():
        if v not in KINDS[1:]:
            from .errors import InputError

            raise InputError(f"target.parts.{k}", f"unknown part kind '{v}'; choose from {', '.join(KINDS)}")
    labels = pieces(ch.neutral, ch.triangles)
    n_pieces = int(labels.max()) + 1
    skin_ids = skin_piece(labels, ch.landmarks) if n_pieces > 1 else np.arange(ch.n_vertices)
    skin = _subset(ch, skin_ids) if n_pieces > 1 else ch
    frame = face_frame(ch.neutral, ch.landmarks)
    raw: list[tuple[str, str | None, np.ndarray, np.ndarray]] = []
    if n_pieces > 1:
        skin_label = labels[skin_ids[0]]
        names = _piece_names(ch, labels)
        for k in range(n_pieces):
            if k != skin_label:
                ids = np.nonzero(labels == k)[0]
                raw.append((names[k], None, ids, ch.neutral[ids]))
    far = {}
    for m in ch.meshes or []:
        why = _away(frame.local(m.neutral)) if frame is not None and not kinds.get(m.name) else None
        if why:  # hair, a body, an outfit as a whole: not split into its pieces
            far[m.name] = why
            raw.append((m.name, m.name, np.arange(len(m.neutral)), m.neutral))
            continue
        lab = pieces(m.neutral, m.triangles)
        for k in range(int(lab.max()) + 1):
            ids = np.nonzero(lab == k)[0]
            raw.append((m.name if lab.max() == 0 else f"{m.name}/piece{k}", m.name, ids, m.neutral[ids]))
    # every piece's distance to the skin in one query (a hair of 5,000 cards is 5,000 pieces)
    near = [r for r in raw if r[1] not in far]
    dists = np.split(_skin_distance(np.concatenate([r[3] for r in near]), skin.neutral, skin.triangles),
                     np.cumsum([len(r[3]) for r in near])[:-1]) if near and frame is not None else []
    dist_of = {r[0]: d for r, d in zip(near, dists)}
    parts = []
    for name, mesh, ids, P in raw:
        forced = kinds.get(name) or kinds.get(name.split("/")[0]) or (kinds.get(mesh) if mesh else None)
        if frame is None:
            kind, why, extra = (forced or ("static" if mesh is None else "untouched")), \
                "no eye and mouth landmarks: the face's frame is unknown", {}
        else:
            kind, why, extra = ("untouched", far[mesh], {}) if mesh in far else \
                classify(P, frame, skin.neutral, skin.triangles, own_mesh=mesh is None, dist=dist_of.get(name))
        if forced and forced != kind:
            kind, why = forced, f"set by parts= ({why})"
            if kind == "eye" and "centre" not in extra:
                c, _, _ = fit_sphere(P)
                extra = {"centre": c, "side": min(frame.eyes, key=lambda s: np.linalg.norm(frame.eyes[s] - c))
                         if frame else "Left"}
            if kind == "jaw":
                extra = {"weight": np.ones(len(ids))}
        parts.append(Part(name, kind, mesh, ids, why, side=extra.get("side", ""), centre=extra.get("centre"),
                          weight=extra.get("weight")))
    if frame is not None:
        _split_rows([p for p in parts if p.kind == "mouth"], [P for (_, _, _, P), p in zip(raw, parts)
                                                               if p.kind == "mouth"], frame)
    # the pieces of one eye (sclera, cornea, iris) turn about one centre: fitted to them all
    for side in ("Left", "Right"):
        eye = [p for p in parts if p.kind == "eye" and p.side == side]
        if len(eye) > 1:
            P = np.concatenate([(ch.neutral if p.mesh is None else _meshes(ch)[p.mesh].neutral)[p.ids] for p in eye])
            c, _, _ = fit_sphere(P)
            for p in eye:
                p.centre = c
    if ch.appearance is not None and any(p.kind == "eye" for p in parts):
        eyes = [_render_piece(ch, p) for p in parts if p.kind == "eye"]
        skin = skin.replace(appearance=dataclasses.replace(skin.appearance, pieces=[e for e in eyes if e is not None]))
    return Head(ch, skin, skin_ids, parts, frame)


def _render_piece(ch: Character, part: Part):
    """A part as a static :class:`framework.appearance.Piece` (drawn with the skin in renders)."""
    from .appearance import Piece, triangle_looks

    if part.mesh is None:
        T = ch.triangles
        uv_all, mat_all = triangle_looks(ch)
        V = ch.neutral
    else:
        m = _meshes(ch)[part.mesh]
        if m.triangle_materials is None:
            return None
        T, V, mat_all = m.triangles, m.neutral, m.triangle_materials
        uv_all = None if m.uv is None else m.uv[T]
    inside = np.zeros(len(V), bool)
    inside[part.ids] = True
    keep = inside[T].all(1)
    remap = np.full(len(V), -1, np.int64)
    remap[part.ids] = np.arange(len(part.ids))
    return Piece(part.name, V[part.ids], remap[T[keep]].astype(np.int32),
                 None if uv_all is None else uv_all[keep], mat_all[keep])


def _piece_names(ch: Character, labels: np.ndarray) -> list[str]:
    """A name per piece: its OBJ object's (``Teeth``, ``Teeth/piece2`` where the object has
    several pieces), else ``character/piece<k>``."""
    n = int(labels.max()) + 1
    if not ch.groups:
        return [f"character/piece{k}" for k in range(n)]
    starts = [f for _, f in ch.groups] + [len(ch.polygons)]
    face_group = np.zeros(len(ch.polygons), np.int64)
    for g in range(len(ch.groups)):
        face_group[starts[g]:starts[g + 1]] = g
    face_piece = labels[ch.polygons[:, 0]]
    G = len(ch.groups)
    counts = np.bincount(face_piece * G + face_group, minlength=n * G).reshape(n, G)
    owner = np.where(counts.sum(1) > 0, counts.argmax(1), -1).tolist()
    out, count, seen = [], np.bincount([o for o in owner if o >= 0], minlength=len(ch.groups)), {}
    for k in range(n):
        if owner[k] < 0:
            out.append(f"character/piece{k}")
            continue
        name = ch.groups[owner[k]][0]
        j = seen[owner[k]] = seen.get(owner[k], -1) + 1
        out.append(name if count[owner[k]] == 1 else f"{name}/piece{j}")
    return out


def _split_rows(mouth: list[Part], points: list[np.ndarray], frame: FaceFrame) -> None:
    """The mouth's pieces into the upper row (static) and the jaw's (lower teeth, gums, tongue).

    Pieces of one row (single teeth, a row of teeth) split at the widest gap between their
    heights, which separates the rows even where the bite rises towards the back (the lips'
    line would put the lower molars with the upper teeth); without such a gap the lips' line is
    the split. A piece spanning both rows (gums with the tongue, both rows in one piece) splits
    per vertex, smoothly, at that height."""
    if not mouth:
        return
    lip = frame.local(frame.lip_line[None])[0][1]
    u = [frame.local(P) for P in points]
    compact = [k for k, x in enumerate(u) if np.ptp(x[:, 1]) <= 0.5]
    cut, how = lip, "the line between the lips"
    ys = np.sort([u[k][:, 1].mean() for k in compact])
    if len(ys) >= 3:
        gaps = np.diff(ys)
        g = int(np.argmax(gaps))
        if gaps[g] > 0.03 and gaps[g] > 2 * np.median(gaps):
            cut, how = float((ys[g] + ys[g + 1]) / 2), "the gap between the rows of teeth"
    for k, p in enumerate(mouth):
        y = u[k][:, 1]
        if k in compact:
            below = y.mean() < cut
            p.kind = "jaw" if below else "static"
            p.weight = np.ones(len(y)) if below else None
            p.reason = (f"inside the mouth, {'below' if below else 'above'} {how} "
                        f"({'lower teeth, gums, tongue' if below else 'upper teeth, gums'})")
        else:
            w = np.clip(0.5 - (y - cut) / 0.1, 0.0, 1.0)
            w = w * w * (3 - 2 * w)
            p.kind, p.weight = ("jaw", w) if w.mean() > 0.01 else ("static", None)
            p.reason = f"inside the mouth, spanning both rows: {w.mean():.0%} of it (below {how}) moves with the jaw"


def _meshes(ch: Character) -> dict[str, Mesh]:
    """The character's other meshes by name."""
    return {m.name: m for m in ch.meshes or []}


def _subset(ch: Character, ids: np.ndarray) -> Character:
    """The character restricted to vertices ``ids`` (faces wholly inside kept, landmarks moved to
    the nearest kept vertex)."""
    remap = np.full(ch.n_vertices, -1, np.int64)
    remap[ids] = np.arange(len(ids))
    P = ch.polygons
    keep = ((P < 0) | (remap[np.where(P < 0, 0, P)] >= 0)).all(1)
    polys = np.where(P[keep] < 0, -1, remap[np.where(P[keep] < 0, 0, P[keep])]).astype(np.int32)
    lm = None
    if ch.landmarks is not None:
        from scipy.spatial import cKDTree

        tree = cKDTree(ch.neutral[ids])
        lm = np.array([-1 if v < 0 else (remap[v] if remap[v] >= 0 else tree.query(ch.neutral[v])[1])
                       for v in ch.landmarks], np.int32)
    look = None if ch.appearance is None else dataclasses.replace(
        ch.appearance, face_materials=ch.appearance.face_materials[keep], pieces=[])
    return ch.replace(neutral=ch.neutral[ids], polygons=polys,
                      blendshapes={n: s[ids] for n, s in ch.blendshapes.items()},
                      rig={n: s[ids] for n, s in ch.rig.items()},
                      animation=None if ch.animation is None else _take_vertices(ch.animation, ids),
                      landmarks=lm, texcoords=ch.texcoords,
                      face_texcoords=None if ch.face_texcoords is None else ch.face_texcoords[keep],
                      meshes=[], groups=[], appearance=look)


def _take_vertices(frames: np.ndarray, ids: np.ndarray, chunk: int = 256) -> np.ndarray:
    """frames[:, ids] in chunks of frames: no temporary the size of the result."""
    out = np.empty((len(frames), len(ids), frames.shape[2]), frames.dtype)
    for s in range(0, len(frames), chunk):
        np.take(frames[s:s + chunk], ids, axis=1, out=out[s:s + chunk])
    return out


# ---------------------------------------------------------------------------------- the rules
def kabsch(X: np.ndarray, Y: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t with R x + t ~ y (weighted least squares, no reflection)."""
    X, Y = np.asarray(X, np.float64), np.asarray(Y, np.float64)
    w = np.ones(len(X)) if w is None else np.asarray(w, np.float64)
    w = w / w.sum()
    cx, cy = w @ X, w @ Y
    H = ((X - cx) * w[:, None]).T @ (Y - cy)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cy - R @ cx


def jaw_fit(X: np.ndarray, Y: np.ndarray, pivot: np.ndarray, stiffness: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """The jaw's rigid motion (R, t: R x + t) from its skin patch: a rotation about the jaw's
    hinge (``pivot``) plus a translation that costs ``stiffness`` per unit and per sqrt(patch
    vertices). A free fit (Kabsch) reads the rotation off a small, soft patch: on ICT's head
    through deformation transfer the lower teeth were 0.45 off in jaw*, 0.38 with the hinge."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def rotation(w):      # Rodrigues, as geometry.dr's, without importing torch (3 s) for it
        return Rotation.from_rotvec(w).as_matrix()

    X, Y, p0 = (np.asarray(a, np.float64) for a in (X, Y, pivot))
    lam = stiffness * np.sqrt(len(X))

    def res(q):
        return np.concatenate([((X - p0) @ rotation(q[:3]).T + p0 + q[3:] - Y).ravel(), lam * q[3:]])

    q = least_squares(res, np.zeros(6)).x
    R = rotation(q[:3])
    return R, p0 - R @ p0 + q[3:]


def jaw_pivot(skin: Character) -> np.ndarray:
    """The jaw's hinge: between the jaw outline's ends at the ears (landmarks 0 and 16)."""
    return (skin.neutral[skin.landmarks[0]].astype(np.float64) + skin.neutral[skin.landmarks[16]]) / 2


def chin_patch(skin: Character, frame: FaceFrame) -> np.ndarray:
    """Skin vertex ids of the chin's front below the lower lip: the jaw's rigid motion is fitted
    on them (uniformly: weighting towards the chin's tip fitted worse on ICT's truth), each place
    once (a seam's coincident copies of a vertex would weigh it twice)."""
    u = frame.local(skin.neutral)
    lm = skin.landmarks
    low_lip = frame.local(skin.neutral[lm[57]][None])[0]
    chin = frame.local(frame.chin[None])[0]
    sel = (u[:, 1] < low_lip[1] - 0.08) & (u[:, 1] > chin[1] - 0.3) & (np.abs(u[:, 0] - chin[0]) < 0.55) \
        & (u[:, 2] > chin[2] - 0.35)
    ids = np.nonzero(sel)[0]
    if len(ids) < 6:  # a coarse mesh: the chin's nearest vertices
        ids = np.argsort(np.linalg.norm(u - chin, axis=1))[:12]
    _, once = np.unique(np.asarray(skin.neutral)[ids], axis=0, return_index=True)
    return ids[np.sort(once)]


def rig_mix(skin: Character, mesh: Mesh, ids: np.ndarray, delta: np.ndarray,
            explained: float = 0.8) -> tuple[np.ndarray, list[str]] | None:
    """Non-negative weights of the rig controllers that the head and ``mesh`` share (a Ready
    Player Me head's and teeth's visemes) which make the skin's motion ``delta`` (V_skin, 3) on
    vertices ``ids``, when they explain at least ``explained`` of it; else None."""
    from scipy.optimize import nnls

    names = [r for r in mesh.rig if r in skin.rig]
    target = np.asarray(delta, np.float64)[ids].ravel()
    size = float(target @ target)
    if not names or size <= 0:
        return None
    A = np.stack([(np.asarray(skin.rig[r], np.float64) - skin.neutral)[ids].ravel() for r in names], 1)
    w, res = nnls(A, target)
    if 1.0 - res ** 2 / size < explained:
        return None
    return w, names


def eye_rotation(name: str, side: str, degrees: float, frame: FaceFrame) -> np.ndarray | None:
    """The ARKit convention's rotation (3, 3, world) of eye ``side`` in shape ``name``, or None."""
    for stem, (pitch, yaw) in _EYE_LOOK.items():
        if name == f"{stem}{side}":
            a = np.radians(degrees)
            if yaw:
                # out turns the left eye towards +x (the character's left), the right eye towards -x
                s = yaw * (1 if side == "Left" else -1)
                c, sn = np.cos(a), np.sin(a) * s
                Rl = np.array([[c, 0, sn], [0, 1, 0], [-sn, 0, c]])
            else:
                c, sn = np.cos(a), np.sin(a) * pitch
                Rl = np.array([[1, 0, 0], [0, c, -sn], [0, sn, c]])
            F = frame.axes.T                      # columns x, y, z
            return F @ Rl @ F.T
    return None


def source_eye_rotations(source: Head) -> dict[str, dict[str, np.ndarray]]:
    """side -> shape -> the source's own eye rotation (world, in its face frame's terms) where
    its eyes turn by more than a degree in that shape."""
    out: dict[str, dict[str, np.ndarray]] = {}
    if source.frame is None:
        return out
    ch = source.character
    for p in source.parts:
        if p.kind != "eye" or p.mesh is not None:
            continue
        X = ch.neutral[p.ids]
        for n, S in ch.blendshapes.items():
            R, _ = kabsch(X, S[p.ids])
            if np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))) > 1.0:
                F = source.frame.axes.T
                out.setdefault(p.side, {})[n] = F.T @ R @ F    # in the face's own axes
    return out


def bind(P: np.ndarray, skin_V: np.ndarray, skin_T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's nearest skin triangle (n,) and barycentric weights (n, 3)."""
    import igl

    V, T = np.asarray(skin_V, np.float64), np.asarray(skin_T, np.int64)
    _, tri, C = igl.point_mesh_squared_distance(np.asarray(P, np.float64), V, T)
    tri = np.asarray(tri, np.int64).ravel()
    A, B, Cc = V[T[tri, 0]], V[T[tri, 1]], V[T[tri, 2]]
    bc = np.asarray(igl.barycentric_coordinates(np.asarray(C, np.float64), A, B, Cc)).reshape(-1, 3)
    bc = np.where(np.isfinite(bc), bc, 1.0 / 3.0)
    return tri, bc


def move_parts(head: Head, skin_shapes: dict[str, np.ndarray], source: Head | None = None,
               eye_degrees: float = EYE_DEGREES) -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]], dict]:
    """Every part's shapes from the skin's.

    Args:
        head: the target's parts (:func:`find_parts`).
        skin_shapes: ARKit name -> (V_skin, 3) the backend's shapes of the skin.
        source: the source's parts: its eyes' own rotations are used where they turn.
        eye_degrees: eyeLook* at weight 1 where the source's eyes do not turn.

    Returns:
        (shapes of the whole character (V, 3) per name, shapes of each other mesh
        {mesh name: {name: (V_mesh, 3)}}, report {part: {"rule", "shapes_moved", ...}}).
    """
    ch = head.character
    names = list(skin_shapes)
    full = {}
    for n in names:
        X = ch.neutral.copy()
        X[head.skin_ids] = skin_shapes[n]
        full[n] = X
    meshes = _meshes(ch)
    mesh_shapes = {}
    report: dict = {}
    if head.frame is None:
        return full, mesh_shapes, report
    skin = head.skin
    D = {n: np.asarray(skin_shapes[n], np.float64) - skin.neutral for n in names}
    own_eyes = source_eye_rotations(source) if source is not None else {}
    rig_used: dict[str, dict] = {}
    jaw_cache: dict = {}

    def jaw(owner, name):
        """Shape ``name``'s jaw motion, once per owner (rig mix) and shape (rigid turn): every jaw
        piece of the head moves by the same fit."""
        key = ("mix", id(owner), name)
        if key not in jaw_cache:
            jaw_cache[key] = rig_mix(skin, owner, chin_ids, D[name])
        if jaw_cache[key] is None and ("fit", name) not in jaw_cache:
            X0 = skin.neutral[chin_ids].astype(np.float64)
            jaw_cache["fit", name] = jaw_fit(X0, X0 + D[name][chin_ids], jaw_pivot(skin))
        return jaw_cache[key], jaw_cache.get(("fit", name))

    chin_ids = chin_patch(skin, head.frame) if any(p.kind == "jaw" for p in head.parts) else None
    touched = list(dict.fromkeys(p.mesh for p in head.parts if p.mesh is not None and p.kind != "untouched"))
    for name in touched:
        m = meshes[name]
        mesh_shapes[name] = {n: m.neutral.copy() for n in names}
    for p in head.parts:
        if p.kind == "untouched":
            continue
        owner = ch if p.mesh is None else meshes[p.mesh]   # the piece's mesh, with its rig
        P0 = owner.neutral[p.ids].astype(np.float64)
        if p.kind == "bound":
            tri, bc = bind(P0, skin.neutral, skin.triangles)
            T = skin.triangles[tri]
        moved = []
        for n in names:
            Y = None
            own = meshes[p.mesh].blendshapes.get(n) if p.mesh is not None else None
            if own is not None:
                Y = np.asarray(own, np.float64)[p.ids]  # the artist's own shape of this part wins
            elif p.kind == "jaw" and (n in JAW_SHAPES or n not in arkit.ARKIT_NAMES):
                mix, fit = jaw(owner, n)
                if mix is not None:  # the owner's own rig makes this motion of the chin: its teeth move as drawn
                    w, rig_names = mix
                    Y = P0 + sum(wk * (np.asarray(owner.rig[r], np.float64)[p.ids] - P0) for wk, r in zip(w, rig_names))
                    rig_used.setdefault(p.name, {})[n] = {r: round(float(wk), 3) for wk, r in zip(w, rig_names) if wk > 0.01}
                else:
                    R, t = fit
                    Y = P0 + p.weight[:, None] * (P0 @ R.T + t - P0)
            elif p.kind == "eye":
                Rw = None
                Rl = own_eyes.get(p.side, {}).get(n)
                if Rl is not None:
                    F = head.frame.axes.T
                    Rw = F @ Rl @ F.T
                elif not own_eyes:
                    Rw = eye_rotation(n, p.side, eye_degrees, head.frame)
                if Rw is not None:
                    Y = (P0 - p.centre) @ Rw.T + p.centre
            elif p.kind == "bound":
                Y = P0 + np.einsum("nk,nkc->nc", bc, D[n][T])
            if Y is None or np.abs(Y - P0).max() <= 1e-9 * (head.frame.size or 1):
                continue
            moved.append(n)
            if p.mesh is None:
                full[n][p.ids] = Y
            else:
                mesh_shapes[p.mesh][n][p.ids] = Y
        if p.name in rig_used:
            report.setdefault(p.name, {})["from_rig"] = rig_used[p.name]
        report[p.name] = {**report.get(p.name, {}), "kind": p.kind, "shapes_moved": len(moved),
                          "rule": {"jaw": "the chin's rigid motion", "eye": "turned about its centre" +
                                   (" as the source's eyes turn" if own_eyes else f" ({eye_degrees:g} deg at eyeLook 1)"),
                                   "bound": "follows the nearest skin triangle", "static": "stays"}[p.kind]}
    for name in list(mesh_shapes):  # a mesh that nothing moved (glasses, a skull cap) passes through as it is
        m = meshes[name]
        if all(np.array_equal(x, m.neutral) for x in mesh_shapes[name].values()):
            del mesh_shapes[name]
    return full, mesh_shapes, report


# ------------------------------------------------------------------------------ collisions
def penetration(head: Head, full: dict[str, np.ndarray], mesh_shapes: dict[str, dict[str, np.ndarray]],
                names=None) -> dict[str, dict[str, float]]:
    """How far skin vertices pass into the closed parts (eyes, teeth) in each shape, beyond the
    neutral's own overlap: {part: {shape: max depth in eye distances}} (only shapes with some).

    Inside is the generalised winding number (igl) of the part's shape above 0.5, which holds for
    closed parts and for the nearly closed ones artists make (a tooth row open at the back).
    """
    import igl

    if head.frame is None:
        return {}
    ch = head.character
    meshes = _meshes(ch)
    names = list(full) if names is None else names
    out: dict[str, dict[str, float]] = {}
    skin_n = ch.neutral[head.skin_ids].astype(np.float64)
    for p in head.parts:
        if p.kind not in ("eye", "jaw", "static"):
            continue
        base = ch if p.mesh is None else meshes[p.mesh]
        tri = base.triangles
        inside = np.isin(tri, p.ids).all(1)
        if inside.sum() < 4:
            continue
        local = np.full(len(base.neutral), -1, np.int64)
        local[p.ids] = np.arange(len(p.ids))
        F = local[tri[inside]]
        P0 = base.neutral[p.ids].astype(np.float64)
        lo, hi = P0.min(0) - 0.2 * head.frame.size, P0.max(0) + 0.2 * head.frame.size
        near = np.nonzero(((skin_n >= lo) & (skin_n <= hi)).all(1))[0]
        if not len(near):
            continue

        def depth(Ppart, Q):
            wn = igl.fast_winding_number(Ppart, F, Q) if hasattr(igl, "fast_winding_number") else \
                igl.winding_number(Ppart, F, Q)
            ins = np.asarray(wn).ravel() > 0.5
            if not ins.any():
                return np.zeros(len(Q))
            d = np.zeros(len(Q))
            sq, _, _ = igl.point_mesh_squared_distance(Q[ins], Ppart, F)
            d[ins] = np.sqrt(sq)
            return d

        d0 = depth(P0, skin_n[near])
        # the shapes that leave the part where it is are measured in one call (a static piece: all
        # of them), the point-wise answers being the same, without building its tree once a shape
        at = head.skin_ids[near]
        Q = {n: full[n][at].astype(np.float64) for n in names}
        Pp = {n: np.asarray((full[n] if p.mesh is None else mesh_shapes.get(p.mesh, {}).get(n, base.neutral))[p.ids],
                            np.float64) for n in names}
        still = [n for n in names if np.array_equal(Pp[n], P0)]
        d = dict(zip(still, np.split(depth(P0, np.concatenate([Q[n] for n in still])), len(still)))) if still else {}
        d.update({n: depth(Pp[n], Q[n]) for n in names if n not in d})
        res = {}
        for n in names:
            extra = np.maximum(d[n] - d0, 0.0).max()
            if extra > 1e-4 * head.frame.size:
                res[n] = float(extra / head.frame.size)
        if res:
            out[p.name] = res
    return out


# ------------------------------------------------------------------------ in the main job
@dataclass
class PartsResult:
    """What the parts stage made: the target's head, the other meshes' shapes and the report."""

    head: Head
    mesh_shapes: dict[str, dict[str, np.ndarray]]
    report: dict
    penetration: dict


def find_heads(cfg: dict, source: Character, target: Character) -> tuple[Head, Head] | None:
    """(source head, target head) for ``parts=auto`` (the default), None for ``parts=off`` or
    when neither character has anything besides its skin."""
    from .errors import check_choice

    if check_choice("parts", cfg.get("parts", "auto"), MODES) == "off":
        return None
    kinds = dict((cfg.get("target") or {}).get("parts") or {})
    kinds = {k: v for k, v in kinds.items() if v != "skin"}
    hs, ht = find_parts(source), find_parts(target, kinds)
    if not (ht.parts or hs.parts):
        return None
    for h in (hs, ht):  # the skin's copy of a performance is the one the backend reads: keep one, not two
        if h.skin is not h.character:
            h.character.animation = None
    return hs, ht


def complete(heads: tuple[Head, Head] | None, skin_shapes: dict[str, np.ndarray], cfg: dict,
             collisions: bool = True) -> tuple[dict[str, np.ndarray], PartsResult | None]:
    """The whole character's shapes from the skin's, and the other meshes' (see :func:`move_parts`)."""
    if heads is None:
        return skin_shapes, None
    hs, ht = heads
    full, mesh_shapes, report = move_parts(ht, skin_shapes, hs, float(cfg.get("eye_degrees") or EYE_DEGREES))
    pen = penetration(ht, full, mesh_shapes) if collisions else {}
    return full, PartsResult(ht, mesh_shapes, report, pen)


def _group_scores(rows: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]) -> dict:
    per, err_t, mot_t = {}, 0.0, 0.0
    for n, items in rows.items():
        e = sum(float(((R - G) ** 2).sum()) for R, G, N in items)
        m = sum(float(((G - N) ** 2).sum()) for R, G, N in items)
        r = sum(float(((R - N) ** 2).sum()) for R, G, N in items)
        dot = sum(float(((R - N) * (G - N)).sum()) for R, G, N in items)
        per[n] = {"rel": float(np.sqrt(e / m)), "cos": float(dot / np.sqrt(r * m)) if r > 0 else 0.0}
        err_t, mot_t = err_t + e, mot_t + m
    if not per:
        return {}
    rel = [v["rel"] for v in per.values()]
    return {"rel_mean": float(np.mean(rel)), "rel_median": float(np.median(rel)),
            "rel_global": float(np.sqrt(err_t / mot_t)), "cos_mean": float(np.mean([v["cos"] for v in per.values()])),
            "n_shapes": len(per), "per_shape": per}


def score_parts(result: PartsResult, shapes: dict[str, np.ndarray], truth: dict[str, np.ndarray] | None,
                mesh_truth: dict[str, dict[str, np.ndarray]]) -> dict:
    """Errors per kind of part (skin, jaw, eye, bound), over the shapes that move that kind in
    the truth (by more than 1% of its biggest motion): ``{kind: {rel_mean, rel_global, cos_mean,
    n_shapes, per_shape}}``. Relative errors as in :mod:`framework.evaluation`."""
    head = result.head
    ch = head.character
    meshes = _meshes(ch)
    groups: dict[str, list] = {"skin": [(None, head.skin_ids)]}
    for p in head.parts:
        if p.kind in ("jaw", "eye", "bound", "static"):
            groups.setdefault(p.kind, []).append((p.mesh, p.ids))
    out = {}
    for kind, members in groups.items():
        motion: dict[str, list] = {}
        for mesh, ids in members:
            if mesh is None:
                if not truth:
                    continue
                N, T, R = ch.neutral, truth, shapes
            else:
                if mesh not in mesh_truth:
                    continue
                N, T = meshes[mesh].neutral, mesh_truth[mesh]
                R = result.mesh_shapes.get(mesh, {})
            for n in T:
                if n in shapes:
                    Rn = R.get(n, N) if mesh is not None else R[n]
                    motion.setdefault(n, []).append((np.asarray(Rn, np.float64)[ids], np.asarray(T[n], np.float64)[ids],
                                                     np.asarray(N, np.float64)[ids]))
        # rms motion per vertex; a part that the truth moves by less than 1e-3 eye distances stays
        size = {n: np.sqrt(sum(float(((G - N) ** 2).sum()) for _, G, N in items) / sum(len(G) for _, G, _ in items))
                for n, items in motion.items()}
        top = max(size.values(), default=0.0)
        floor = 1e-3 * (head.frame.size if head.frame else 1.0)
        rows = {n: motion[n] for n in motion if size[n] > max(0.01 * top, floor)}
        s = _group_scores(rows)
        if s:
            out[kind] = s
    return out


def mesh_truth_of(gt_path, target: Character) -> dict[str, dict[str, np.ndarray]]:
    """The ground truth of the target's other meshes: a truth glTF's meshes of the same name and
    vertex count, with their ARKit-named targets."""
    from pathlib import Path

    from .io import load_character

    p = Path(str(gt_path)).expanduser()
    if not target.meshes:
        return {}
    files = [p] if p.suffix.lower() in (".glb", ".gltf", ".vrm") else \
        (sorted(p.glob("*.glb")) + sorted(p.glob("*.gltf")) + sorted(p.glob("*.vrm")) if p.is_dir() else [])
    if len(files) != 1 or (p.is_dir() and (p / "neutral.obj").exists()):
        return {}
    truth = load_character(files[0], head=target.file_mesh.get("name"))
    mine = {m.name: m for m in target.meshes}
    return {m.name: m.blendshapes for m in truth.meshes
            if m.name in mine and len(m.neutral) == len(mine[m.name].neutral) and m.blendshapes}
