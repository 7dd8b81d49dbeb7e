"""Characters in files only Blender reads: .fbx (what VRChat avatars and most asset stores ship) and .blend.

Blender's Python (bpy, see :func:`framework.blender.blender_command`) opens the file and writes its
meshes, vertex order kept, as a GLB (``framework/blender/export_meshes.py``); that GLB is read as
any other (:func:`~framework.io.character_io.read_gltf_character`: shape keys with ARKit names are
blendshapes, the others rig controllers, the other meshes the head's parts). The GLB is kept in
the cache folder (``$BLENDFORGE_CACHE``, else ``~/.cache/blendforge``), named by the file's content,
so a second run on the same file does not start Blender again; the run's ``<target>.glb`` is made
from it. The run also writes the file back with its ARKit shapes as shape keys
(:func:`write_with_shape_keys`, ``framework/blender/add_shape_keys.py``): ``<target>.fbx`` or
``<target>.blend``, the artist's own file to carry on with.
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..errors import BlendforgeError, InputError

#: files read through Blender
BLENDER_SUFFIXES = (".fbx", ".blend")

#: bumped when export_meshes.py changes what it writes (the cache's key)
EXPORT_VERSION = 1


def _digest(path: Path) -> str:
    h = hashlib.blake2b(digest_size=16)
    h.update(f"export_meshes v{EXPORT_VERSION}|".encode())
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _cache_folder() -> Path:
    from ..cache import default_dir

    return default_dir() / "blender"


def _cannot_start(e: OSError) -> str:
    """Why Blender's Python did not start (``BLENDFORGE_BLENDER_PYTHON`` names no program ...)."""
    return f"could not start Blender's Python ({e.strerror or e}: {e.filename})"


def export_glb(path, timeout: float = 600.0) -> Path:
    """The GLB of ``path`` (.fbx / .blend) that export_meshes.py writes, from the cache when there.

    Raises:
        InputError: Blender cannot be found (what to install, or how to save the file as .glb), or
            cannot read the file, or the file holds no mesh.
    """
    from ..blender import HERE, ScriptFailed, run_script

    path = Path(path)
    if path.stat().st_size == 0:
        raise InputError(path, "the file is empty")
    out = _cache_folder() / f"{_digest(path)}.glb"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".glb", dir=out.parent)
    os.close(fd)
    try:
        run_script(HERE / "export_meshes.py", ["--input", str(path.resolve()), "--output", tmp],
                   "blendforge-export", timeout)
        os.replace(tmp, out)
    except ScriptFailed as e:
        raise InputError(path, e.why if e.raised else f"Blender's Python failed: {e.why}") from None
    except BlendforgeError:
        raise InputError(path, f"{path.suffix.lower()} files are read through Blender's Python (bpy), and "
                               f"none was found: run bash .ci/setup (it makes .venv-blender), set "
                               f"BLENDFORGE_BLENDER_PYTHON to a Python that has bpy, or put blender on PATH; "
                               f"or export the head from your 3D tool as .glb with its shape keys") from None
    except subprocess.TimeoutExpired:
        raise InputError(path, f"Blender took over {timeout:.0f} s to read it") from None
    except OSError as e:
        raise InputError(path, _cannot_start(e)) from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return out


def read_blender_character(path, head: str | None = None):
    """A character from an .fbx or .blend: its meshes as :func:`export_glb` writes them, read as a GLB
    (``head`` names the head mesh, as for a GLB), named after the file, with the ``landmarks.json``
    beside the file when there is one."""
    from .character_io import read_gltf_character, read_landmarks

    path = Path(path)
    glb = export_glb(path)
    try:
        ch = read_gltf_character(glb, head=head, where=path)
    except InputError as e:                         # the problem is the file's, not the cached copy's
        raise InputError(path, e.problem) from None
    lm_file = path.with_name("landmarks.json")
    lm = read_landmarks(lm_file, ch.n_vertices) if lm_file.exists() else None
    return ch.replace(name=path.stem, landmarks=lm,
                      file_mesh={**ch.file_mesh, "blender_file": str(path.resolve())}).validate()


def write_with_shape_keys(source, output, offsets: dict[str, dict[str, np.ndarray]],
                          timeout: float = 600.0) -> dict:
    """``source`` (the .fbx / .blend a character was read from) saved as ``output`` (same kind) with
    ``offsets`` {mesh object: {shape name: (V, 3) offsets}} as shape keys; the offsets are in the
    frame :func:`export_glb` writes (world space, Y-up), each object's vertices in its own order.
    Returns {"objects": {name: keys written}}.

    Raises:
        BlendforgeError: no Blender, or Blender failed (why, in one line).
    """
    from ..blender import HERE, ScriptFailed, run_script

    source, output = Path(source), Path(output)
    index, arrays = [], {}
    for obj, shapes in offsets.items():
        for name, d in shapes.items():
            arrays[f"d{len(index)}"] = np.asarray(d, np.float64)
            index.append([obj, name])
    with tempfile.TemporaryDirectory(prefix="blendforge-keys-") as tmp:
        npz = Path(tmp) / "shapes.npz"
        np.savez(npz, index=np.array(json.dumps(index)), **arrays)
        try:
            return run_script(HERE / "add_shape_keys.py", ["--input", str(source), "--shapes", str(npz),
                                                           "--output", str(output.resolve())],
                              "blendforge-keys", timeout)
        except ScriptFailed as e:
            raise BlendforgeError(f"{source}: Blender could not add the shape keys: {e.why}") from None
        except subprocess.TimeoutExpired:
            raise BlendforgeError(f"{source}: Blender took over {timeout:.0f} s to add the shape keys") from None
        except OSError as e:
            raise BlendforgeError(_cannot_start(e)) from None
