"""Wavefront OBJ: read and write without welding or reordering; polygons kept as given."""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError


@dataclass
class ObjMesh:
    """What an OBJ file holds that blendforge keeps.

    Attributes:
        vertices: (V, 3) float32, in file order.
        polygons: (F, K) int32, 0-based, -1 pads smaller polygons.
        texcoords: (T, 2) float32 or None.
        face_texcoords: (F, K) int32 or None.
        mtllib: the ``mtllib`` line's argument, or None.
        face_materials: the ``usemtl`` name in force at each face (None before any).
        groups: (name, first polygon) of each ``o`` / ``g`` line that starts a run of faces, in
            order: the file's objects (a head's skin, teeth, eyes ...).
    """

    vertices: np.ndarray
    polygons: np.ndarray
    texcoords: np.ndarray | None = None
    face_texcoords: np.ndarray | None = None
    mtllib: str | None = None
    groups: list = None
    face_materials: list = None


def _pad(rows: list[list[int]]) -> np.ndarray:
    k = max(len(r) for r in rows)
    out = np.full((len(rows), k), -1, dtype=np.int32)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


_V_LINE = re.compile(r"^v (.*)$", re.M)
_NOT_V = re.compile(r"\n(?!v )")
_MTLLIB = re.compile(r"^mtllib (.*)$", re.M)


def _v_rows(text: str) -> list[str]:
    """The text after ``v `` of every vertex line, in order: where they lie in one block (as
    writers put them) that block's lines, found without scanning the rest; else every such line."""
    n = text.count("\nv ") + text.startswith("v ")
    if not n:
        return []
    start = 0 if text.startswith("v ") else text.index("\nv ") + 1
    end = _NOT_V.search(text, start)
    rows = text[start:end.start() if end else len(text)].split("\n")
    if len(rows) != n or not rows[-1]:
        return _V_LINE.findall(text)
    return [r[2:] for r in rows]


def _vertices_fast(text: str) -> np.ndarray | None:
    """The ``v`` lines' first three numbers, parsed in C (numpy's loadtxt, which also checks that
    every line holds as many), or None where that fails: the line-at-a-time reader then says what
    is wrong."""
    rows = _v_rows(text)
    if not rows:
        return None
    try:
        V = np.loadtxt(rows, dtype=np.float64, ndmin=2)
    except ValueError:
        return None
    return V[:, :3].astype(np.float32) if V.shape == (len(rows), V.shape[1]) and V.shape[1] >= 3 else None


def read_obj(path, vertices_only: bool = False) -> ObjMesh:
    """Read an OBJ file.

    Args:
        path: the file.
        vertices_only: skip faces (for blendshape files whose topology is the neutral's).

    Returns:
        An :class:`ObjMesh`; vertices in file order, never welded.

    Raises:
        InputError: empty file, unparsable line, face index out of range.
    """
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror or e}") from None
    if "\t" in text:      # OBJ separates by any white space: "v\t0\t1\t2" is a vertex
        text = text.replace("\t", " ")
    if vertices_only:      # a blendshape file: its vertices only, without a Python loop over its lines
        V = _vertices_fast(text)
        if V is not None and np.isfinite(V).all():
            libs = _MTLLIB.findall(text) if "mtllib" in text else []
            return ObjMesh(V, np.zeros((0, 3), np.int32), mtllib=libs[-1].strip() if libs else None)
    vs: list[str] = []
    vts: list[str] = []
    faces: list[list[int]] = []
    ftex: list[list[int]] = []
    has_tex = True
    mtllib = None
    usemtl = None
    fmat: list[str | None] = []
    groups: list[tuple[str, int, str]] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if not line or line[0] == "#":
            continue
        tag, _, rest = line.partition(" ")
        if tag == "v":
            vs.append(rest)
        elif tag == "vt":
            vts.append(rest)
        elif tag == "f" and not vertices_only:
            corners = rest.split()
            if len(corners) < 3:
                raise InputError(path, f"line {lineno}: a face needs 3 corners, got '{line.strip()[:80]}'")
            try:
                fv, ft = [], []
                for c in corners:
                    parts = c.split("/")
                    i = int(parts[0])
                    fv.append(i - 1 if i > 0 else len(vs) + i)
                    if len(parts) > 1 and parts[1]:
                        j = int(parts[1])
                        ft.append(j - 1 if j > 0 else len(vts) + j)
            except ValueError:
                raise InputError(path, f"line {lineno}: cannot parse face '{line.strip()[:80]}'") from None
            if max(map(abs, fv)) >= 2**31 - 1 or (ft and max(map(abs, ft)) >= 2**31 - 1):
                raise InputError(path, f"line {lineno}: a face index is out of range ('{line.strip()[:80]}')")
            faces.append(fv)
            fmat.append(usemtl)
            if len(ft) == len(fv):
                ftex.append(ft)
            else:
                has_tex = False
        elif tag == "mtllib":
            mtllib = rest.strip()
        elif tag == "usemtl":
            usemtl = rest.strip() or None
        elif tag in ("o", "g") and rest.strip():
            if groups and groups[-1][1] == len(faces):
                if tag == "o" or groups[-1][2] == "g":  # an object's name wins over its first group's
                    groups[-1] = (rest.strip(), len(faces), tag)
            else:
                groups.append((rest.strip(), len(faces), tag))
    if not vs:
        raise InputError(path, "the file has no vertices (empty or not an OBJ)")
    try:
        V = np.array([r.split()[:3] for r in vs], dtype=np.float32)
    except ValueError:
        raise InputError(path, "a 'v' line does not hold three numbers") from None
    if V.ndim != 2 or V.shape[1] != 3:
        raise InputError(path, "a 'v' line does not hold three numbers")
    if not np.isfinite(V).all():
        bad = int(np.nonzero(~np.isfinite(V).all(1))[0][0])
        raise InputError(path, f"vertex {bad} has a NaN or infinite coordinate")
    if vertices_only:
        return ObjMesh(V, np.zeros((0, 3), np.int32), mtllib=mtllib)
    if not faces:
        raise InputError(path, "the file has vertices but no faces")
    P = _pad(faces)
    over = np.nonzero((P >= len(V)).any(1) | ((P < 0) & (P != -1)).any(1))[0]
    if len(over):
        f = int(over[0])
        raise InputError(path, f"face {f} references vertex {int(P[f].max()) + 1} but the file has "
                               f"{len(V)} vertices")
    T = FT = None
    if vts and has_tex and len(ftex) == len(faces):
        T = np.array([r.split()[:2] for r in vts], dtype=np.float32)
        FT = _pad(ftex)
        if (FT >= len(T)).any():
            T = FT = None  # broken UVs: keep the geometry, drop the UVs
    groups = [(n, f) for n, f, _ in groups if f < len(faces)]
    return ObjMesh(V, P, T, FT, mtllib, groups if len(groups) > 1 else [], fmat)


