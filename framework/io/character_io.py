"""Read and write whole characters: the character folder, glTF/GLB, ICT FaceKit, .npz files.

A character folder (DESIGN.md)::

    neutral.obj                 any polygons; its vertex order is the character's identity
    blendshapes/<name>.obj      ARKit shapes (names normalised), same vertex count and order
    rig/<controller>.obj        the character's own rig shapes, any names
    animation.npz               array ``frames`` (N, V, 3) absolute positions
    landmarks.json              {"scheme": "multipie68", "vertices": [68 ints, -1 where unknown]}
"""
from __future__ import annotations

import glob
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .. import arkit
from ..character import LANDMARK_SCHEME, N_LANDMARKS, Character
from ..errors import InputError
from ..processes import pid_alive
from ..appearance import Appearance, obj_appearance
from .blender_file import BLENDER_SUFFIXES, read_blender_character
from .gltf import read_gltf, write_glb
from .obj import read_obj, write_obj, write_objs

CHARACTER_FORMATS = ("character folder (neutral.obj ...)", "ICT FaceKit FaceXModel/ folder",
                     ".glb/.gltf/.vrm", ".npz", ".pmx (MikuMikuDance)", ".fbx/.blend (through Blender)")


def split_named_shapes(neutral: np.ndarray, named_deltas: dict[str, np.ndarray], where: str):
    """Split raw-named offsets into ARKit blendshapes and rig shapes (both absolute positions).

    Names are normalised (aliases, ICT's split shapes summed); ARKit shapes come in ARKit order.
    """
    mapping = arkit.normalize_names(list(named_deltas), where)
    ark = {mapping[r]: d for r, d in named_deltas.items() if r in mapping}
    ark = arkit.merge_split(ark)
    blend = {n: neutral + d for n, d in ark.items()}
    rig = {r: neutral + d for r, d in named_deltas.items() if r not in mapping}
    return {n: blend[n] for n in arkit.sort_arkit(blend)}, rig


def read_json(path):
    """The value in a JSON file, or an InputError saying why it cannot be read."""
    path = Path(path)
    try:
        return json.loads(path.read_bytes().decode("utf-8-sig"))
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise InputError(path, f"not UTF-8 text (byte {e.start}); save it as UTF-8 JSON") from None
    except json.JSONDecodeError as e:
        raise InputError(path, f"not a readable JSON file ({e})") from None
    except RecursionError:
        raise InputError(path, "nested too deeply to be read") from None


def read_landmarks(path, n_vertices: int | None = None) -> np.ndarray:
    """Read a ``landmarks.json`` (multipie68 scheme) -> (68,) int32, -1 where unknown; with
    ``n_vertices``, an id past the mesh's last vertex is an error naming this file."""
    path = Path(path)
    data = read_json(path)
    if isinstance(data, list):
        data = {"scheme": LANDMARK_SCHEME, "vertices": data}
    if not isinstance(data, dict):
        raise InputError(path, f'expected {{"scheme": "{LANDMARK_SCHEME}", "vertices": [{N_LANDMARKS} '
                               f'vertex ids]}} or a list of {N_LANDMARKS} ids, got {type(data).__name__}')
    if data.get("scheme", LANDMARK_SCHEME) != LANDMARK_SCHEME:
        raise InputError(path, f"scheme '{data.get('scheme')}' is not supported; use '{LANDMARK_SCHEME}'")
    v = data.get("vertices")
    if not isinstance(v, list) or len(v) != N_LANDMARKS:
        raise InputError(path, f"'vertices' must list {N_LANDMARKS} vertex ids (-1 where unknown)")
    if not all(isinstance(x, int) and not isinstance(x, bool) and -1 <= x < 2**31 for x in v):
        raise InputError(path, "'vertices' must hold vertex ids: integers from 0, or -1 where unknown")
    if n_vertices is not None and max(v) >= n_vertices:
        raise InputError(path, f"landmark {int(np.argmax(v))} is vertex {max(v)}, but the mesh has "
                               f"{n_vertices} vertices (ids count from 0)")
    return np.array(v, dtype=np.int32)


