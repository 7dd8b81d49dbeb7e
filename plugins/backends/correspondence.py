"""Correspondence between a source and a target head from their landmarks.

landmarks (68-point multipie scheme, any subset) -> similarity -> thin-plate warp -> non-rigid ICP
of the source neutral onto the target surface. The classical backends (``wrap``,
``deformation_transfer``) build on it; the registration of a pair is cached for the process, and
in the cache folder (:mod:`framework.cache`: a rerun on the same pair registers it from there).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from framework import landmarks as lm
from framework.cache import content_key
from framework.character import Character
from framework.errors import InputError
from framework.geometry.operators import vertex_adjacency
from framework.geometry.registration import (Registration, SurfaceMap, face_normals, register_landmarks_nicp,
                                             surface_map, vertex_normals)
from framework.interfaces import _character_key


_CACHE: dict[tuple, Registration] = {}


def _key(ch: Character) -> str:
    """What a registration depends on: the mesh and the landmarks (edited or detected ones too)."""
    lm_ids = np.asarray(ch.landmarks) if ch.landmarks is not None else np.zeros(0, np.int32)
    return content_key(np.asarray(ch.neutral), ch.triangles, lm_ids)


def landmark_ids(ch: Character, subset, role: str) -> np.ndarray:
    """The character's 68 landmark ids with those outside ``subset`` set to -1."""
    if ch.landmarks is None:
        raise InputError(ch.source or ch.name,
                         f"the {role} has no landmarks: add a landmarks.json "
                         f'({{"scheme": "multipie68", "vertices": [68 vertex ids, -1 where unknown]}})'
                         f" to the character folder")
    keep = lm.subset(subset)
    out = np.full(68, -1, np.int64)
    out[keep] = np.asarray(ch.landmarks)[keep]
    return out


def skin_faces(ch: Character) -> np.ndarray:
    """(T,) bool: triangles of the connected components that carry the face's landmarks.

    Eyeballs, teeth, tongue, eyelashes and other separate parts carry none: a registration onto
    them would glue eyelids to eyeballs, so they are left out (they stay still in the results).
    """
    from scipy.sparse.csgraph import connected_components

    T = ch.triangles
    _, label = connected_components(vertex_adjacency(T, ch.n_vertices), directed=False)
    lm = np.asarray(ch.landmarks)
    lm = lm[lm >= 0]
    counts = np.bincount(label[lm], minlength=label.max() + 1)
    keep = counts >= max(1, 0.2 * len(lm))
    return keep[label[T[:, 0]]]


def register_pair(source: Character, target: Character, landmarks="all",
                  stiffness=(3.0, 1.0, 0.3, 0.1), icp_iterations: int = 3,
                  max_distance: float = 0.05, motion: bool = False) -> Registration:
    """Register ``source``'s neutral onto ``target``'s (cached per pair and options).

    Only the landmark-carrying surfaces take part (see :func:`skin_faces`): ``reg.source_faces``
    lists the source triangles used, and target vertices of other parts are marked unmatched.
    ``motion``: then slide the registered source along the target's surface so that the source's
    motions match the target's rig or animation (:func:`motion_refined`), where they are its own.
    """
    lm.subset(landmarks)  # a clear error for an unknown set, before any work
    pair = (_key(source), _key(target))
    key = pair + (str(landmarks), tuple(stiffness), icp_iterations, max_distance)
    if key not in _CACHE:
        reg = _stored(("landmarks", *key),
                      lambda: _registered(source, target, landmarks, stiffness, icp_iterations, max_distance))
        for k in [k for k in _CACHE if k[:2] != pair]:  # one pair at a time is what a run needs
            del _CACHE[k]
        _CACHE[key] = reg
    if not motion:
        return _CACHE[key]
    # the same mesh with another rig (or animation) slides differently: its motions are in the key
    motions = [np.asarray(a) for a in list(target.rig.values()) + list(target.blendshapes.values())]
    if target.animation is not None:
        motions.append(np.asarray(target.animation))
    mkey = key + ("motion", content_key(*motions, *target.rig, *target.blendshapes))
    if mkey not in _CACHE:
        from .rig_regions import rig_atoms, screenable

        def slid():
            names, atoms, kind = rig_atoms(target, recover=False)
            return motion_refined(_CACHE[key], source, target, atoms, screen=screenable(names, kind, target))

        # on disk, the source's shapes too (the slide mixes them): the process's one source is not assumed
        _CACHE[mkey] = _stored(("motion", *key, *_character_key(source), *_character_key(target)), slid)
    return _CACHE[mkey]


