"""glTF 2.0 / GLB: read a mesh with morph targets, write a GLB with named ARKit morph targets."""
from __future__ import annotations

import base64
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .morphs import moving_vertices

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
              5126: np.float32}
#: the most elements one accessor may declare (a broken count fails before memory is taken)
MAX_ELEMENTS = 50_000_000
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
#: glTF extensions that store a mesh's vertices compressed; a file that *requires* one has no
#: uncompressed copy to read (where it only uses one, the accessors hold the plain data too)
COMPRESSED = frozenset({"KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression"})

#: Draco-compressed primitives are decoded where the DracoPy module is there (a dependency)
DRACO = "KHR_draco_mesh_compression"


def _dracopy():
    try:
        import DracoPy
    except ImportError:
        return None
    return DracoPy


def _draco_primitive(gltf, rd, prim, path: Path, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None] | None:
    """(positions (V, 3), triangle corners (3T,), TEXCOORD_0 (V, 2) or None) of a primitive whose
    KHR_draco_mesh_compression data the file requires, decoded by DracoPy; None for a plain one. Its
    morph targets stay plain accessors, in the decoded vertex order (Draco's sequential coding, which
    encoders use for meshes with morph targets, keeps it)."""
    ext = (prim.extensions or {}).get(DRACO)
    if ext is None or DRACO not in (gltf.extensionsRequired or []):
        return None
    try:
        bv = gltf.bufferViews[ext["bufferView"]]
        start = bv.byteOffset or 0
        raw = rd.buffer(bv.buffer)[start:start + bv.byteLength]
        m = _dracopy().decode(bytes(raw))
    except InputError:
        raise
    except Exception as e:                          # DracoPy raises its own kinds on damaged data
        raise InputError(path, f"{where}its Draco-compressed data cannot be decoded ({type(e).__name__}: {e})") from None
    ids = ext.get("attributes") or {}

    def attribute(name: str, width: int):
        a = m.get_attribute_by_unique_id(int(ids[name])) if name in ids else None
        if a is None:
            return None
        d = np.asarray(a["data"])
        return d.reshape(-1, width).astype(np.float32) if d.size and d.dtype.kind == "f" else None

    P = attribute("POSITION", 3)
    if P is None:
        P = np.asarray(m.points, np.float32).reshape(-1, 3)
    return P, np.asarray(m.faces, np.int64).ravel(), attribute("TEXCOORD_0", 2)


