"""How a character looks when rendered: its materials (base colour, base-colour texture) and the
static pieces drawn with it (its eyes), read from the input's own files.

- OBJ: ``usemtl`` per face, the ``mtllib``'s ``Kd`` and ``map_Kd`` (an image beside the MTL);
- glTF: each primitive's material, ``pbrMetallicRoughness.baseColorFactor`` and
  ``baseColorTexture`` (its image embedded, a data URI or a file beside), ``TEXCOORD_0``.

UVs follow the OBJ convention (v up; glTF's v is flipped on reading); a texture is stored with
its first row at the top of the image (v = 1). A character without any of these has no
appearance and renders grey, as before.
"""
from __future__ import annotations

import io as _io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError


@dataclass
class Material:
    """One material: ``color`` (3,) in [0, 1] multiplies ``texture`` ((H, W, 3) uint8) or stands alone."""

    name: str
    color: np.ndarray
    texture: np.ndarray | None = None


@dataclass
class Piece:
    """A static piece drawn with the character (an eye of another mesh): positions (V, 3),
    triangles (T, 3), per-corner UVs (T, 3, 2) or None, per-triangle material ids (T,)."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray | None
    material: np.ndarray


@dataclass
class Appearance:
    """Materials of a character: ``face_materials`` (F,) int32 gives each polygon's material
    (-1: none, drawn grey); the UVs are the character's ``texcoords`` / ``face_texcoords``;
    ``pieces`` are drawn with it, unmoved, using the same ``materials``."""

    materials: list[Material]
    face_materials: np.ndarray
    pieces: list[Piece] = field(default_factory=list)

    def key(self) -> str:
        """What a render cache key needs to tell two appearances apart (a content hash)."""
        from .cache import content_key

        parts = [self.face_materials]
        for m in self.materials:
            parts += [np.asarray(m.color, np.float32), m.texture if m.texture is not None else np.zeros(0)]
        for p in self.pieces:
            parts += [p.vertices, p.triangles, p.material, p.uv if p.uv is not None else np.zeros(0)]
        return content_key(*parts)


def load_image(data: bytes, where) -> np.ndarray:
    """(H, W, 3) uint8 from encoded image bytes (PNG, JPEG ...)."""
    from PIL import Image, UnidentifiedImageError

    try:
        im = Image.open(_io.BytesIO(data))
        return np.asarray(im.convert("RGB"), np.uint8)
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise InputError(where, f"cannot decode the texture image ({e})") from None


def read_mtl(path: Path) -> dict[str, Material]:
    """The materials of an MTL file: ``Kd`` and ``map_Kd`` (options before the file name are
    skipped; a missing or unreadable image is an error that names it)."""
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as e:
        raise InputError(path, f"cannot read the material library: {e.strerror or e}") from None
    out: dict[str, Material] = {}
    cur = None
    for lineno, line in enumerate(text.splitlines(), 1):
        tag, _, rest = line.strip().partition(" ")
        rest = rest.strip()
        if tag == "newmtl":
            cur = out[rest] = Material(rest, np.ones(3, np.float32))
        elif cur is None:
            continue
        elif tag == "Kd":
            try:
                cur.color = np.clip(np.array(rest.split()[:3], np.float32), 0, 1)
            except ValueError:
                raise InputError(path, f"line {lineno}: Kd needs three numbers, got '{rest[:60]}'") from None
        elif tag == "map_Kd" and rest:
            name = rest.split()[-1]
            f = path.parent / name
            try:
                cur.texture = load_image(f.read_bytes(), f)
            except OSError:
                raise InputError(path, f"line {lineno}: map_Kd refers to '{name}', which is missing or "
                                       f"unreadable") from None
            cur.color = np.ones(3, np.float32)   # the image is the colour (exporters write Kd 0.8 beside it)
    return out


def obj_appearance(obj_path: Path, obj) -> Appearance | None:
    """The appearance of the OBJ read from ``obj_path`` (a :class:`framework.io.obj.ObjMesh`)
    whose faces name materials of its ``mtllib`` (None without one)."""
    if not obj.mtllib or not any(obj.face_materials or []):
        return None
    lib = read_mtl(Path(obj_path).parent / obj.mtllib)
    names = list(lib)
    index = {n: i for i, n in enumerate(names)}
    fm = np.array([index.get(n, -1) if n else -1 for n in obj.face_materials], np.int32)
    return Appearance([lib[n] for n in names], fm)


def triangle_looks(character) -> tuple[np.ndarray | None, np.ndarray]:
    """Per triangle of a character with an appearance (in the order of its ``triangles``, the
    fan split of its polygons): corner UVs (T, 3, 2) or None, and material ids (T,)."""
    from .character import triangulate

    counts = (np.asarray(character.polygons) >= 0).sum(1)
    mat = np.repeat(character.appearance.face_materials, counts - 2)
    uv = None
    if character.texcoords is not None and character.face_texcoords is not None:
        uv = np.asarray(character.texcoords, np.float32)[triangulate(character.face_texcoords)]
    return uv, mat