#: the most bytes the cache folder keeps of registrations; the least recently used go first
CACHE_MAX_BYTES = 2**30


def _stored(parts: tuple, make) -> Registration:
    """``make()``'s registration, or the one the cache folder keeps under ``parts`` and the code
    (every module of blendforge): the same arrays, bit for bit."""
    import dataclasses

    from framework.cache import Cache, from_json_array, json_array
    from framework.interfaces import _code_version

    cache = Cache()
    if not cache.enabled:
        return make()
    k = "registration-" + content_key(*parts, _code_version(whole=True))
    got = cache.get(k)
    if got is not None:
        m = SurfaceMap(**{f.name: got[f"map_{f.name}"] for f in dataclasses.fields(SurfaceMap)})
        return Registration(got["registered"], float(got["scale"]), got["rotation"], got["translation"], m,
                            float(got["residual"]), from_json_array(got["report"]),
                            got["source_faces"] if "source_faces" in got else None,
                            got["target_skin"] if "target_skin" in got else None)
    reg = make()
    arrays = {f"map_{f.name}": getattr(reg.target_on_source, f.name) for f in dataclasses.fields(SurfaceMap)}
    arrays.update({n: getattr(reg, n) for n in ("source_faces", "target_skin") if getattr(reg, n) is not None})
    cache.put(k, compress=False, max_bytes=CACHE_MAX_BYTES, registered=reg.registered, scale=np.float64(reg.scale),
              rotation=reg.rotation, translation=reg.translation, residual=np.float64(reg.residual),
              report=json_array(reg.report), **arrays)
    return reg


def _registered(source: Character, target: Character, landmarks, stiffness, icp_iterations: int,
                max_distance: float) -> Registration:
    """The landmark registration of the pair's skins, its map repaired at the lips."""
    s_lm = landmark_ids(source, landmarks, "source")
    t_lm = landmark_ids(target, landmarks, "target")
    s_faces = np.nonzero(skin_faces(source))[0]
    t_skin = skin_faces(target)
    reg = register_landmarks_nicp(
        source.neutral, source.triangles[s_faces], s_lm,
        target.neutral, target.triangles[t_skin], t_lm,
        stiffness=tuple(stiffness), iterations=icp_iterations, max_distance=max_distance)
    # faces of the map are ids into the skin triangles: make them ids into source.triangles
    reg.target_on_source.face = s_faces[reg.target_on_source.face]
    on_skin = np.zeros(target.n_vertices, bool)
    on_skin[target.triangles[t_skin].ravel()] = True
    reg.target_on_source.valid &= on_skin
    reg.source_faces = s_faces
    reg.target_skin = on_skin
    reg.report["source_faces_used"] = float(len(s_faces) / len(source.triangles))
    reg.report["target_vertices_on_skin"] = float(on_skin.mean())
    _repair_map(reg, source, target)
    return reg


def _map_target(reg: Registration, source: Character, target: Character, X: np.ndarray,
                normals: np.ndarray):
    """Where each target vertex (its vertex ``normals``) lies on the source registered at ``X``,
    as the registration maps it."""
    m = surface_map(target.neutral, normals, X, source.triangles[reg.source_faces],
                    0.04 * target.diagonal, 0.0)
    m.face = reg.source_faces[m.face]
    m.valid &= reg.target_skin
    return m


