"""A PMX 2.0 writer for the tests (as PMX Editor lays a file out, kaitai-io's mmd_pmx.ksy being the
reference read): vertices of every weight-deform kind, textures, materials with both toon kinds,
bones with every optional block, and morphs of every type, so that a reader has to step over each."""
from __future__ import annotations

import struct

import numpy as np


def _text(s: str, utf8: bool) -> bytes:
    b = s.encode("utf-8" if utf8 else "utf-16-le")
    return struct.pack("<i", len(b)) + b


def write_pmx(path, vertices, triangles, vertex_morphs: dict, group_morphs: dict | None = None,
              utf8: bool = False, sizes: tuple[int, int, int, int, int, int] = (2, 1, 1, 2, 2, 1)) -> None:
    """``vertices`` (V, 3) and ``vertex_morphs`` {name: (V, 3) offsets} in MMD's own (left-handed)
    space (or [(name, offsets)], where a name may come twice); ``group_morphs`` {name: [(morph name, weight)]}; ``sizes``: the index sizes (vertex,
    texture, material, bone, morph, rigid body). Adds a bone morph, a UV morph and a material morph."""
    vs, ts, ms, bs, mos, rs = sizes
    fmt = {1: "b", 2: "h", 4: "i"}
    vfmt = {1: "B", 2: "H", 4: "i"}[vs]

    def ix(size, i):
        return struct.pack("<" + fmt[size], i)

    V = np.asarray(vertices, np.float32)
    out = [b"PMX ", struct.pack("<f", 2.0), bytes([8, int(utf8), 1, vs, ts, ms, bs, mos, rs])]
    out += [_text(t, utf8) for t in ("テスト頭", "test head", "", "")]
    out.append(struct.pack("<i", len(V)))
    for i, p in enumerate(V):
        out.append(struct.pack("<8f", *p, 0, 0, -1, i / len(V), 0.5) + struct.pack("<4f", 0, 0, 0, 0))  # 1 extra UV
        kind = i % 5
        out.append(bytes([kind]))
        if kind == 0:
            out.append(ix(bs, 0))
        elif kind == 1:
            out.append(ix(bs, 0) + ix(bs, 1) + struct.pack("<f", 0.5))
        elif kind in (2, 4):
            out.append(b"".join(ix(bs, j % 2) for j in range(4)) + struct.pack("<4f", 0.4, 0.3, 0.2, 0.1))
        else:
            out.append(ix(bs, 0) + ix(bs, 1) + struct.pack("<f", 0.5) + struct.pack("<9f", *range(9)))
        out.append(struct.pack("<f", 1.0))                         # edge scale
    T = np.asarray(triangles)
    out.append(struct.pack("<i", T.size) + b"".join(struct.pack("<" + vfmt, int(i)) for i in T.ravel()))
    out.append(struct.pack("<i", 2) + _text("face.png", utf8) + _text("toon.bmp", utf8))
    half = len(T) // 2
    out.append(struct.pack("<i", 2))
    for k, (name, n) in enumerate((("顔", half), ("目", len(T) - half))):
        out.append(_text(name, utf8) + _text(name, utf8) + struct.pack("<4f3ff3f", *([1.0] * 11)) + bytes([0x1F])
                   + struct.pack("<4ff", 0, 0, 0, 1, 1) + ix(ts, 0) + ix(ts, -1) + bytes([0]))
        out.append(bytes([1, 3]) if k == 0 else bytes([0]) + ix(ts, 1))   # a shared toon, then a texture one
        out.append(_text("memo", utf8) + struct.pack("<i", 3 * n))
    bones = [(0x0001 | 0x0002, {}), (0x0002 | 0x0100 | 0x0400 | 0x0800 | 0x2000 | 0x0020, {})]
    out.append(struct.pack("<i", len(bones)))
    for k, (flags, _) in enumerate(bones):
        out.append(_text(f"骨{k}", utf8) + _text(f"bone{k}", utf8) + struct.pack("<3f", 0, k, 0) + ix(bs, k - 1)
                   + struct.pack("<i", 0) + struct.pack("<H", flags))
        out.append(ix(bs, 1) if flags & 0x0001 else struct.pack("<3f", 0, 1, 0))
        if flags & 0x0300:
            out.append(ix(bs, 0) + struct.pack("<f", 0.5))
        if flags & 0x0400:
            out.append(struct.pack("<3f", 1, 0, 0))
        if flags & 0x0800:
            out.append(struct.pack("<6f", 1, 0, 0, 0, 0, 1))
        if flags & 0x2000:
            out.append(struct.pack("<i", 7))
        if flags & 0x0020:
            out.append(ix(bs, 0) + struct.pack("<if", 40, 0.1) + struct.pack("<i", 2)
                       + ix(bs, 0) + bytes([1]) + struct.pack("<6f", *range(6)) + ix(bs, 1) + bytes([0]))
    pairs = list(vertex_morphs.items()) if isinstance(vertex_morphs, dict) else list(vertex_morphs)
    names = [n for n, _ in pairs] + list(group_morphs or {}) + ["目玉", "uv", "照れ"]
    out.append(struct.pack("<i", len(names)))
    for name, d in pairs:
        d = np.asarray(d, np.float32)
        ids = np.nonzero(np.abs(d).max(1) > 0)[0]
        out.append(_text(name, utf8) + _text("", utf8) + bytes([1, 1]) + struct.pack("<i", len(ids)))
        out.append(b"".join(struct.pack("<" + vfmt, int(i)) + struct.pack("<3f", *d[i]) for i in ids))
    for name, parts in (group_morphs or {}).items():
        out.append(_text(name, utf8) + _text("", utf8) + bytes([4, 0]) + struct.pack("<i", len(parts)))
        out.append(b"".join(ix(mos, names.index(p)) + struct.pack("<f", w) for p, w in parts))
    out.append(_text("目玉", utf8) + _text("", utf8) + bytes([2, 2]) + struct.pack("<i", 1)
               + ix(bs, 1) + struct.pack("<7f", 0, 0, 0, 0, 0, 0, 1))                      # a bone morph
    out.append(_text("uv", utf8) + _text("", utf8) + bytes([4, 3]) + struct.pack("<i", 1)
               + struct.pack("<" + vfmt, 0) + struct.pack("<4f", 0.1, 0, 0, 0))           # a UV morph
    out.append(_text("照れ", utf8) + _text("", utf8) + bytes([4, 8]) + struct.pack("<i", 1)
               + ix(ms, -1) + bytes([1]) + struct.pack("<28f", *([0.0] * 28)))            # a material morph
    out.append(struct.pack("<i", 0) + struct.pack("<i", 0) + struct.pack("<i", 0))        # frames, bodies, joints
    with open(path, "wb") as f:
        f.write(b"".join(out))
