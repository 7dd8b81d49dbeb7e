"""CPU rendering of characters to grey shaded images, and picture grids for reports.

Orthographic frontal camera fitted to the neutral (the head faces +Z, Y up), ray cast with
open3d's ``RaycastingScene`` (no GPU, no Vulkan), Lambert shading with a headlight.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Camera:
    """Orthographic frontal camera: image pixel (r, c) looks along -Z through (x, y).

    Attributes:
        center: (2,) x, y of the image centre.
        half_extent: half the width (and height) of the view, in mesh units.
        size: image size in pixels (square).
    """

    center: np.ndarray
    half_extent: float
    size: int = 256

    @classmethod
    def fit_face(cls, vertices: np.ndarray, landmarks: np.ndarray | None, size: int = 256) -> "Camera":
        """A camera on the face: the landmarks' box with a margin, else the whole mesh."""
        V = np.asarray(vertices)
        if landmarks is None or (np.asarray(landmarks) >= 0).sum() < 4:
            return cls.fit(V, size)
        L = V[np.asarray(landmarks)[np.asarray(landmarks) >= 0]]
        lo, hi = L[:, :2].min(0), L[:, :2].max(0)
        c = (lo + hi) / 2
        c[1] += 0.08 * (hi - lo)[1]  # the brows sit above the landmark box
        return cls(c, float((hi - lo).max() / 2 * 1.35), size)

    @classmethod
    def fit(cls, vertices: np.ndarray, size: int = 256, margin: float = 1.08,
            region: np.ndarray | None = None) -> "Camera":
        """A camera that frames ``vertices`` (or the ``region`` subset of them)."""
        V = np.asarray(vertices)[region] if region is not None else np.asarray(vertices)
        lo, hi = V[:, :2].min(0), V[:, :2].max(0)
        return cls((lo + hi) / 2, float((hi - lo).max() / 2 * margin), size)

    def unproject_xy(self, pixels: np.ndarray) -> np.ndarray:
        """(n, 2) pixel coordinates (column, row) -> (n, 2) mesh x, y (the inverse of project)."""
        px = np.asarray(pixels, np.float64)
        s = 2 * self.half_extent / self.size
        return np.stack([self.center[0] + (px[:, 0] - self.size / 2) * s,
                         self.center[1] - (px[:, 1] - self.size / 2) * s], 1)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) -> (n, 2) pixel coordinates (column, row)."""
        p = np.asarray(points)[:, :2]
        s = self.size / (2 * self.half_extent)
        col = (p[:, 0] - self.center[0]) * s + self.size / 2
        row = (self.center[1] - p[:, 1]) * s + self.size / 2
        return np.stack([col, row], 1)


def _o3d():
    try:
        import open3d as o3d
    except ImportError as e:
        raise ImportError(f"rendering needs open3d (and the Debian package libusb-1.0-0): "
                          f"pip install open3d; apt-get install libusb-1.0-0 ({e})") from None
    return o3d


def _shade(vertices: np.ndarray, triangles: np.ndarray, camera: Camera):
    """Cast the camera's rays: (hit mask, hit triangles' corners, barycentrics, Lambert shade,
    hit triangle ids (0 where nothing is hit))."""
    o3d = _o3d()
    V = np.ascontiguousarray(vertices, np.float32)
    T = np.ascontiguousarray(triangles, np.uint32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V), o3d.core.Tensor(T))
    n = camera.size
    cols, rows = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5)
    s = 2 * camera.half_extent / n
    z0 = float(V[:, 2].max()) + 1.0 + camera.half_extent
    rays = np.zeros((n, n, 6), np.float32)
    rays[..., 0] = camera.center[0] + (cols - n / 2) * s
    rays[..., 1] = camera.center[1] - (rows - n / 2) * s
    rays[..., 2] = z0
    rays[..., 5] = -1.0
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    ok = np.isfinite(hit["t_hit"].numpy())
    prim = hit["primitive_ids"].numpy()
    uv = hit["primitive_uvs"].numpy()
    prim = np.where(ok, prim, 0).astype(np.int64)
    tri = T[prim].astype(np.int64)
    w = np.stack([1 - uv[..., 0] - uv[..., 1], uv[..., 0], uv[..., 1]], -1)
    from .geometry.registration import vertex_normals

    vn = vertex_normals(V, T.astype(np.int64))
    nrm = (vn[tri] * w[..., None]).sum(-2)                 # smooth (Phong-interpolated) normals
    nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-12)
    light = np.array([0.25, 0.35, 1.0]) / np.linalg.norm([0.25, 0.35, 1.0])
    shade = np.abs(nrm @ light)  # abs so that back faces seen through holes still shade
    return ok, tri, w, 0.12 + 0.88 * shade, prim


def render(vertices: np.ndarray, triangles: np.ndarray, camera: Camera,
           colors: np.ndarray | None = None, background: float = 1.0) -> np.ndarray:
    """Render one mesh.

    Args:
        vertices: (V, 3).
        triangles: (T, 3).
        camera: the camera.
        colors: optional (V, 3) per-vertex RGB in [0, 1] multiplied into the shading.
        background: grey level of empty pixels.

    Returns:
        (size, size, 3) uint8 image.
    """
    ok, tri, w, shade, _ = _shade(vertices, triangles, camera)
    n = camera.size
    img = np.full((n, n, 3), background, np.float32)
    if colors is not None:
        C = np.asarray(colors, np.float32)
        col = (C[tri] * w[..., None]).sum(-2)
        img[ok] = shade[ok, None] * col[ok]
    else:
        img[ok] = shade[ok, None] * np.array([0.82, 0.82, 0.84])
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def render_grey(vertices: np.ndarray, triangles: np.ndarray, camera: Camera) -> np.ndarray:
    """One grey shaded image (size, size) uint8 on white: what the face models see."""
    ok, _, _, shade, _ = _shade(vertices, triangles, camera)
    img = np.ones(ok.shape, np.float32)
    img[ok] = shade[ok] * 0.83
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


class Look:
    """A character's appearance made ready to render: per triangle of the character's fan split
    followed by its static pieces' triangles, the corner UVs and the material; frames then only
    supply the character's own vertex positions."""

    def __init__(self, character):
        from .appearance import triangle_looks

        look = character.appearance
        self.materials = look.materials
        uv, mat = triangle_looks(character)
        n_tri = len(mat)
        uvs = [uv if uv is not None else np.zeros((n_tri, 3, 2), np.float32)]
        mats, tris, verts = [mat], [character.triangles], []
        offset = character.n_vertices
        for p in look.pieces:
            tris.append(p.triangles + offset)
            verts.append(p.vertices)
            uvs.append(p.uv if p.uv is not None else np.zeros((len(p.triangles), 3, 2), np.float32))
            mats.append(p.material)
            offset += len(p.vertices)
        self.triangles = np.concatenate(tris).astype(np.int64)
        self.static = np.concatenate(verts).astype(np.float32) if verts else np.zeros((0, 3), np.float32)
        self.uv = np.concatenate(uvs).astype(np.float32)
        self.material = np.concatenate(mats).astype(np.int64)
        self.key = look.key()

    def render(self, vertices: np.ndarray, camera: Camera) -> np.ndarray:
        """(size, size, 3) uint8: the frame ``vertices`` (the character's own) with its pieces,
        each pixel its material's colour times its texture at the pixel's UV, Lambert shaded."""
        V = np.concatenate([np.asarray(vertices, np.float32), self.static])
        ok, _, w, shade, prim = _shade(V, self.triangles, camera)
        n = camera.size
        img = np.ones((n, n, 3), np.float32)
        col = np.full((n, n, 3), 0.82, np.float32)
        mat = np.where(ok, self.material[prim], -1)
        uv = (self.uv[prim] * w[..., None]).sum(-2)                   # (n, n, 2)
        for k, m in enumerate(self.materials):
            sel = ok & (mat == k)
            if not sel.any():
                continue
            c = np.asarray(m.color, np.float32)[None]
            if m.texture is not None:
                H, W = m.texture.shape[:2]
                u = np.mod(uv[sel, 0], 1.0)
                v = np.mod(uv[sel, 1], 1.0)
                px = np.clip((u * W).astype(np.int64), 0, W - 1)
                py = np.clip(((1.0 - v) * H).astype(np.int64), 0, H - 1)
                c = c * (m.texture[py, px].astype(np.float32) / 255.0)
            col[sel] = c
        img[ok] = shade[ok, None] * col[ok]
        return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def render_key(frames: np.ndarray, triangles: np.ndarray, camera: Camera, look: Look | None = None) -> str:
    """The content hash that renders of ``frames`` are cached under (grey, or with ``look``)."""
    from .cache import content_key

    parts = [np.asarray(frames, np.float32), np.asarray(triangles), camera.center, camera.half_extent, camera.size]
    return content_key(*parts, "grey-v1") if look is None else content_key(*parts, "look-v1", look.key)