def read_units(path) -> str:
    """``units`` of a ``character.json`` ("m", "cm", ...; "unknown" when it says none)."""
    data = read_json(path)
    if not isinstance(data, dict):
        raise InputError(path, f'expected {{"units": "m"}}, got {type(data).__name__}')
    units = data.get("units", "unknown")
    if not isinstance(units, str):
        raise InputError(path, f"'units' must be a string such as \"m\" or \"cm\", got {units!r:.40}")
    return units


def read_npz(path) -> dict[str, np.ndarray]:
    """Every array of an .npz file (no pickled objects), or an InputError saying why not."""
    import zipfile
    import zlib

    path = Path(path)
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror or e}") from None
    if magic[:2] != b"PK":
        raise InputError(path, "not an .npz file (a zip of .npy arrays, as numpy.savez writes)"
                               + (": the file is empty" if not magic else ""))
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except MemoryError:
        raise InputError(path, "an array declares more memory than this machine has") from None
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zipfile.LargeZipFile,
            NotImplementedError, RuntimeError, zlib.error) as e:
        why = "holds pickled Python objects, which are not read" if "pickle" in str(e) else str(e)
        raise InputError(path, f"not a readable .npz ({type(e).__name__}: {why})") from None


def _numeric(a: np.ndarray, path, key: str, dtype=np.float32) -> np.ndarray:
    """``a`` as a real-valued array of ``dtype``, or an InputError naming the array."""
    if a.dtype.kind not in "biuf":
        raise InputError(path, f"array '{key}' holds {a.dtype} values, not numbers")
    return a.astype(dtype, copy=False)  # no second copy of a big performance


def write_landmarks(path, landmarks) -> None:
    Path(path).write_text(json.dumps({"scheme": LANDMARK_SCHEME,
                                      "vertices": [int(x) for x in landmarks]}))


def _read_shape_dir(folder: Path, n_vertices: int) -> dict[str, np.ndarray]:
    out = {}
    for f in sorted(folder.glob("*.obj")):
        V = read_obj(f, vertices_only=True).vertices
        if len(V) != n_vertices:
            raise InputError(f, f"has {len(V)} vertices but the neutral has {n_vertices}; every shape "
                                f"must keep the neutral's vertex count and order")
        out[f.stem] = V
    return out


def read_character_folder(path) -> Character:
    """Read a character folder (see the module docstring)."""
    path = Path(path)
    obj = read_obj(path / "neutral.obj")
    N = obj.vertices
    blend_raw = _read_shape_dir(path / "blendshapes", len(N)) if (path / "blendshapes").is_dir() else {}
    bs, extra_rig = split_named_shapes(N, {k: v - N for k, v in blend_raw.items()},
                                       str(path / "blendshapes"))
    rig = _read_shape_dir(path / "rig", len(N)) if (path / "rig").is_dir() else {}
    for k, v in extra_rig.items():
        rig.setdefault(k, v)
    anim = None
    if (path / "animation.npz").exists():
        z = read_npz(path / "animation.npz")
        if "frames" not in z:
            raise InputError(path / "animation.npz", f"has no array 'frames' (found {sorted(z)})")
        anim = _numeric(z["frames"], path / "animation.npz", "frames")
        if anim.ndim != 3 or anim.shape[1:] != (len(N), 3):
            raise InputError(path / "animation.npz", f"frames must be (N, {len(N)}, 3), got {anim.shape}")
    lm = read_landmarks(path / "landmarks.json", len(N)) if (path / "landmarks.json").exists() else None
    units = "unknown"
    if (path / "character.json").exists():
        units = read_units(path / "character.json")
    return Character(name=path.name, neutral=N, polygons=obj.polygons, blendshapes=bs, rig=rig, groups=obj.groups,
                     animation=anim, landmarks=lm, units=units, texcoords=obj.texcoords,
                     face_texcoords=obj.face_texcoords, source=str(path),
                     appearance=obj_appearance(path / "neutral.obj", obj)).validate()