@dataclass
class GltfMesh:
    """The mesh of a glTF file, primitives concatenated in order, in world space.

    ``read_gltf`` returns the head's mesh with the file's other meshes in ``others`` (each a
    GltfMesh of its own, ``others`` empty).

    Attributes:
        vertices: (V, 3) float32 positions with the node's world transform applied.
        triangles: (T, 3) int32.
        target_names: one name per morph target ("target_<k>" where the file has none).
        target_deltas: (K, V, 3) float32 position offsets, in world space.
        animation: (N, K) float32 morph weights and times (N,), or None.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    target_names: list[str] = field(default_factory=list)
    target_deltas: np.ndarray | None = None
    weights_times: np.ndarray | None = None
    weights: np.ndarray | None = None
    name: str = ""
    index: int = 0
    matrix: np.ndarray | None = None
    primitive_sizes: list[int] = field(default_factory=list)
    others: list["GltfMesh"] = field(default_factory=list)
    uv: np.ndarray | None = None                 # (V, 2) TEXCOORD_0, v up (OBJ's convention)
    primitive_materials: list = field(default_factory=list)   # material index per primitive (or None)
    triangle_materials: np.ndarray | None = None  # (T,) material index per triangle, -1 none
    materials: list = field(default_factory=list)  # the file's materials (framework.appearance.Material)


def uri_file(folder: Path, uri: str) -> Path:
    """The file a glTF's relative URI names in ``folder``. URIs are percent-encoded (``my%20head.bin``
    for ``my head.bin``; Blender's exporter writes its texture paths so); a file named literally so,
    where one exists, wins."""
    from urllib.parse import unquote

    f = folder / uri
    if not f.exists() and (folder / unquote(uri)).exists():
        return folder / unquote(uri)
    return f


class _Reader:
    def __init__(self, gltf, path: Path):
        self.gltf, self.path = gltf, path
        self._buffers: dict[int, bytes] = {}

    def buffer(self, i: int) -> bytes:
        if i not in self._buffers:
            buf = self.gltf.buffers[i]
            if buf.uri is None:
                data = self.gltf.binary_blob()
                if data is None:
                    raise InputError(self.path, f"buffer {i} has no uri and the file has no binary chunk")
            elif not isinstance(buf.uri, str):
                raise InputError(self.path, f"buffer {i} has uri {buf.uri!r}, not a string")
            elif buf.uri.startswith("data:"):
                try:
                    data = base64.b64decode(buf.uri.split(",", 1)[1], validate=False)
                except (IndexError, ValueError) as e:
                    raise InputError(self.path, f"buffer {i}: its data: URI is not base64 ({e})") from None
            else:
                f = uri_file(self.path.parent, buf.uri)
                try:
                    data = f.read_bytes()
                except OSError:
                    raise InputError(self.path, f"buffer {i} refers to '{buf.uri:.80}', which is missing "
                                                f"or unreadable") from None
            self._buffers[i] = bytes(data)
        return self._buffers[i]

    def _view(self, view_index, byte_offset, count, dtype, ncomp):
        views = self.gltf.bufferViews or []
        if not isinstance(view_index, int) or not 0 <= view_index < len(views):
            raise InputError(self.path, f"bufferView {view_index!r} does not exist (the file has {len(views)})")
        view = views[view_index]
        if not isinstance(view.buffer, int) or not 0 <= view.buffer < len(self.gltf.buffers or []):
            raise InputError(self.path, f"bufferView {view_index} refers to buffer {view.buffer!r}, which does not exist")
        for what, v in (("byteOffset", view.byteOffset), ("byteStride", view.byteStride),
                        ("accessor byteOffset", byte_offset), ("byteLength", view.byteLength)):
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise InputError(self.path, f"bufferView {view_index}: {what} {v!r} is not a byte count")
        if not isinstance(count, int) or count < 0:
            raise InputError(self.path, f"bufferView {view_index}: count {count!r} is not a count")
        data = self.buffer(view.buffer)
        start = (view.byteOffset or 0) + (byte_offset or 0)
        item = np.dtype(dtype).itemsize * ncomp
        stride = view.byteStride or item
        if count == 0:
            return np.zeros((0, ncomp), dtype)
        need = start + stride * (count - 1) + item
        end = (view.byteOffset or 0) + (view.byteLength if view.byteLength is not None else len(data))
        if need > len(data):
            raise InputError(self.path, f"an accessor reads past the end of buffer {view.buffer} "
                                        f"({need:,} bytes needed, {len(data):,} there)")
        if need > end:
            raise InputError(self.path, f"an accessor reads past the end of bufferView {view_index}")
        raw = np.frombuffer(data, dtype=np.uint8, count=need - start, offset=start)
        if stride == item:
            return raw.view(dtype).reshape(count, ncomp).copy()
        rows = np.lib.stride_tricks.as_strided(raw, shape=(count, item), strides=(stride, 1))
        return rows.copy().view(dtype).reshape(count, ncomp)

    def accessor(self, index: int, type_: str | None = None) -> np.ndarray:
        accessors = self.gltf.accessors or []
        if not isinstance(index, int) or not 0 <= index < len(accessors):
            raise InputError(self.path, f"accessor {index!r} does not exist (the file has {len(accessors)})")
        acc = accessors[index]
        dtype = _COMPONENT.get(acc.componentType)
        if dtype is None:
            raise InputError(self.path, f"accessor {index} has unknown componentType {acc.componentType}")
        if acc.type not in _NCOMP or (type_ is not None and acc.type != type_):
            raise InputError(self.path, f"accessor {index} has type {acc.type!r}, expected {type_ or 'a glTF type'}")
        ncomp = _NCOMP[acc.type]
        if not isinstance(acc.count, int) or not 0 <= acc.count <= MAX_ELEMENTS:
            raise InputError(self.path, f"accessor {index} declares {acc.count!r} elements "
                                        f"(at most {MAX_ELEMENTS:,} are read)")
        if acc.bufferView is None:
            out = np.zeros((acc.count, ncomp), dtype)
        else:
            out = self._view(acc.bufferView, acc.byteOffset, acc.count, dtype, ncomp)
        if acc.normalized and dtype != np.float32:  # glTF: c / max, and signed values at least -1
            out = np.maximum(out.astype(np.float32) / np.iinfo(dtype).max, -1.0)
        if acc.sparse is not None and acc.sparse.count:
            sp = acc.sparse
            idx = self._view(sp.indices.bufferView, sp.indices.byteOffset, sp.count,
                             _COMPONENT[sp.indices.componentType], 1)[:, 0]
            vals = self._view(sp.values.bufferView, sp.values.byteOffset, sp.count, dtype, ncomp)
            idx = idx.astype(np.int64)
            if len(idx) and (idx.min() < 0 or idx.max() >= len(out)):
                raise InputError(self.path, f"accessor {index}: a sparse index ({int(idx.max())}) lies "
                                            f"past its {len(out)} elements")
            out = out.copy()
            out[idx] = vals
        return out


def _node_matrix(node) -> np.ndarray:
    if node.matrix is not None and len(node.matrix) == 16:
        return np.array(node.matrix, dtype=np.float64).reshape(4, 4).T  # column-major in glTF
    M = np.eye(4)
    if node.scale is not None:
        M = np.diag(list(node.scale) + [1.0]) @ M
    if node.rotation is not None:
        x, y, z, w = node.rotation
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        Rm = np.eye(4)
        Rm[:3, :3] = R
        M = Rm @ M
    if node.translation is not None:
        T = np.eye(4)
        T[:3, 3] = node.translation
        M = T @ M
    return M


def _mesh_world_matrix(gltf, mesh_index: int) -> np.ndarray:
    parent = {c: i for i, n in enumerate(gltf.nodes) for c in (n.children or [])}
    for i, n in enumerate(gltf.nodes):
        if n.mesh == mesh_index:
            M = _node_matrix(n)
            j, seen = i, {i}
            while j in parent:
                j = parent[j]
                if j in seen:
                    raise ValueError(f"node {j} is its own ancestor (a cycle in 'children')")
                seen.add(j)
                M = _node_matrix(gltf.nodes[j]) @ M
            return M
    return np.eye(4)


def read_gltf(path, head: str | None = None) -> GltfMesh:
    """Read the head mesh of a .glb / .gltf with its morph targets, and the file's other meshes.

    Several primitives are concatenated in order; the node's world transform is applied;
    sparse accessors are honoured; target names come from ``extras.targetNames`` on the mesh or
    its first primitive. The head is, among the meshes with morph targets (else all), the one
    named like a head or face (``Wolf3D_Head``, ``Face``), else the one with the most vertices;
    ``head`` names it instead.

    Raises:
        InputError: unreadable file, no mesh, non-triangle primitives, inconsistent targets.
    """
    import pygltflib

    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    if path.stat().st_size == 0:
        raise InputError(path, "the file is empty")
    try:
        gltf = _load(path)
    except Exception as e:  # pygltflib raises many kinds on a broken file
        why = f"{type(e).__name__}: {e}" if isinstance(e, (ValueError, OSError)) else \
            "its GLB header or JSON chunk is damaged"
        raise InputError(path, f"not a readable glTF/GLB file ({why})") from None
    if gltf is None or not gltf.meshes:
        raise InputError(path, "the file holds no mesh")
    required = [e for e in gltf.extensionsRequired or [] if e in COMPRESSED]
    if DRACO in required and _dracopy() is not None:
        required.remove(DRACO)                          # decoded by DracoPy (:func:`_draco_primitive`)
    if required:
        hint = " (Blender's glTF import reads Draco: export it with Compression off; or pip install DracoPy)" \
            if DRACO in required else ""
        raise InputError(path, f"its meshes are compressed ({', '.join(required)}), which blendforge does "
                               f"not decode; save it again without mesh compression{hint}")
    try:
        return _read_meshes(gltf, path, head)
    except InputError:
        raise
    except (TypeError, ValueError, IndexError, KeyError, AttributeError, OverflowError) as e:
        # a field of the wrong kind somewhere the checks above do not look: still the file's fault
        raise InputError(path, f"malformed glTF ({type(e).__name__}: {e})") from None


#: binary glTF files: .glb, and VRM avatars (VRoid), which are GLB with VRM extensions
BINARY_SUFFIXES = (".glb", ".vrm")


def _load(path: Path):
    import pygltflib

    if path.suffix.lower() in BINARY_SUFFIXES:
        return pygltflib.GLTF2.load_binary(str(path))
    return pygltflib.GLTF2().load(str(path))


def mesh_names(gltf) -> list[str]:
    """A unique name per mesh of the file (its own, else its node's, else ``mesh<k>``)."""
    node_name = {n.mesh: n.name for n in gltf.nodes or [] if n.mesh is not None and n.name}
    out, seen = [], set()
    for i, m in enumerate(gltf.meshes):
        base = m.name or node_name.get(i) or f"mesh{i}"
        name, k = base, 1
        while name in seen:
            k += 1
            name = f"{base}.{k}"
        seen.add(name)
        out.append(name)
    return out


def _n_verts(gltf, m) -> int:
    return sum(gltf.accessors[p.attributes.POSITION].count for p in m.primitives
               if p.attributes is not None and p.attributes.POSITION is not None)


def _read_meshes(gltf, path: Path, head: str | None) -> GltfMesh:
    import re

    names = mesh_names(gltf)
    if head is not None:
        if head not in names:
            raise InputError(path, f"has no mesh '{head}' (meshes: {', '.join(names)})")
        mi = names.index(head)
    else:
        with_targets = [i for i, m in enumerate(gltf.meshes) if any(p.targets for p in m.primitives)]
        pool = with_targets or list(range(len(gltf.meshes)))
        named = [i for i in pool if re.search(r"head|face", names[i], re.I)]
        # not an eye or a tooth: the biggest (of those named like a head, where some are)
        mi = max(named or pool, key=lambda i: _n_verts(gltf, gltf.meshes[i]))
    rd = _Reader(gltf, path)
    out = _read_mesh(gltf, rd, mi, path)
    out.name = names[mi]
    for i in range(len(gltf.meshes)):
        if i != mi and _n_verts(gltf, gltf.meshes[i]) > 0:
            try:
                other = _read_mesh(gltf, rd, i, path)
            except InputError as e:  # points, lines: not a part of the face; say which and go on
                if "only triangles" in e.problem or "no POSITION" in e.problem:
                    continue
                raise
            other.name = names[i]
            out.others.append(other)
    if any(m is not None for g in [out] + out.others for m in g.primitive_materials):
        out.materials = _materials(gltf, rd, path)
    return out


def _materials(gltf, rd: _Reader, path: Path) -> list:
    """The file's materials: base colour factor and base-colour texture (decoded image)."""
    from ..appearance import Material, load_image

    images: dict[int, np.ndarray | None] = {}

    def image(ti):
        textures = gltf.textures or []
        if not isinstance(ti, int) or not 0 <= ti < len(textures) or textures[ti].source is None:
            return None
        si = textures[ti].source
        if si not in images:
            im = (gltf.images or [])[si] if 0 <= si < len(gltf.images or []) else None
            data = None
            if im is not None and im.bufferView is not None:
                data = rd._view(im.bufferView, 0, (gltf.bufferViews[im.bufferView].byteLength or 0),
                                np.uint8, 1).tobytes()
            elif im is not None and isinstance(im.uri, str) and im.uri.startswith("data:"):
                data = base64.b64decode(im.uri.split(",", 1)[1], validate=False)
            elif im is not None and isinstance(im.uri, str):
                f = uri_file(path.parent, im.uri)
                try:
                    data = f.read_bytes()
                except OSError:
                    raise InputError(path, f"image {si} refers to '{im.uri:.80}', which is missing or "
                                           f"unreadable") from None
            images[si] = load_image(data, f"{path} (image {si})") if data else None
        return images[si]

    out = []
    for k, m in enumerate(gltf.materials or []):
        pbr = m.pbrMetallicRoughness
        factor = np.ones(4, np.float32)
        tex = None
        if pbr is not None:
            if pbr.baseColorFactor is not None and len(pbr.baseColorFactor) >= 3:
                factor[:len(pbr.baseColorFactor)] = np.asarray(pbr.baseColorFactor, np.float32)[:4]
            if pbr.baseColorTexture is not None:
                tex = image(pbr.baseColorTexture.index)
        out.append(Material(m.name or f"material{k}", np.clip(factor[:3], 0, 1), tex))
    return out


def _target_names(mesh) -> list[str] | None:
    """A mesh's morph target names (``extras.targetNames`` on it or its first primitive)."""
    for extras in (mesh.extras, mesh.primitives[0].extras):
        if isinstance(extras, dict) and extras.get("targetNames"):
            return [str(n) for n in extras["targetNames"]]
    return None


def _save_glb(gltf, path) -> None:
    """Write ``gltf`` as a GLB atomically (a temporary file, then a rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    gltf.save_binary(str(tmp))
    os.replace(tmp, path)


def strip_or_fan(idx: np.ndarray, mode: int) -> np.ndarray:
    """A TRIANGLE_STRIP (mode 5) or TRIANGLE_FAN (6)'s indices as a triangle list (flat), as glTF
    defines them: strip triangle i is (p_i, p_i+1+i%2, p_i+2-i%2), fan triangle i (p_i+1, p_i+2, p_0);
    the zero-area triangles that join a strip's runs are dropped."""
    n = len(idx) - 2
    if n <= 0:
        return idx[:0]
    i = np.arange(n)
    if mode == 5:
        T = np.stack([idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]], 1)
    else:
        T = np.stack([idx[i + 1], idx[i + 2], np.full(n, idx[0])], 1)
    keep = (T[:, 0] != T[:, 1]) & (T[:, 1] != T[:, 2]) & (T[:, 0] != T[:, 2])
    return T[keep].ravel()