def motion_refined(reg: Registration, source: Character, target: Character, atoms: np.ndarray,
                   rounds: int = 3, steps: int = 3, max_step: float = 0.005, stiffness: float = 1.0,
                   floor: float = 0.3, damping: float = 0.01, min_explained: float = 0.85,
                   screen: np.ndarray | None = None) -> Registration:
    """The registration slid along the target's surface until the source's motions match the
    target's own: the landmarks place each source point to about half an edge (a slide along
    the surface that the neutral's shape cannot see), and the target's rig controllers (or its
    animation's most different frames), ``atoms`` (J, V_t, 3), are mixes of its true motions.

    Each round mixes the wrapped source shapes into each atom (non-negative least squares on
    the Gram matrix: the recipes W, J x K), so every registered source vertex u predicts the
    atoms' motion there, p(u) = sum_k W_jk d_k(u) (3J values, at the recipes' sizes). Then
    ``steps`` Gauss-Newton steps per vertex (the atoms' gradient interpolated from the target's
    vertices) move it along the target's surface towards where the target's atoms move as p(u)
    says: each step at most ``max_step`` of the diagonal, weighted by how much it explains (against ``floor``: what has no evidence stays), smoothed by
    the registration's own Laplacian (``stiffness``), and put back on the surface. The round
    whose wrapped shapes explain the atoms best is kept (the start when none explains them
    better). Where the source's motions explain the atoms less than ``min_explained`` (another
    artist made the rig: its motions are not the source's, and matching them would slide the
    source off its features) nothing moves: the benchmark's heads whose rig is made of their
    own styled shapes start at 0.93-0.96 (all three synthetic sets), the MakeHuman head's artist
    rigs (ICT source) at 0.59-0.74 and the stylized heads with the MakeHuman head as source at
    0.52-0.69.

    The sizes are the recipes', not a scale fitted per vertex: a vertex's own best scale is
    smaller wherever it is misplaced, and the place where the atoms move as little as that scaled
    prediction lies farther out still, so a per-vertex scale stopped a slide's way back at 0.68 of
    it on a flat sheet (the recipes' sizes: 0.35) and left four of the benchmark's registrations
    0.57-0.77% of the diagonal off against 0.49-0.61% (both with per-triangle gradients).

    Everything that chooses is continuous in the positions: the gradient is interpolated from
    vertices, and the share explained counts every skin vertex where it maps (valid or not).
    With a per-triangle gradient and the valid vertices only, a difference of 1e-11 in the
    inputs (a character read back from Blender) grew into another slide (the rig explained 0.934
    against 0.940, shapes 0.2 apart on a 47-unit head).

    ``screen`` (J,) bool marks the atoms that may be left out as no expressions
    (:func:`~plugins.backends.rig_regions.not_expressions` among
    :func:`~plugins.backends.rig_regions.screenable`: a VRoid fang under the lip, which no source
    shape makes, would take the share below ``min_explained`` and keep the registration from
    sliding); None: none.

    ``reg.report``: ``motion/explained_start`` and ``motion/explained`` (the start's share and the
    kept one's), ``motion/min_explained``, ``motion/rounds`` kept, ``motion/slide`` (mean move
    of the source vertices, over the diagonal) and ``motion/left_out`` (how many atoms were left out).
    """
    import copy

    import igl
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from framework.geometry.registration import _normalized_laplacian, closest_points

    from .rig_regions import gram_nnls, not_expressions

    if not len(atoms) or reg.source_faces is None:
        return reg
    Fs = source.triangles[reg.source_faces]
    Ft = target.triangles[reg.target_skin[target.triangles].all(1)]
    V0 = target.neutral.astype(np.float64)
    diag = target.diagonal
    names = list(source.blendshapes)
    D = np.stack([source.blendshapes[n] - source.neutral for n in names]).astype(np.float64)
    D = reg.scale * D @ reg.rotation.T                                      # (K, V_s, 3) in target space

    def explained(m) -> tuple[float, np.ndarray]:
        # every skin vertex at the point it maps to, valid or not: a vertex whose closest point
        # faces sideways flips between the two with rounding, and the rounds are chosen by this
        Dt = m.apply(D, source.triangles)
        Dt[:, ~reg.target_skin] = 0.0
        W, share = gram_nnls(Dt, atoms)
        return float(share.mean()), W

    left_out = []
    if screen is not None and len(atoms) >= 4:
        Dt = reg.target_on_source.apply(D, source.triangles)
        Dt[:, ~reg.target_skin] = 0.0
        left_out = [j for j in not_expressions(gram_nnls(Dt, atoms)[1]) if screen[j]]
        del Dt
        atoms = np.delete(np.asarray(atoms), left_out, axis=0)
    J = len(atoms)
    Rv = np.asarray(atoms, np.float64).transpose(1, 0, 2).reshape(len(V0), 3 * J)
    # the atoms' gradient per vertex (the area-weighted mean of its triangles'), so that a point's
    # Jacobian is continuous across edges: a per-triangle one flips with the triangle a point on an
    # edge is found in, and rounding then decides where the slide goes
    GR = np.asarray(igl.grad(V0, Ft) @ Rv).reshape(3, len(Ft), 3 * J).transpose(1, 2, 0)  # (T, 3J, 3)
    area = 0.5 * igl.doublearea(V0, Ft)
    Gv = np.zeros((len(V0), 3 * J, 3))
    wv = np.zeros(len(V0))
    for k in range(3):
        np.add.at(Gv, Ft[:, k], GR * area[:, None, None])
        np.add.at(wv, Ft[:, k], area)
    Gv /= np.maximum(wv, 1e-300)[:, None, None]
    del GR
    used = np.unique(Fs.ravel())
    normals = vertex_normals(V0, target.triangles)
    LtL = _normalized_laplacian(reg.registered.astype(np.float64), Fs)
    LtL = (LtL.T @ LtL).tocsr()

    X = reg.registered.astype(np.float64)
    m0 = reg.target_on_source
    q0, W = explained(m0)
    history = [(q0, X, m0)]
    rep = {"motion/explained_start": q0, "motion/min_explained": float(min_explained),
           "motion/left_out": len(left_out)}
    if q0 >= min_explained:
        for _ in range(rounds):
            P = np.einsum("jk,kvc->vjc", W, D).reshape(len(X), 3 * J)[used]   # predicted atom motion
            for _ in range(steps):
                _, face, _, bary = closest_points(X[used], V0, Ft)
                r = np.einsum("nk,nkc->nc", bary, Rv[Ft[face]])
                r -= P                                                        # what the recipes leave
                tri = Ft[face]
                Jac = sum(bary[:, k, None, None] * Gv[tri[:, k]] for k in range(3))  # d(atoms)/d(position)
                JtJ = np.einsum("nka,nkb->nab", Jac, Jac)
                Jtr = np.einsum("nka,nk->na", Jac, r)
                tr = np.trace(JtJ, axis1=1, axis2=2)[:, None, None] / 3
                lam = (damping * tr + 1e-3 * tr.mean() + 1e-300) * np.eye(3)
                step = -np.linalg.solve(JtJ + lam, Jtr[..., None])[..., 0]
                size = np.linalg.norm(step, axis=1)
                step *= np.minimum(1.0, max_step * diag / np.maximum(size, 1e-300))[:, None]
                gain = np.maximum(-(2 * (Jtr * step).sum(1) + np.einsum("na,nab,nb->n", step, JtJ, step)), 0)
                w = np.zeros(len(X))
                w[used] = np.minimum(gain / max(float(np.percentile(gain, 95)), 1e-300), 1.0)
                goal = np.zeros_like(X)
                goal[used] = step
                X = X + spla.spsolve((sp.diags(w + floor) + stiffness * LtL).tocsc(), w[:, None] * goal)
                X[used] = closest_points(X[used], V0, Ft)[2]
            m = _map_target(reg, source, target, X, normals)
            q, W = explained(m)
            history.append((q, X.copy(), m))
    best = int(np.argmax([h[0] for h in history]))
    rep.update({"motion/explained": history[best][0], "motion/rounds": best,
                "motion/slide": float(np.linalg.norm(history[best][1] - history[0][1], axis=1)[used].mean() / diag)})
    out = copy.copy(reg)
    out.report = {**reg.report, **rep}
    if best:
        out.registered = history[best][1].astype(np.float32)
        out.target_on_source = history[best][2]
        _repair_map(out, source, target)
    return out


