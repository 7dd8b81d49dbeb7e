"""MikuMikuDance models (.pmx 2.0 / 2.1): one mesh, its vertex morphs as shapes.

An MMD model is one vertex list for the whole figure (face, eyes, hair, body, clothes, each a
material's run of triangles) with morphs by name: vertex morphs (offsets of some vertices:
``まばたき`` the blink, ``あ`` the vowel A, ``笑い`` a smile), group morphs (weighted sums of other
morphs), and bone, UV and material morphs. The character is that whole mesh in the file's vertex
order; its vertex morphs, and its group morphs made of vertex morphs, are its shapes (ARKit names
are blendshapes, the others rig controllers, as for a GLB). Bone morphs (an eye or jaw turned by a
bone) and UV or material morphs move no vertex here and are left out, and the reader says so.

MMD is left-handed with Y up, its models facing -Z; positions are mirrored in z (x, y, -z), which
turns them right-handed and facing +Z, the triangles' order kept (a left-handed clockwise front
face is a right-handed counter-clockwise one). Positions stay in MMD's units (about 8 cm).
"""
from __future__ import annotations

import struct
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from .morphs import moving_vertices


class _Cursor:
    """Little-endian reads from the file's bytes; a read past the end is an InputError."""

    def __init__(self, data: bytes, path: Path):
        self.data, self.pos, self.path = data, 0, path

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise InputError(self.path, f"the file ends early (at byte {self.pos} of {len(self.data)}, "
                                        f"{n} more wanted): truncated or not PMX")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def array(self, dtype, count: int) -> np.ndarray:
        dt = np.dtype(dtype).newbyteorder("<")
        return np.frombuffer(self.take(dt.itemsize * count), dt)

    def u8(self) -> int:
        return self.take(1)[0]

    def i32(self) -> int:
        return struct.unpack("<i", self.take(4))[0]

    def count(self, what: str) -> int:
        n = self.i32()
        if n < 0 or n > len(self.data):
            raise InputError(self.path, f"its {what} count is {n}: damaged or not PMX")
        return n


#: MMD's left-handed space <-> the reader's right-handed one, facing +Z: z mirrored (its own inverse)
MIRROR = np.array([1.0, 1.0, -1.0], np.float32)

#: (signed, unsigned) dtypes of an index by its size in bytes; vertex indices of 1 and 2 bytes
#: are unsigned, every other index is signed (-1: none)
_INDEX = {1: ("i1", "u1"), 2: ("i2", "u2"), 4: ("i4", "i4")}