def _read_mesh(gltf, rd, mi: int, path: Path) -> GltfMesh:
    mesh = gltf.meshes[mi]
    where = f"mesh {mi}{f' ({mesh.name})' if mesh.name else ''}: " if len(gltf.meshes) > 1 else ""
    verts, tris, deltas, uvs, mats = [], [], [], [], []
    n_targets = None
    offset = 0
    for pi, prim in enumerate(mesh.primitives):
        mode = 4 if prim.mode is None else prim.mode
        if mode not in (4, 5, 6):
            raise InputError(path, f"{where}primitive {pi} has mode {prim.mode}; only triangles (4), triangle "
                                   f"strips (5) and fans (6) are read")
        if prim.attributes.POSITION is None:
            raise InputError(path, f"{where}primitive {pi} has no POSITION")
        draco = _draco_primitive(gltf, rd, prim, path, f"{where}primitive {pi}: ")
        if draco is not None:
            P, idx, draco_uv = draco
            mode = 4                                    # Draco holds triangles
        else:
            P = rd.accessor(prim.attributes.POSITION, "VEC3").astype(np.float32)
            idx = np.arange(len(P))
            if prim.indices is not None:
                I = rd.accessor(prim.indices, "SCALAR")
                if I.dtype.kind not in "iu":
                    raise InputError(path, f"{where}primitive {pi}: indices are {I.dtype}, not integers")
                idx = I[:, 0].astype(np.int64)
        if mode == 4 and len(idx) % 3:
            raise InputError(path, f"{where}primitive {pi} has {len(idx)} indices, not a multiple of 3")
        if len(idx) and (idx.max() >= len(P) or idx.min() < 0):
            raise InputError(path, f"{where}primitive {pi}: index {int(idx.max())} but {len(P)} vertices")
        if mode != 4:
            idx = strip_or_fan(idx, mode)
        targets = prim.targets or []
        if n_targets is None:
            n_targets = len(targets)
        elif len(targets) != n_targets:
            raise InputError(path, f"{where}primitive {pi} has {len(targets)} morph targets, primitive 0 "
                                   f"has {n_targets}")
        D = np.zeros((len(targets), len(P), 3), np.float32)
        for k, t in enumerate(targets):
            a = t.get("POSITION") if isinstance(t, dict) else getattr(t, "POSITION", None)
            if a is not None:
                T = rd.accessor(a, "VEC3")
                if len(T) != len(P):
                    raise InputError(path, f"{where}primitive {pi}: morph target {k} has {len(T)} offsets for "
                                           f"{len(P)} vertices")
                D[k] = T
        verts.append(P)
        uv = None
        if draco is not None:
            uv = draco_uv
        elif getattr(prim.attributes, "TEXCOORD_0", None) is not None:
            uv = rd.accessor(prim.attributes.TEXCOORD_0, "VEC2").astype(np.float32)
        uv = uv if uv is not None and len(uv) == len(P) and np.isfinite(uv).all() else None
        uvs.append(uv)
        mats.append(prim.material if isinstance(prim.material, int) else None)
        tris.append(idx.reshape(-1, 3) + offset)
        deltas.append(D)
        offset += len(P)
    V = np.concatenate(verts)
    D = np.concatenate(deltas, axis=1)
    M = _mesh_world_matrix(gltf, mi)
    V = (V.astype(np.float64) @ M[:3, :3].T + M[:3, 3]).astype(np.float32)
    D = (D.astype(np.float64) @ M[:3, :3].T).astype(np.float32)
    names = _target_names(mesh)
    if names is None:
        names = [f"target_{k}" for k in range(len(D))]
    if len(names) != len(D):
        raise InputError(path, f"{where}extras.targetNames lists {len(names)} names for {len(D)} morph targets")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(path, f"{where}duplicate morph target names: {', '.join(dup)}")
    if not np.isfinite(V).all() or not np.isfinite(D).all():
        raise InputError(path, f"{where}positions or morph targets hold NaN or infinite values")
    out = GltfMesh(V, np.concatenate(tris).astype(np.int32), names, D, index=mi, matrix=M,
                   primitive_sizes=[len(v) for v in verts], primitive_materials=mats,
                   triangle_materials=np.repeat(np.array([-1 if m is None else m for m in mats], np.int32),
                                                [len(t) for t in tris]))
    if any(u is not None for u in uvs):
        out.uv = np.concatenate([np.zeros((len(v), 2), np.float32) if u is None else u for u, v in zip(uvs, verts)])
        out.uv[:, 1] = 1.0 - out.uv[:, 1]
    # first animation that drives this mesh's weights
    for anim in gltf.animations or []:
        for ch in anim.channels:
            if ch.target.path == "weights" and gltf.nodes[ch.target.node].mesh == mi:
                s = anim.samplers[ch.sampler]
                times = rd.accessor(s.input)[:, 0].astype(np.float32)
                w = rd.accessor(s.output).astype(np.float32).reshape(len(times), -1)
                if w.shape[1] == len(names):
                    out.weights_times, out.weights = times, w
                break
        if out.weights is not None:
            break
    return out