#: the most bytes the cache keeps of renders (600 grey frames at 256² are about 10-40 MB); the
#: least recently used go first
RENDER_CACHE_MAX_BYTES = 4 * 2**30


def render_frames(frames: np.ndarray, triangles: np.ndarray, camera: Camera, cache=None,
                  key: str | None = None, desc: str = "render", look: Look | None = None) -> np.ndarray:
    """Renders of many frames of one mesh, with a progress bar: grey (N, size, size) uint8, or
    with ``look`` (the character's materials and textures) colour (N, size, size, 3) uint8.

    With a :class:`framework.cache.Cache`, the renders are stored under a content hash of the
    frames, triangles and camera (or ``key``) and a second call reads them back instead.
    """
    frames = np.asarray(frames, np.float32)
    if frames.ndim != 3 or frames.shape[2] != 3:
        raise ValueError(f"frames must be (N, V, 3), got {frames.shape}")
    shape = (len(frames), camera.size, camera.size) + ((3,) if look is not None else ())
    if cache is not None:
        key = key or render_key(frames, triangles, camera, look)
        got = cache.get(f"render-{key}")
        if got is not None and got["images"].shape == shape:
            return got["images"]
    from tqdm.auto import tqdm

    one = (lambda f: render_grey(f, triangles, camera)) if look is None else (lambda f: look.render(f, camera))
    images = np.stack([one(f) for f in tqdm(frames, desc=desc, leave=False, unit="frame", mininterval=1.0)])
    if cache is not None:
        cache.put(f"render-{key}", max_bytes=RENDER_CACHE_MAX_BYTES, images=images)
    return images