def _fmt_vertices(V: np.ndarray, tag: str) -> str:
    if not len(V):
        return ""
    row = f"{tag} " + " ".join(["%.7g"] * V.shape[1]) + "\n"
    return (row * len(V)) % tuple(V.ravel().tolist())       # one C-level format for the whole block


def _fmt_faces(P: np.ndarray, FT: np.ndarray | None) -> str:
    """``f`` lines for polygons P (F, K) (-1 pads), with ``v/vt`` corners where FT is given."""
    if not len(P):
        return ""
    valid = P >= 0
    if not valid.all():        # mixed polygon sizes: each row's corners first, in order, then runs of one size
        order = np.argsort(~valid, axis=1, kind="stable")
        P = np.take_along_axis(P, order, 1)
        FT = None if FT is None else np.take_along_axis(np.asarray(FT), order, 1)
        return "".join(_fmt_faces(P[a:b, :k], None if FT is None else FT[a:b, :k])
                       for a, b, k in _runs(valid.sum(1)))
    K = P.shape[1]
    if FT is None:
        return (("f" + " %d" * K + "\n") * len(P)) % tuple((P + 1).ravel().tolist())
    corners = np.stack([P + 1, np.asarray(FT) + 1], -1)    # (F, K, 2): v/vt
    return (("f" + " %d/%d" * K + "\n") * len(P)) % tuple(corners.ravel().tolist())


def _runs(counts: np.ndarray):
    """(start, end, value) of the runs of equal values in ``counts``."""
    edges = np.flatnonzero(np.diff(counts)) + 1
    starts = np.r_[0, edges]
    ends = np.r_[edges, len(counts)]
    return [(int(a), int(b), int(counts[a])) for a, b in zip(starts, ends)]


def _fmt_topology(polygons, texcoords=None, face_texcoords=None, groups=()) -> str:
    """The text after the ``v`` lines: the UVs, then the ``o`` lines and faces."""
    lines = []
    P = np.asarray(polygons)
    FT = None
    if texcoords is not None and face_texcoords is not None:
        lines.append(_fmt_vertices(np.asarray(texcoords), "vt"))
        FT = np.asarray(face_texcoords)
    cuts = sorted({int(f) for _, f in groups or ()} | {0, len(P)})
    names = {int(f): n for n, f in groups or ()}
    for a, b in zip(cuts[:-1], cuts[1:]):
        if a in names:
            lines.append(f"o {names[a]}\n")
        lines.append(_fmt_faces(P[a:b], None if FT is None else FT[a:b]))
    return "".join(lines)


def _fmt_header(header: str) -> str:
    return "".join(f"# {h}\n" for h in header.splitlines()) if header else ""


def format_obj(vertices, polygons, texcoords=None, face_texcoords=None, header: str = "", groups=()) -> str:
    """OBJ text for a mesh; polygons written as given (quads stay quads); ``groups`` (name,
    first polygon) put an ``o`` line before each object's faces."""
    return (_fmt_header(header) + _fmt_vertices(np.asarray(vertices), "v")
            + _fmt_topology(polygons, texcoords, face_texcoords, groups))


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_obj(path, vertices, polygons, texcoords=None, face_texcoords=None, header: str = "",
              groups=()) -> None:
    """Write an OBJ file atomically (a temporary file, then a rename).

    Args:
        path: the file.
        vertices: (V, 3).
        polygons: (F, K) int, 0-based, -1 pads.
        texcoords, face_texcoords: optional UVs, written as ``v/vt`` corners.
        header: comment lines at the top.
        groups: (name, first polygon) of the objects, as :func:`read_obj` gives them.
    """
    _write_text(Path(path), format_obj(vertices, polygons, texcoords, face_texcoords, header, groups))


def write_objs(files: dict, polygons, texcoords=None, face_texcoords=None, groups=()) -> None:
    """Write several OBJ files of one topology (a character's shapes), each as :func:`write_obj`
    would, the faces and UVs formatted once for all of them.

    Args:
        files: path -> (vertices (V, 3), header).
        polygons, texcoords, face_texcoords, groups: as :func:`write_obj`'s, shared by every file.
    """
    if not files:
        return
    tail = _fmt_topology(polygons, texcoords, face_texcoords, groups)
    for path, (vertices, header) in files.items():
        _write_text(Path(path), _fmt_header(header) + _fmt_vertices(np.asarray(vertices), "v") + tail)
