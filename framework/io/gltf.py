"""glTF 2.0 / GLB: read a mesh with morph targets, write a GLB with named ARKit morph targets."""
from __future__ import annotations

import base64
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
              5126: np.float32}
#: the most elements one accessor may declare (a broken count fails before memory is taken)
MAX_ELEMENTS = 50_000_000
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


@dataclass
class GltfMesh:
    """The mesh of a glTF file, primitives concatenated in order, in world space.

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
                f = self.path.parent / buf.uri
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
        if acc.normalized and dtype != np.float32:
            out = out.astype(np.float32) / np.iinfo(dtype).max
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


def read_gltf(path) -> GltfMesh:
    """Read the mesh of a .glb / .gltf with its morph targets.

    Several primitives are concatenated in order; the node's world transform is applied;
    sparse accessors are honoured; target names come from ``extras.targetNames`` on the mesh or
    its first primitive. A file with several meshes must have exactly one with morph targets.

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
        gltf = pygltflib.GLTF2().load(str(path))
    except Exception as e:  # pygltflib raises many kinds on a broken file
        why = f"{type(e).__name__}: {e}" if isinstance(e, (ValueError, OSError)) else \
            "its GLB header or JSON chunk is damaged"
        raise InputError(path, f"not a readable glTF/GLB file ({why})") from None
    if gltf is None or not gltf.meshes:
        raise InputError(path, "the file holds no mesh")
    try:
        return _read_mesh(gltf, path)
    except InputError:
        raise
    except (TypeError, ValueError, IndexError, KeyError, AttributeError, OverflowError) as e:
        # a field of the wrong kind somewhere the checks above do not look: still the file's fault
        raise InputError(path, f"malformed glTF ({type(e).__name__}: {e})") from None


def _read_mesh(gltf, path: Path) -> GltfMesh:
    with_targets = [i for i, m in enumerate(gltf.meshes) if any(p.targets for p in m.primitives)]
    if len(with_targets) > 1:
        raise InputError(path, f"{len(with_targets)} meshes have morph targets; blendforge reads one "
                               f"head mesh per file: export the head alone")
    if with_targets:
        mi = with_targets[0]
    else:  # no morph targets anywhere: the head is the biggest mesh (not an eye or a tooth)
        def n_verts(m):
            return sum(gltf.accessors[p.attributes.POSITION].count for p in m.primitives
                       if p.attributes.POSITION is not None)
        mi = int(np.argmax([n_verts(m) for m in gltf.meshes]))
    mesh = gltf.meshes[mi]
    rd = _Reader(gltf, path)
    verts, tris, deltas = [], [], []
    n_targets = None
    offset = 0
    for pi, prim in enumerate(mesh.primitives):
        if prim.mode not in (None, 4):
            raise InputError(path, f"primitive {pi} has mode {prim.mode}; only triangles (4) are read")
        if prim.attributes.POSITION is None:
            raise InputError(path, f"primitive {pi} has no POSITION")
        P = rd.accessor(prim.attributes.POSITION, "VEC3").astype(np.float32)
        if prim.indices is not None:
            I = rd.accessor(prim.indices, "SCALAR")
            if I.dtype.kind not in "iu":
                raise InputError(path, f"primitive {pi}: indices are {I.dtype}, not integers")
            idx = I[:, 0].astype(np.int64)
        else:
            idx = np.arange(len(P))
        if len(idx) % 3:
            raise InputError(path, f"primitive {pi} has {len(idx)} indices, not a multiple of 3")
        if len(idx) and (idx.max() >= len(P) or idx.min() < 0):
            raise InputError(path, f"primitive {pi}: index {int(idx.max())} but {len(P)} vertices")
        targets = prim.targets or []
        if n_targets is None:
            n_targets = len(targets)
        elif len(targets) != n_targets:
            raise InputError(path, f"primitive {pi} has {len(targets)} morph targets, primitive 0 "
                                   f"has {n_targets}")
        D = np.zeros((len(targets), len(P), 3), np.float32)
        for k, t in enumerate(targets):
            a = t.get("POSITION") if isinstance(t, dict) else getattr(t, "POSITION", None)
            if a is not None:
                T = rd.accessor(a, "VEC3")
                if len(T) != len(P):
                    raise InputError(path, f"primitive {pi}: morph target {k} has {len(T)} offsets for "
                                           f"{len(P)} vertices")
                D[k] = T
        verts.append(P)
        tris.append(idx.reshape(-1, 3) + offset)
        deltas.append(D)
        offset += len(P)
    V = np.concatenate(verts)
    D = np.concatenate(deltas, axis=1)
    M = _mesh_world_matrix(gltf, mi)
    V = (V.astype(np.float64) @ M[:3, :3].T + M[:3, 3]).astype(np.float32)
    D = (D.astype(np.float64) @ M[:3, :3].T).astype(np.float32)
    names = None
    for extras in (mesh.extras, mesh.primitives[0].extras):
        if isinstance(extras, dict) and extras.get("targetNames"):
            names = [str(n) for n in extras["targetNames"]]
            break
    if names is None:
        names = [f"target_{k}" for k in range(len(D))]
    if len(names) != len(D):
        raise InputError(path, f"extras.targetNames lists {len(names)} names for {len(D)} morph targets")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(path, f"duplicate morph target names: {', '.join(dup)}")
    if not np.isfinite(V).all() or not np.isfinite(D).all():
        raise InputError(path, "positions or morph targets hold NaN or infinite values")
    out = GltfMesh(V, np.concatenate(tris).astype(np.int32), names, D)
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