def error_colors(error: np.ndarray, vmax: float) -> np.ndarray:
    """Per-vertex colours from white (0) through orange to red (``vmax`` and above)."""
    e = np.clip(np.asarray(error) / max(vmax, 1e-12), 0, 1)[:, None]
    white, orange, red = np.array([0.9, 0.9, 0.92]), np.array([1.0, 0.6, 0.2]), np.array([0.85, 0.1, 0.1])
    return np.where(e < 0.5, white + (orange - white) * (e * 2), orange + (red - orange) * (e * 2 - 1))


def grid_image(cells: list[list[np.ndarray | None]], row_labels: list[str], col_labels: list[str],
               title: str = "", notes: list[list[str | None]] | None = None) -> "PIL.Image.Image":  # noqa: F821
    """Assemble rendered cells into a labelled grid (rows x columns); None cells stay blank.
    ``notes``, shaped like ``cells``, writes a short red text into a cell's top-left corner."""
    from PIL import Image, ImageDraw

    size = next(c.shape[0] for row in cells for c in row if c is not None)
    left, top = 110, 36 + (22 if title else 0)
    W = left + size * len(col_labels)
    H = top + size * len(row_labels)
    im = Image.new("RGB", (W, H), (255, 255, 255))
    d = ImageDraw.Draw(im)
    if title:
        d.text((8, 6), title, fill=(0, 0, 0))
    for j, lab in enumerate(col_labels):
        d.text((left + j * size + 6, top - 18), lab, fill=(0, 0, 0))
    for i, lab in enumerate(row_labels):
        d.text((6, top + i * size + size // 2 - 6), lab, fill=(0, 0, 0))
        for j in range(len(col_labels)):
            c = cells[i][j]
            if c is not None:
                im.paste(Image.fromarray(c), (left + j * size, top + i * size))
            note = notes[i][j] if notes else None
            if note:
                d.text((left + j * size + 6, top + i * size + 4), note, fill=(200, 0, 0))
    return im


def unproject(vertices: np.ndarray, triangles: np.ndarray, camera: Camera,
              pixels: np.ndarray) -> np.ndarray:
    """Cast the camera's rays through ``pixels`` (n, 2: column, row) onto the mesh.

    Returns:
        (n, 3) surface points, NaN where a ray misses (a hole, off the mesh).
    """
    o3d = _o3d()
    V = np.ascontiguousarray(vertices, np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V), o3d.core.Tensor(np.ascontiguousarray(triangles, np.uint32)))
    px = np.asarray(pixels, np.float64)
    s = 2 * camera.half_extent / camera.size
    z0 = float(V[:, 2].max()) + 1.0 + camera.half_extent
    rays = np.zeros((len(px), 6), np.float32)
    rays[:, 0] = camera.center[0] + (px[:, 0] - camera.size / 2) * s
    rays[:, 1] = camera.center[1] - (px[:, 1] - camera.size / 2) * s
    rays[:, 2] = z0
    rays[:, 5] = -1.0
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    out = rays[:, :3].astype(np.float64).copy()
    out[:, 2] = z0 - t
    out[~np.isfinite(t)] = np.nan
    return out


def visible_vertices(vertices: np.ndarray, triangles: np.ndarray, camera: Camera | None = None) -> np.ndarray:
    """(V,) bool: nothing lies between the vertex and the (orthographic, +Z) camera.

    A ray leaves each vertex towards the camera, starting a hair in front of it, so vertices on
    the rim of a hole or on a silhouette count as visible when nothing covers them.
    """
    o3d = _o3d()
    V = np.ascontiguousarray(vertices, np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V), o3d.core.Tensor(np.ascontiguousarray(triangles, np.uint32)))
    eps = 1e-4 * float(np.linalg.norm(V.max(0) - V.min(0)))
    rays = np.zeros((len(V), 6), np.float32)
    rays[:, :3] = V
    rays[:, 2] += eps
    rays[:, 5] = 1.0
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return ~np.isfinite(t)