def read_facekit_folder(path) -> Character:
    """Read an ICT FaceKit ``FaceXModel/`` folder: generic_neutral_mesh.obj + expression OBJs."""
    path = Path(path)
    obj = read_obj(path / "generic_neutral_mesh.obj")
    N = obj.vertices
    names = None
    lm = None
    if (path / "vertex_indices.json").exists():
        meta = read_json(path / "vertex_indices.json")
        if not isinstance(meta, dict):
            raise InputError(path / "vertex_indices.json", "expected a JSON object")
        names = meta.get("expressions")
        if meta.get("idx_to_landmark_verts") and len(meta["idx_to_landmark_verts"]) == N_LANDMARKS:
            lm = np.array(meta["idx_to_landmark_verts"], dtype=np.int32)
    files = ([path / f"{n}.obj" for n in names if (path / f"{n}.obj").exists()] if names
             else [f for f in sorted(path.glob("*.obj")) if arkit.normalize_name(f.stem)])
    deltas = {}
    for f in files:
        V = read_obj(f, vertices_only=True).vertices
        if len(V) != len(N):
            raise InputError(f, f"has {len(V)} vertices but generic_neutral_mesh.obj has {len(N)}")
        deltas[f.stem] = V - N
    bs, rig = split_named_shapes(N, deltas, str(path))
    return Character(name=path.name, neutral=N, polygons=obj.polygons, blendshapes=bs, rig=rig,
                     landmarks=lm, units="cm", texcoords=obj.texcoords,
                     face_texcoords=obj.face_texcoords, source=str(path),
                     appearance=obj_appearance(path / "generic_neutral_mesh.obj", obj)).validate()


def read_gltf_character(path, head: str | None = None, where=None) -> Character:
    """Read a .glb/.gltf: ARKit-named morph targets are blendshapes, the others rig controllers.

    The character is the file's head mesh (see :func:`read_gltf`; ``head`` names it); the other
    meshes (teeth, eyes, hair ...) come in ``meshes``, each with its own targets, for the parts.
    ``where``: the file its warnings name (default ``path``; the .fbx a GLB was made from)."""
    from ..parts import Mesh

    path = Path(path)
    where = path if where is None else where
    g = read_gltf(path, head=head)
    deltas = dict(zip(g.target_names, g.target_deltas))
    bs, rig = split_named_shapes(g.vertices, deltas, str(where))
    anim = None
    if g.weights is not None and len(g.target_names):
        anim = g.vertices[None] + np.einsum("nk,kvc->nvc", g.weights, g.target_deltas)
    lm_file = path.with_name("landmarks.json")
    lm = read_landmarks(lm_file, len(g.vertices)) if lm_file.exists() else None
    meshes = []
    for o in g.others:
        obs, orig = split_named_shapes(o.vertices, dict(zip(o.target_names, o.target_deltas)), f"{where} ({o.name})")
        meshes.append(Mesh(name=o.name, neutral=o.vertices, triangles=o.triangles, blendshapes=obs, rig=orig,
                           index=o.index, matrix=o.matrix, primitive_sizes=o.primitive_sizes,
                           uv=o.uv, triangle_materials=o.triangle_materials if g.materials else None))
    look = Appearance(g.materials, g.triangle_materials) if g.materials else None
    return Character(name=path.stem, neutral=g.vertices, polygons=g.triangles, blendshapes=bs,
                     rig=rig, animation=anim, landmarks=lm, source=str(path), meshes=meshes,
                     texcoords=g.uv, face_texcoords=None if g.uv is None else g.triangles,
                     appearance=look,
                     file_mesh={"name": g.name, "index": g.index, "matrix": g.matrix,
                                "primitive_sizes": g.primitive_sizes,
                                "target_names": list(g.target_names)}).validate()