def _view_adder(blob: bytearray, views: list):
    """``put(data, target=None) -> index``: a buffer view of ``data`` appended to ``blob`` (4-byte
    aligned, as glTF asks of float data) and to ``views``, for the GLB writers."""
    import pygltflib as g

    def put(data: bytes, target=None) -> int:
        blob.extend(b"\0" * ((-len(blob)) % 4))
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        return len(views) - 1

    return put


def morph_accessor(offsets: np.ndarray, put):
    """The accessor of a morph target's offsets (V, 3), stored as small as glTF allows, losslessly:
    a target that moves nothing has no data (an accessor without a buffer view is zeros); one that
    moves few vertices (a face's shape on a whole body's mesh, a blink on the teeth) is sparse, the
    moving vertices' ids and offsets only, where that is smaller; others are dense.

    ``put(data: bytes, target) -> int`` appends a buffer view holding ``data`` and returns its index.
    The accessor carries the min / max that glTF asks of POSITION, over all V values.
    """
    import pygltflib as g

    d = np.ascontiguousarray(offsets, np.float32).reshape(-1, 3)
    acc = g.Accessor(componentType=g.FLOAT, count=len(d), type=g.VEC3, byteOffset=None,
                     min=d.min(0).astype(float).tolist() if len(d) else [0.0] * 3,
                     max=d.max(0).astype(float).tolist() if len(d) else [0.0] * 3)
    moving = moving_vertices(d)
    small = len(d) <= 65536
    if len(moving) * ((2 if small else 4) + 12) >= d.nbytes:
        acc.bufferView, acc.byteOffset = put(d.tobytes(), g.ARRAY_BUFFER), 0
    elif len(moving):
        ids = moving.astype(np.uint16 if small else np.uint32)
        acc.sparse = g.Sparse(count=len(ids),
                              indices=g.AccessorSparseIndices(bufferView=put(ids.tobytes(), None),
                                                      componentType=g.UNSIGNED_SHORT if small else g.UNSIGNED_INT),
                              values=g.AccessorSparseValues(bufferView=put(d[moving].tobytes(), None)))
    return acc