def write_glb(path, vertices, triangles, targets: dict[str, np.ndarray] | None = None,
              weights: np.ndarray | None = None, fps: float = 30.0, name: str = "head",
              times: np.ndarray | None = None) -> None:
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
    """
    import pygltflib as g

    targets = targets or {}
    names = list(targets)
    V = np.ascontiguousarray(vertices, dtype=np.float32)
    T = np.ascontiguousarray(triangles, dtype=np.uint32)
    blobs: list[bytes] = []
    views, accessors = [], []

    def add(arr: np.ndarray, ctype: int, atype: str, target=None, minmax=False) -> int:
        data = np.ascontiguousarray(arr).tobytes()
        offset = sum(len(b) for b in blobs)
        blobs.append(data + b"\0" * ((-len(data)) % 4))
        views.append(g.BufferView(buffer=0, byteOffset=offset, byteLength=len(data), target=target))
        acc = g.Accessor(bufferView=len(views) - 1, componentType=ctype,
                         count=int(arr.shape[0]), type=atype)
        if minmax:
            a2 = arr.reshape(arr.shape[0], -1)
            acc.min = a2.min(0).astype(float).tolist()
            acc.max = a2.max(0).astype(float).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    pos = add(V, g.FLOAT, g.VEC3, g.ARRAY_BUFFER, minmax=True)
    ind = add(T.reshape(-1), g.UNSIGNED_INT, g.SCALAR, g.ELEMENT_ARRAY_BUFFER, minmax=True)
    tgts = []
    for n in names:
        d = np.ascontiguousarray(targets[n], dtype=np.float32)
        if d.shape != V.shape:
            raise ValueError(f"morph target '{n}' has shape {d.shape}, the neutral {V.shape}")
        tgts.append({"POSITION": add(d, g.FLOAT, g.VEC3, g.ARRAY_BUFFER, minmax=True)})
    prim = g.Primitive(attributes=g.Attributes(POSITION=pos), indices=ind, mode=g.TRIANGLES,
                       targets=tgts or None)
    mesh = g.Mesh(name=name, primitives=[prim], weights=[0.0] * len(names) if names else None,
                  extras={"targetNames": names} if names else {})
    gltf = g.GLTF2(asset=g.Asset(generator="blendforge", version="2.0"), scene=0,
                   scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0, name=name)], meshes=[mesh])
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
    blob = b"".join(blobs)
    gltf.buffers = [g.Buffer(byteLength=len(blob))]
    gltf.bufferViews, gltf.accessors = views, accessors
    gltf.set_binary_blob(blob)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    gltf.save_binary(str(tmp))
    os.replace(tmp, path)