def read_npz_character(path) -> Character:
    """Read a character from an .npz file.

    Understood layouts: ICT FaceKit's (``neutral``, ``polygons``, ``expression_names``,
    ``expression_deltas``, ``landmarks_multipie68``), the MPFB one (``neutral``, ``faces``,
    ``names``, ``deltas``), and blendforge's own (``neutral``, ``polygons``, ``blendshape_names``,
    ``blendshape_deltas``, ``rig_names``, ``rig_deltas``, ``animation``, ``landmarks``, ``units``).
    A ``landmarks.json`` beside the file is used when the file has no landmarks.
    """
    path = Path(path)
    z = read_npz(path)
    if "neutral" not in z:
        raise InputError(path, f"has no array 'neutral' (found {sorted(z)})")
    N = _numeric(z["neutral"], path, "neutral")
    if N.ndim != 2 or N.shape[1:] != (3,) or len(N) == 0:
        raise InputError(path, f"array 'neutral' must be (V, 3) with V > 0, got {N.shape}")
    key = next((k for k in ("polygons", "faces", "triangles") if k in z), None)
    if key is None:
        raise InputError(path, "has no 'polygons', 'faces' or 'triangles' array")
    P = z[key]
    if P.dtype.kind not in "iu" or P.ndim != 2:
        raise InputError(path, f"array '{key}' must be (F, K) integers, got {P.shape} {P.dtype}")

    def names(k):
        a = z[k]
        if a.dtype.kind not in "US" or a.ndim != 1:
            raise InputError(path, f"array '{k}' must list names (1-d strings), got {a.shape} {a.dtype}")
        out = [str(n) for n in a]
        if len(set(out)) != len(out):
            raise InputError(path, f"'{k}' holds duplicate names")
        return out

    def deltas(nk, dk):
        ns = names(nk)
        d = _numeric(z[dk], path, dk)
        if d.ndim != 3 or len(d) != len(ns):
            raise InputError(path, f"'{nk}' has {len(ns)} names for {len(d) if d.ndim else 0} shapes in '{dk}'")
        if d.shape[1:] != N.shape:
            raise InputError(path, f"'{dk}' shapes have {d.shape[1]} vertices but the neutral has {len(N)}")
        return dict(zip(ns, d))

    named: dict[str, np.ndarray] = {}
    for nk, dk in (("expression_names", "expression_deltas"), ("names", "deltas"),
                   ("blendshape_names", "blendshape_deltas")):
        if nk in z and dk in z:
            named.update(deltas(nk, dk))
    bs, rig = split_named_shapes(N, named, str(path))
    if "rig_names" in z and "rig_deltas" in z:
        rig.update({n: N + d for n, d in deltas("rig_names", "rig_deltas").items()})
    lm_key = next((k for k in ("landmarks", "landmarks_multipie68") if k in z), None)
    lm = None
    if lm_key is not None:
        if z[lm_key].dtype.kind not in "iu":
            raise InputError(path, f"array '{lm_key}' must hold vertex ids (integers), got {z[lm_key].dtype}")
        lm = z[lm_key]
    elif path.with_name("landmarks.json").exists():
        lm = read_landmarks(path.with_name("landmarks.json"), len(N))
    units = str(z["units"]) if "units" in z else ("cm" if "expression_deltas" in z else "unknown")
    anim = _numeric(z["animation"], path, "animation") if "animation" in z else None
    name = str(z["name"]) if "name" in z and z["name"].ndim == 0 else path.stem
    return Character(name=name or path.stem, neutral=N, polygons=P.astype(np.int32), blendshapes=bs, rig=rig,
                     animation=anim, landmarks=lm, units=units, source=str(path)).validate()


#: the files blendforge reads itself; with those read through Blender, the files a character can be
OWN_FILES = (".glb", ".gltf", ".vrm", ".npz", ".pmx")
CHARACTER_FILES = OWN_FILES + BLENDER_SUFFIXES


def folder_file(path: Path) -> Path | None:
    """The one character file in folder ``path`` (not a character folder itself), or None: a single
    .glb/.gltf/.vrm/.npz/.pmx, else a single .fbx/.blend (a .glb exported beside its .blend is the one meant)."""
    files = sorted(f for f in path.iterdir() if f.is_file() and not f.name.startswith("."))
    for kinds in (OWN_FILES, BLENDER_SUFFIXES):
        inner = [f for f in files if f.suffix.lower() in kinds]
        if inner:
            return inner[0] if len(inner) == 1 else None
    return None