def write_glb(path, vertices, triangles, targets: dict[str, np.ndarray] | None = None,
              weights: np.ndarray | None = None, fps: float = 30.0, name: str = "head",
              times: np.ndarray | None = None, meshes=()) -> None:
    """Write a GLB: the neutral, one morph target per named shape, optionally a weight animation.

    Args:
        path: the .glb file (written atomically).
        vertices: (V, 3) neutral positions.
        triangles: (T, 3) vertex ids.
        targets: name -> (V, 3) offsets from the neutral (morph target deltas), in order.
        weights: (N, K) morph weights over time, K = len(targets); keyed at ``fps``.
        fps: frames per second of ``weights``.
        name: the mesh and node name.
        times: (N,) key times in seconds (instead of ``fps``), increasing.
        meshes: more meshes, each (name, vertices, triangles, targets) as above, each on a node
            of its own (a head's teeth, eyes ...).
    """
    import pygltflib as g

    targets = targets or {}
    names = list(targets)
    V = np.ascontiguousarray(vertices, dtype=np.float32)
    T = np.ascontiguousarray(triangles, dtype=np.uint32)
    blob = bytearray()
    views, accessors = [], []
    put = _view_adder(blob, views)

    def add(arr: np.ndarray, ctype: int, atype: str, target=None, minmax=False) -> int:
        acc = g.Accessor(bufferView=put(np.ascontiguousarray(arr).tobytes(), target), componentType=ctype,
                         count=int(arr.shape[0]), type=atype)
        if minmax:
            a2 = arr.reshape(arr.shape[0], -1)
            acc.min = a2.min(0).astype(float).tolist()
            acc.max = a2.max(0).astype(float).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    gmeshes = []
    for mname, mV, mT, mtargets in [(name, V, T, targets)] + list(meshes):
        mV = np.ascontiguousarray(mV, dtype=np.float32)
        mT = np.ascontiguousarray(mT, dtype=np.uint32)
        pos = add(mV, g.FLOAT, g.VEC3, g.ARRAY_BUFFER, minmax=True)
        ind = add(mT.reshape(-1), g.UNSIGNED_INT, g.SCALAR, g.ELEMENT_ARRAY_BUFFER, minmax=True)
        tgts, mnames = [], list(mtargets or {})
        for n in mnames:
            d = np.ascontiguousarray(mtargets[n], dtype=np.float32)
            if d.shape != mV.shape:
                raise ValueError(f"morph target '{n}' of '{mname}' has shape {d.shape}, the neutral {mV.shape}")
            accessors.append(morph_accessor(d, put))
            tgts.append({"POSITION": len(accessors) - 1})
        prim = g.Primitive(attributes=g.Attributes(POSITION=pos), indices=ind, mode=g.TRIANGLES,
                           targets=tgts or None)
        gmeshes.append(g.Mesh(name=mname, primitives=[prim], weights=[0.0] * len(mnames) if mnames else None,
                              extras={"targetNames": mnames} if mnames else {}))
    gltf = g.GLTF2(asset=g.Asset(generator="blendforge", version="2.0"), scene=0,
                   scenes=[g.Scene(nodes=list(range(len(gmeshes))))],
                   nodes=[g.Node(mesh=k, name=m.name) for k, m in enumerate(gmeshes)], meshes=gmeshes)
    if weights is not None:
        W = np.asarray(weights, dtype=np.float32)
        if W.ndim != 2 or W.shape[1] != len(names):
            raise ValueError(f"weights must be (N, {len(names)}), got {W.shape}")
        times = (np.arange(len(W), dtype=np.float32) / float(fps) if times is None
                 else np.asarray(times, dtype=np.float32))
        if times.shape != (len(W),):
            raise ValueError(f"times must be ({len(W)},), got {times.shape}")
        ti = add(times, g.FLOAT, g.SCALAR, minmax=True)
        wo = add(W.reshape(-1), g.FLOAT, g.SCALAR)
        gltf.animations = [g.Animation(name="arkit", samplers=[
            g.AnimationSampler(input=ti, output=wo, interpolation="LINEAR")],
            channels=[g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=0, path="weights"))])]
    blob = bytes(blob)
    gltf.buffers = [g.Buffer(byteLength=len(blob))]
    gltf.bufferViews, gltf.accessors = views, accessors
    gltf.set_binary_blob(blob)
    _save_glb(gltf, path)


