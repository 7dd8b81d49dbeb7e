"""Correspondence between a source and a target head from their landmarks.

landmarks (68-point multipie scheme, any subset) -> similarity -> thin-plate warp -> non-rigid ICP
of the source neutral onto the target surface. The classical backends (``wrap``,
``deformation_transfer``) build on it; the registration of a pair is cached for the process.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from framework import landmarks as lm
from framework.cache import content_key
from framework.character import Character
from framework.errors import InputError
from framework.geometry.operators import vertex_adjacency
from framework.geometry.registration import (Registration, face_normals, register_landmarks_nicp,
                                             vertex_normals)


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
                  max_distance: float = 0.05) -> Registration:
    """Register ``source``'s neutral onto ``target``'s (cached per pair and options).

    Only the landmark-carrying surfaces take part (see :func:`skin_faces`): ``reg.source_faces``
    lists the source triangles used, and target vertices of other parts are marked unmatched.
    """
    lm.subset(landmarks)  # a clear error for an unknown set, before any work
    key = (_key(source), _key(target), str(landmarks), tuple(stiffness), icp_iterations, max_distance)
    if key not in _CACHE:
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
        _CACHE.clear()  # one pair at a time is what a run needs; keep memory flat
        _CACHE[key] = reg
    return _CACHE[key]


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