def load_character(path, head: str | None = None) -> Character:
    """Read a character from any supported place (see :data:`CHARACTER_FORMATS`).

    Args:
        path: a character folder, a FaceXModel folder, a .glb/.gltf/.vrm, an .npz, a .pmx, or an .fbx/.blend
            (read through Blender: :mod:`framework.io.blender_file`).

    Raises:
        InputError: the path is none of these, or a file in it is unusable.
    """
    path = Path(str(path)).expanduser()
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.is_dir():
        if (path / "neutral.obj").exists():
            return read_character_folder(path)
        if (path / "generic_neutral_mesh.obj").exists():
            return read_facekit_folder(path)
        inner = folder_file(path)
        if inner is not None:
            return load_character(inner, head=head)
        raise InputError(path, "is not a character folder: expected neutral.obj (with optional "
                               "blendshapes/, rig/, animation.npz, landmarks.json), an ICT FaceKit "
                               "generic_neutral_mesh.obj, or a single .glb/.gltf/.vrm/.npz/.pmx/.fbx/.blend inside")
    suffix = path.suffix.lower()
    if suffix in (".glb", ".gltf", ".vrm"):
        return read_gltf_character(path, head=head)
    if suffix == ".npz":
        return read_npz_character(path)
    if suffix in BLENDER_SUFFIXES:
        return read_blender_character(path, head=head)
    if suffix == ".pmx":
        from .pmx import read_pmx_character

        return read_pmx_character(path)
    if suffix == ".obj":
        obj = read_obj(path)
        return Character(name=path.stem, neutral=obj.vertices, polygons=obj.polygons, groups=obj.groups,
                         texcoords=obj.texcoords, face_texcoords=obj.face_texcoords, source=str(path),
                         appearance=obj_appearance(path, obj)).validate()
    raise InputError(path, f"unknown character format '{suffix}'; use one of: "
                           f"{', '.join(CHARACTER_FORMATS)}")


#: a ground-truth shape whose vertices lie this far from the target's neutral on average (in the
#: neutral's box diagonals, the median over the shapes) is not an expression of that neutral: the
#: benchmark's truths move their vertices 0.0004-0.0005 diagonals (median over a head's shapes; the
#: largest shape 0.008); the same head in other units or another vertex order lies 0.3 or more away
OFF_NEUTRAL = 0.1


def _check_on_neutral(path, shapes: dict[str, np.ndarray], like: Character) -> None:
    """Raise InputError when absolute ``shapes`` do not sit on ``like``'s neutral (other units,
    another mesh or vertex order): scored, every shape would err by about 1 and say nothing."""
    if not shapes:
        return
    N = np.asarray(like.neutral, np.float64)
    diag = max(like.diagonal, 1e-30)
    away = float(np.median([np.linalg.norm(np.asarray(v, np.float64) - N, axis=1).mean() for v in shapes.values()]))
    if away > OFF_NEUTRAL * diag:
        one = np.asarray(next(iter(shapes.values())), np.float64)
        size = float(np.linalg.norm(one.max(0) - one.min(0)))
        raise InputError(path, f"these shapes do not sit on the target's neutral: their vertices lie {away / diag:.2f} of "
                               f"the head's size from it on average (an expression: under 0.01); their "
                               f"box is {size / diag:.3g} x the neutral's (other units?), or their vertex order is "
                               f"another mesh's")


def load_shapes(path, like: Character) -> dict[str, np.ndarray]:
    """Read ground-truth ARKit shapes for ``like``: a folder of ``<arkitName>.obj`` or a character.

    Returns:
        ARKit name -> (V, 3) absolute positions, in ``like``'s vertex order.
    """
    path = Path(str(path)).expanduser()
    is_character = (path / "neutral.obj").exists() or (path / "generic_neutral_mesh.obj").exists()
    if path.is_dir() and not is_character and any(path.glob("*.obj")):
        raw = _read_shape_dir(path, like.n_vertices)
        _check_on_neutral(path, raw, like)
        bs, _ = split_named_shapes(like.neutral, {k: v - like.neutral for k, v in raw.items()}, str(path))
        return bs
    ch = load_character(path, head=(like.file_mesh or {}).get("name"))
    if ch.n_vertices != like.n_vertices:
        raise InputError(path, f"ground truth has {ch.n_vertices} vertices but the target has "
                               f"{like.n_vertices}")
    # shapes are offsets on the ground truth's neutral, applied to the target's
    return {n: like.neutral + (s - ch.neutral) for n, s in ch.blendshapes.items()}