def write_gltf_with_shapes(source_path, path, edits: dict[int, dict[str, np.ndarray]],
                           matrices: dict[int, np.ndarray], primitive_sizes: dict[int, list[int]]) -> list[str]:
    """A copy of the glTF/GLB ``source_path`` as a GLB at ``path`` with morph targets added to
    some of its meshes; everything else (materials, textures, skins, nodes, the other meshes,
    the artist's own targets) kept, so that the file replaces the input.

    Args:
        edits: mesh index -> ARKit name -> (V, 3) offsets from the neutral, in world space (the
            space the reader returns), the mesh's primitives concatenated in order.
        matrices: mesh index -> (4, 4) the node's world transform (offsets go back to mesh space).
        primitive_sizes: mesh index -> vertex count of each primitive.

    A target the mesh already has under the same name is replaced in place (its index, and so
    the file's weight animations, kept); the others are appended, and weight animations of the
    mesh get zero keys for them. A VRM also gets an expression per shape
    (:func:`add_vrm_expressions`, "perfect sync"); their names are returned.
    """
    import warnings

    import pygltflib as g

    from .. import arkit

    gltf = _load(Path(source_path))
    if Path(source_path).suffix.lower() not in BINARY_SUFFIXES or len(gltf.buffers) != 1:
        gltf.convert_buffers(g.BufferFormat.BINARYBLOB)
    for im in gltf.images or []:
        if im.uri and not im.uri.startswith("data:"):
            f = Path(source_path).with_name(im.uri)
            if f.exists():
                mime = im.mimeType or ("image/png" if f.suffix.lower() == ".png" else "image/jpeg")
                im.uri = f"data:{mime};base64," + base64.b64encode(f.read_bytes()).decode()
    blob = bytearray(gltf.binary_blob() or b"")

    gltf.bufferViews = list(gltf.bufferViews or [])
    put = _view_adder(blob, gltf.bufferViews)

    def add(arr: np.ndarray, atype=g.SCALAR) -> int:
        """A float32 accessor on the blob's end (a weight animation's keys)."""
        data = np.ascontiguousarray(arr, np.float32)
        gltf.accessors.append(g.Accessor(bufferView=put(data.tobytes()), componentType=g.FLOAT,
                                         count=len(data), type=atype))
        return len(gltf.accessors) - 1

    def add_offsets(arr: np.ndarray) -> int:
        gltf.accessors.append(morph_accessor(arr, put))
        return len(gltf.accessors) - 1

    rd = _Reader(gltf, Path(source_path))  # the file's own weight animations, for padding
    placed: dict[int, dict[str, int]] = {}  # mesh -> {shape: its target index}
    for mi, shapes in edits.items():
        mesh = gltf.meshes[mi]
        L = np.asarray(matrices[mi], np.float64)[:3, :3]
        Linv = np.linalg.inv(L) if abs(np.linalg.det(L)) > 1e-30 else np.eye(3)
        old = _target_names(mesh)
        n_old = len(mesh.primitives[0].targets or [])
        old = old if old is not None and len(old) == n_old else [f"target_{k}" for k in range(n_old)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the reader already said which names are not ARKit's
            try:
                canon = arkit.normalize_names(old, str(source_path))
            except Exception:  # duplicate names after normalising: match them as written
                canon = {}
        slot = {canon.get(n, n): k for k, n in enumerate(old)}
        new_names = list(old)
        bounds = np.cumsum([0] + list(primitive_sizes[mi]))
        for name, D in shapes.items():
            local = np.asarray(D, np.float64) @ Linv.T
            k = slot.get(name)
            if k is None:
                k = len(new_names)
                new_names.append(name)
                slot[name] = k
            if np.abs(local).max() > 0:        # a VRM expression binds the meshes the shape moves
                placed.setdefault(mi, {})[name] = k
            for pi, prim in enumerate(mesh.primitives):
                acc = add_offsets(local[bounds[pi]:bounds[pi + 1]])
                prim.targets = list(prim.targets or [])
                entry = {"POSITION": acc}
                if k < len(prim.targets):
                    prim.targets[k] = entry
                else:
                    prim.targets.append(entry)
        mesh.weights = list(mesh.weights or [0.0] * n_old) + [0.0] * (len(new_names) - n_old)
        mesh.extras = dict(mesh.extras or {}) if isinstance(mesh.extras, dict) else {}
        mesh.extras["targetNames"] = new_names
        for prim in mesh.primitives:
            if isinstance(prim.extras, dict) and "targetNames" in prim.extras:
                prim.extras["targetNames"] = new_names
        grown = len(new_names) - n_old
        if grown:  # weight animations of this mesh: zero keys for the appended targets
            for anim in gltf.animations or []:
                for ch in anim.channels:
                    if ch.target.path == "weights" and gltf.nodes[ch.target.node].mesh == mi:
                        s = anim.samplers[ch.sampler]
                        w = rd.accessor(s.output).astype(np.float32).reshape(-1)
                        n_keys = len(w) // max(n_old, 1) if n_old else gltf.accessors[s.input].count
                        w = np.concatenate([w.reshape(n_keys, -1), np.zeros((n_keys, grown), np.float32)], 1)
                        s.output = add(w.reshape(-1))
    expressions = add_vrm_expressions(gltf, placed, [n for shapes in edits.values() for n in shapes])
    gltf.buffers[0].byteLength = len(blob)
    gltf.buffers[0].uri = None
    gltf.set_binary_blob(bytes(blob))
    _save_glb(gltf, path)
    return expressions


def add_vrm_expressions(gltf, placed: dict[int, dict[str, int]], written=None) -> list[str]:
    """In a VRM (0.x ``VRM`` or 1.0 ``VRMC_vrm`` extension), one expression per ARKit shape
    ``written`` (default: those placed) that binds its morph target on every mesh it moves
    (``placed``: mesh index -> {name: target index}), named as "perfect sync" names them
    (:func:`framework.arkit.capitalized`: ``EyeBlinkLeft``), so that VRM apps drive the shapes from
    an iPhone's ARKit weights. An expression of that name the file has already (any case) is left
    as the artist made it. Returns the names added (none for plain glTF)."""
    from .. import arkit

    ext = gltf.extensions or {}
    written = set(written) if written is not None else {n for p in placed.values() for n in p}
    if isinstance(ext.get("VRM"), dict):                       # VRM 0.x: blendShapeMaster groups, by mesh
        groups = ext["VRM"].setdefault("blendShapeMaster", {}).setdefault("blendShapeGroups", [])
        have = {str(gr.get("name", "")) for gr in groups if isinstance(gr, dict)}

        def put(clip: str, n: str) -> None:
            groups.append({"name": clip, "presetName": "unknown", "isBinary": False, "materialValues": [],
                           "binds": [{"mesh": mi, "index": p[n], "weight": 100} for mi, p in placed.items() if n in p]})
    elif isinstance(ext.get("VRMC_vrm"), dict):               # VRM 1.0: custom expressions, by node
        expressions = ext["VRMC_vrm"].setdefault("expressions", {})
        custom = expressions.setdefault("custom", {})
        have = set(custom) | set(expressions.get("preset", {}))
        nodes = {mi: [i for i, nd in enumerate(gltf.nodes or []) if nd.mesh == mi] for mi in placed}

        def put(clip: str, n: str) -> None:
            custom[clip] = {"morphTargetBinds": [{"node": ni, "index": p[n], "weight": 1.0}
                                                 for mi, p in placed.items() if n in p for ni in nodes[mi]],
                            "isBinary": False, "overrideBlink": "none", "overrideLookAt": "none",
                            "overrideMouth": "none"}
    else:
        return []
    have = {h.lower() for h in have}
    added = []
    for n in arkit.ARKIT_NAMES:
        clip = arkit.capitalized(n)
        if n in written and clip.lower() not in have:
            put(clip, n)
            added.append(clip)
    return added