def _repair_map(reg: Registration, source: Character, target: Character) -> None:
    """Target vertices whose closest source point faces away (a lip touching the other lip) get
    the nearest registered source vertex whose normal agrees instead."""
    m = reg.target_on_source
    X = reg.registered.astype(np.float64)
    F = source.triangles
    skin = np.zeros(len(X), bool)
    skin[F[reg.source_faces].ravel()] = True
    tn = vertex_normals(target.neutral, target.triangles)
    fn = face_normals(X, F)[m.face]
    facing = (fn * tn).sum(1)
    diag = target.diagonal
    bad = np.nonzero((facing < 0.3) & (m.distance < 0.04 * diag) & m.valid)[0]
    if len(bad) == 0:
        return
    sn = vertex_normals(X, F)
    tree = cKDTree(X)
    k = min(16, len(X))
    d, nn = tree.query(target.neutral[bad], k=k)
    ok = ((sn[nn] * tn[bad][:, None]).sum(2) > 0.3) & skin[nn]
    first = np.argmax(ok, axis=1)
    has = ok[np.arange(len(bad)), first]
    # a face incident to the chosen vertex, with all weight on that vertex
    vf = np.full(len(X), -1, np.int64)
    fs = reg.source_faces
    vf[F[fs, 0]], vf[F[fs, 1]], vf[F[fs, 2]] = fs, fs, fs
    for b, f_i, h, row, dist in zip(bad, first, has, nn, d):
        if not h:
            continue
        v = row[f_i]
        face = vf[v]
        m.face[b] = face
        m.bary[b] = (F[face] == v).astype(np.float64)
        m.distance[b] = dist[f_i]
    reg.report["lip_repairs"] = int(has.sum())