class atomic_folder:
    """Context manager: write into a temporary sibling folder, rename on success, delete on error.

    ``with atomic_folder(out) as tmp: ...`` -- a failed run leaves no half-written ``out``.
    An existing ``out`` is replaced only when the block succeeds.
    """

    def __init__(self, path):
        self.path = Path(path)

    def __enter__(self) -> Path:
        missing = [p for p in [self.path.parent, *self.path.parent.parents] if not p.exists()]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.made = missing  # folders made here, removed again if the block fails
        self._remove_orphans()
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.{os.getpid()}.", dir=self.path.parent))
        return self.tmp

    def _remove_orphans(self) -> None:
        """Temporary folders of runs killed outright (SIGKILL, power loss) for this ``path``."""
        for d in self.path.parent.glob(f".{glob.escape(self.path.name)}.*.*"):
            pid = d.name[len(self.path.name) + 2:].split(".", 1)[0]
            if d.is_dir() and pid.isdigit() and not pid_alive(int(pid)):
                shutil.rmtree(d, ignore_errors=True)

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            for p in self.made:  # innermost first; only if still empty
                try:
                    p.rmdir()
                except OSError:
                    break
            return False
        if self.path.exists():
            old = self.path.with_name(self.path.name + ".old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(self.path, old)
            os.replace(self.tmp, self.path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self.tmp, self.path)
        return False


def save_character_folder(ch: Character, path, blendshapes: bool = True) -> Path:
    """Write ``ch`` as a character folder (atomically)."""
    with atomic_folder(path) as tmp:
        write_obj(tmp / "neutral.obj", ch.neutral, ch.polygons, ch.texcoords, ch.face_texcoords, groups=ch.groups)
        for sub, shapes in (("blendshapes", ch.blendshapes if blendshapes else {}), ("rig", ch.rig)):
            if shapes:
                (tmp / sub).mkdir()
                write_objs({tmp / sub / f"{n}.obj": (s, "") for n, s in shapes.items()}, ch.polygons,
                           ch.texcoords, ch.face_texcoords)
        if ch.animation is not None:
            np.savez_compressed(tmp / "animation.npz", frames=ch.animation.astype(np.float32))
        if ch.landmarks is not None:
            write_landmarks(tmp / "landmarks.json", ch.landmarks)
        if ch.units != "unknown":
            (tmp / "character.json").write_text(json.dumps({"units": ch.units}))
    return Path(path)


def save_character_npz(ch: Character, path, dtype=np.float32) -> None:
    """Write ``ch`` in blendforge's .npz layout (offsets stored as ``dtype``, e.g. float16 to ship)."""
    arrays = dict(name=np.array(ch.name), neutral=ch.neutral.astype(np.float32),
                  polygons=ch.polygons.astype(np.int32), units=np.array(ch.units))
    if ch.blendshapes:
        arrays["blendshape_names"] = np.array(list(ch.blendshapes))
        arrays["blendshape_deltas"] = np.stack([s - ch.neutral for s in ch.blendshapes.values()]).astype(dtype)
    if ch.rig:
        arrays["rig_names"] = np.array(list(ch.rig))
        arrays["rig_deltas"] = np.stack([s - ch.neutral for s in ch.rig.values()]).astype(dtype)
    if ch.animation is not None:
        arrays["animation"] = ch.animation.astype(dtype)
    if ch.landmarks is not None:
        arrays["landmarks"] = ch.landmarks.astype(np.int32)
    np.savez_compressed(path, **arrays)


def write_character_glb(path, ch: Character, shapes: dict[str, np.ndarray] | None = None,
                        weights=None, fps: float = 30.0) -> None:
    """Write ``ch``'s neutral and ``shapes`` (absolute, default its blendshapes) as a GLB."""
    shapes = ch.blendshapes if shapes is None else shapes
    write_glb(path, ch.neutral, ch.triangles, {n: s - ch.neutral for n, s in shapes.items()},
              weights=weights, fps=fps, name=ch.name)


__all__ = ["load_character", "load_shapes", "read_character_folder", "read_facekit_folder",
           "read_gltf_character", "read_npz_character", "save_character_folder",
           "save_character_npz", "write_character_glb", "read_landmarks", "write_landmarks",
           "atomic_folder", "split_named_shapes", "folder_file", "CHARACTER_FILES"]