def read_pmx(path) -> dict:
    """The mesh and vertex morphs of a .pmx file.

    Returns:
        dict: ``name``, ``vertices`` (V, 3) float32 (mirrored to face +Z), ``triangles`` (T, 3)
        int32, ``uv`` (V, 2), ``morphs`` {name: (V, 3) float32 offsets} (vertex morphs and group
        morphs of them), ``skipped`` {name: why} for the morphs that move no vertex here,
        ``materials`` [(name, triangle count)], ``names`` every morph's name in order, ``first``
        {name: the index of the first morph so named, the one MMD finds}, ``twice`` the names given to
        more than one morph, ``layout``
        (the text encoding, the vertex index size, the byte offsets of the morph count and of the
        end of the morphs, and each morph's (start, end, type): what :func:`write_pmx_with_morphs`
        needs).

    Raises:
        InputError: not a PMX file, a version other than 2.x, or damaged.
    """
    path = Path(path)
    data = path.read_bytes()
    if len(data) == 0:
        raise InputError(path, "the file is empty")
    if data[:4] != b"PMX ":
        why = "an older PMD model: open it in PMX Editor and save it as .pmx" if data[:3] == b"Pmd" else \
            "it does not start with 'PMX '"
        raise InputError(path, f"not a PMX model ({why})")
    c = _Cursor(data, path)
    c.take(4)
    version = struct.unpack("<f", c.take(4))[0]
    if not 2.0 <= version < 3.0:
        raise InputError(path, f"PMX version {version:g}; only 2.0 and 2.1 are read")
    n_globals = c.u8()
    g = list(c.take(n_globals))
    if n_globals < 8:
        raise InputError(path, f"its header has {n_globals} settings, not 8: damaged")
    encoding, extra_uv, vsize, tsize, msize, bsize, morph_size, rsize = g[:8]
    for what, size in (("vertex", vsize), ("texture", tsize), ("material", msize), ("bone", bsize),
                       ("morph", morph_size), ("rigid body", rsize)):
        if size not in _INDEX:
            raise InputError(path, f"its {what} index size is {size} bytes (1, 2 or 4): damaged")
    if encoding not in (0, 1) or extra_uv > 4:
        raise InputError(path, f"its header says text encoding {encoding} and {extra_uv} extra UVs: damaged")
    codec = "utf-16-le" if encoding == 0 else "utf-8"

    def text() -> str:
        return c.take(c.count("text length")).decode(codec, errors="replace")

    def index(size: int, vertex: bool = False) -> int:
        return int(c.array(_INDEX[size][1 if vertex else 0], 1)[0])

    name = text()
    for _ in range(3):                          # English name, comment, English comment
        text()
    nv = c.count("vertex")
    V = np.empty((nv, 3), np.float32)
    UV = np.empty((nv, 2), np.float32)
    # a vertex: position, normal, uv, extra vec4s, a deform of its own kind and size, edge scale
    deform = {0: bsize, 1: 2 * bsize + 4, 2: 4 * bsize + 16, 3: 2 * bsize + 4 + 36, 4: 4 * bsize + 16}
    for i in range(nv):
        f = c.array("f4", 8)
        V[i], UV[i] = f[:3], f[6:8]
        c.take(16 * extra_uv)
        kind = c.u8()
        if kind not in deform:
            raise InputError(path, f"vertex {i} has weight deform type {kind} (0-4): damaged")
        c.take(deform[kind] + 4)
    ni = c.count("index")
    if ni % 3:
        raise InputError(path, f"{ni} triangle corners, not a multiple of 3: damaged")
    idx = c.array(_INDEX[vsize][1], ni).astype(np.int64)
    if ni and (idx.min() < 0 or idx.max() >= nv):
        raise InputError(path, f"a triangle uses vertex {int(idx.max())} of {nv}: damaged")
    T = idx.reshape(-1, 3).astype(np.int32)
    for _ in range(c.count("texture")):
        text()
    materials = []
    for _ in range(c.count("material")):
        mname = text()
        text()
        c.take(16 + 12 + 4 + 12 + 1 + 16 + 4 + 2 * tsize + 1)
        shared_toon = c.u8()
        c.take(1 if shared_toon else tsize)
        text()
        materials.append((mname, c.count("material corner") // 3))
    for _ in range(c.count("bone")):
        text()
        text()
        c.take(12 + bsize + 4)
        flags = struct.unpack("<H", c.take(2))[0]
        c.take(bsize if flags & 0x0001 else 12)
        if flags & 0x0300:
            c.take(bsize + 4)
        if flags & 0x0400:
            c.take(12)
        if flags & 0x0800:
            c.take(24)
        if flags & 0x2000:
            c.take(4)
        if flags & 0x0020:
            c.take(bsize + 4 + 4)
            for _ in range(c.count("IK link")):
                c.take(bsize)
                if c.u8():
                    c.take(24)
    morph_start = c.pos
    vertex_morphs: dict[int, np.ndarray] = {}          # by morph index: a group names its parts so
    groups: dict[int, list[tuple[int, float]]] = {}
    names: list[str] = []
    skipped: dict[str, str] = {}
    element = {2: bsize + 28, 3: vsize + 16, 4: vsize + 16, 5: vsize + 16, 6: vsize + 16, 7: vsize + 16,
               8: msize + 1 + 112, 10: rsize + 25}
    kinds = {2: "a bone morph (it turns bones)", 3: "a UV morph", 4: "a UV morph", 5: "a UV morph",
             6: "a UV morph", 7: "a UV morph", 8: "a material morph", 9: "a flip morph", 10: "an impulse morph"}
    records: list[tuple[int, int, int]] = []             # each morph's (start, end, type) in the file
    for k in range(c.count("morph")):
        at = c.pos
        mname = text() or f"morph{k}"
        text()
        c.u8()                                  # the panel it shows in
        kind = c.u8()
        n = c.count("morph element")
        names.append(mname)
        if kind == 1:
            rows = c.array([("i", _INDEX[vsize][1]), ("d", "<f4", 3)], n)
            ids = rows["i"].astype(np.int64)
            if n and (ids.min() < 0 or ids.max() >= nv):
                raise InputError(path, f"morph '{mname}' moves vertex {int(ids.max())} of {nv}: damaged")
            d = np.zeros((nv, 3), np.float32)
            np.add.at(d, ids, rows["d"].astype(np.float32))
            vertex_morphs[k] = d
        elif kind in (0, 9):
            rows = c.array([("i", _INDEX[morph_size][0]), ("w", "<f4")], n)
            if kind == 0:
                groups[k] = [(int(i), float(w)) for i, w in zip(rows["i"], rows["w"])]
            else:
                skipped[mname] = kinds[9]
        elif kind in element:
            c.take(element[kind] * n)
            skipped[mname] = kinds[kind]
        else:
            raise InputError(path, f"morph '{mname}' is of type {kind} (0-10): damaged")
        records.append((at, c.pos, kind))
    morph_end = c.pos
    morphs: dict[str, np.ndarray] = {}
    first = {}
    for k, mname in enumerate(names):
        first.setdefault(mname, k)
    twice = sorted(n for n in first if names.count(n) > 1)
    for k, mname in enumerate(names):
        if first[mname] != k:
            continue                                # a name given twice: the first is the one (as MMD looks it up)
        if k in vertex_morphs:
            morphs[mname] = vertex_morphs[k]
        elif k in groups:
            d, bad = np.zeros((nv, 3), np.float32), []
            for i, w in groups[k]:
                part = names[i] if 0 <= i < len(names) else None
                if i in vertex_morphs:
                    d += np.float32(w) * vertex_morphs[i]
                elif part is not None:
                    bad.append(part)
            if np.any(d):
                morphs[mname] = d
                if bad:
                    skipped[f"{mname} (in part)"] = f"a group morph whose {', '.join(bad)} move no vertex here"
            else:
                skipped[mname] = "a group morph of morphs that move no vertex here"
    return {"name": name, "vertices": V * MIRROR, "triangles": T, "uv": UV,
            "morphs": {n: d * MIRROR for n, d in morphs.items() if np.any(d)},
            "skipped": skipped, "materials": materials, "names": names, "first": first, "twice": twice,
            "layout": {"encoding": codec, "vertex_index": vsize, "morph_start": morph_start, "morph_end": morph_end,
                       "morph_records": records}}


def read_pmx_character(path):
    """A character from a .pmx: the whole model's mesh, its vertex (and group) morphs as shapes, the
    file's stem its name, the ``landmarks.json`` beside it used when there."""
    from ..character import Character
    from .character_io import read_landmarks, split_named_shapes

    path = Path(path)
    m = read_pmx(path)
    if not len(m["triangles"]):
        raise InputError(path, "the model has no triangles")
    if m["skipped"]:
        some = sorted(m["skipped"].items())
        warnings.warn(f"{path}: {len(some)} morphs move no vertex of the mesh and are left out: "
                      + "; ".join(f"{n} ({why})" for n, why in some[:8]) + (" ..." if len(some) > 8 else ""))
    if m["twice"]:
        warnings.warn(f"{path}: {len(m['twice'])} morph names are given to more than one morph; the first "
                      f"of each is used, as MMD does: " + ", ".join(m["twice"][:8]) + (" ..." if len(m["twice"]) > 8 else ""))
    V = m["vertices"]
    bs, rig = split_named_shapes(V, m["morphs"], str(path))
    lm_file = path.with_name("landmarks.json")
    lm = read_landmarks(lm_file, len(V)) if lm_file.exists() else None
    return Character(name=path.stem, neutral=V, polygons=m["triangles"], blendshapes=bs, rig=rig, landmarks=lm,
                     texcoords=m["uv"], face_texcoords=m["triangles"], source=str(path)).validate()


def write_pmx_with_morphs(source, path, offsets: dict[str, np.ndarray]) -> list[str]:
    """A copy of the .pmx ``source`` with ``offsets`` {name: (V, 3), in the reader's +Z-facing
    space} as vertex morphs (in the "other" panel, only the vertices that move), every byte of the
    file otherwise as it was: its morphs keep their indices, so its display frames and group morphs
    still point where they did. A vertex morph the file has under exactly that name is replaced in
    place (a rerun updates it); the others are appended, but for a shape the file has under another
    spelling (``eyeBlink_L``): that one is left as the artist made it, and none is added (two morphs
    meaning one ARKit shape would make the file ambiguous). Morphs of other names, and a morph of
    that name of another type (a group), are left as they were. Returns the names written."""
    import os

    source, path = Path(source), Path(path)
    m = read_pmx(source)
    lay, nv = m["layout"], len(m["vertices"])
    data = source.read_bytes()
    codec, vsize = lay["encoding"], lay["vertex_index"]

    def text(s: str) -> bytes:
        b = s.encode(codec)
        return struct.pack("<i", len(b)) + b

    from ..arkit import normalize_name

    spelled = {a for a in map(normalize_name, m["names"]) if a is not None} - set(m["names"])
    written, replaced, appended = [], {}, []
    for name, d in offsets.items():
        k = m["first"].get(name)
        if k is None and name in spelled:
            continue                                        # the model's eyeBlink_L: its own, and one is enough
        if k is not None and lay["morph_records"][k][2] != 1:
            continue                                        # a group (or bone ...) morph of that name
        d = np.asarray(d, np.float32) * MIRROR
        if d.shape != (nv, 3):
            raise ValueError(f"morph {name}: offsets {d.shape} for {nv} vertices")
        ids = moving_vertices(d)
        rows = np.zeros(len(ids), [("i", "<" + _INDEX[vsize][1]), ("d", "<f4", 3)])
        rows["i"], rows["d"] = ids, d[ids]
        record = text(name) + text(name) + bytes([4, 1]) + struct.pack("<i", len(ids)) + rows.tobytes()
        if k is None:
            appended.append(record)
        else:
            replaced[k] = record
        written.append(name)
    start, end = lay["morph_start"], lay["morph_end"]
    count = struct.unpack("<i", data[start:start + 4])[0]
    body, pos = [], start + 4
    for k, (a, b, _) in enumerate(lay["morph_records"]):
        if k in replaced:
            body += [data[pos:a], replaced[k]]
            pos = b
    body.append(data[pos:end])
    out = (data[:start] + struct.pack("<i", count + len(appended)) + b"".join(body) + b"".join(appended)
           + data[end:])
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(out)
    os.replace(tmp, path)
    return written
