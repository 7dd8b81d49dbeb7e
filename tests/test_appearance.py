"""Materials and base-colour textures read from OBJ + MTL and glTF, and renders that show them."""
import base64
import io

import numpy as np
import pytest

from framework.errors import InputError
from framework.io import load_character
from framework.render import Camera, Look, render_frames


def _png(img: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def _halves(top_bottom=False):
    """A 16x16 texture: red on the left (or top) half, blue on the other."""
    img = np.zeros((16, 16, 3), np.uint8)
    if top_bottom:
        img[:8, :, 0] = 255
        img[8:, :, 2] = 255
    else:
        img[:, :8, 0] = 255
        img[:, 8:, 2] = 255
    return img


def _grid(n=6):
    """A flat square facing +Z, (n x n) vertices, quads; UVs = (x, y) in [0, 1]."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], 1)
    Q = [[i * n + j, i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j] for i in range(n - 1) for j in range(n - 1)]
    return V, np.array(Q), V[:, :2].copy()


def _write_obj_folder(d, map_kd="skin.png", texture=True):
    V, Q, UV = _grid()
    d.mkdir()
    lines = ["mtllib look.mtl"] + [f"v {a} {b} {c}" for a, b, c in V] + [f"vt {u} {v}" for u, v in UV]
    half = len(Q) // 2
    lines.append("usemtl skin")
    lines += ["f " + " ".join(f"{i + 1}/{i + 1}" for i in q) for q in Q[:half]]
    lines.append("usemtl paint")
    lines += ["f " + " ".join(f"{i + 1}/{i + 1}" for i in q) for q in Q[half:]]
    (d / "neutral.obj").write_text("\n".join(lines) + "\n")
    (d / "look.mtl").write_text(f"newmtl skin\nKd 0.8 0.8 0.8\nmap_Kd -s 1 1 1 {map_kd}\n"
                                "newmtl paint\nKd 0.0 1.0 0.0\n")
    if texture:
        (d / "skin.png").write_bytes(_png(_halves()))
    return V


def _colour_at(img, camera, x, y):
    c, r = camera.project(np.array([[x, y, 0.0]]))[0].astype(int)
    return img[r, c].astype(int)


def test_obj_mtl_texture_and_colour_reach_the_render(tmp_path):
    V = _write_obj_folder(tmp_path / "c")
    ch = load_character(tmp_path / "c")
    look = ch.appearance
    assert [m.name for m in look.materials] == ["skin", "paint"]
    assert look.materials[0].texture.shape == (16, 16, 3)
    np.testing.assert_allclose(look.materials[1].color, [0, 1, 0])
    assert (look.face_materials[:12] == 0).all() and (look.face_materials[13:] == 1).all()
    cam = Camera.fit(V, 64)
    img = Look(ch).render(ch.neutral, cam)
    assert img.shape == (64, 64, 3)
    # the first half of the faces (y < 0.5) carries the texture: red at u < 0.5, blue beyond
    red, blue = _colour_at(img, cam, 0.2, 0.2), _colour_at(img, cam, 0.8, 0.2)
    assert red[0] > 150 and red[2] < 30, red
    assert blue[2] > 150 and blue[0] < 30, blue
    green = _colour_at(img, cam, 0.5, 0.85)
    assert green[1] > 150 and green[0] < 30 and green[2] < 30, green
    frames = render_frames(np.stack([ch.neutral, ch.neutral]), ch.triangles, cam, look=Look(ch))
    assert frames.shape == (2, 64, 64, 3) and (frames[0] == img).all()


def test_missing_texture_names_the_file(tmp_path):
    _write_obj_folder(tmp_path / "c", texture=False)
    with pytest.raises(InputError, match="map_Kd refers to 'skin.png'"):
        load_character(tmp_path / "c")


def test_untextured_obj_has_no_appearance(tmp_path, ):
    V, Q, _ = _grid()
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "neutral.obj").write_text("\n".join([f"v {a} {b} {c}" for a, b, c in V] +
                                                          ["f " + " ".join(str(i + 1) for i in q) for q in Q]))
    assert load_character(tmp_path / "c").appearance is None


def test_gltf_base_colour_texture_with_flipped_v(tmp_path):
    import pygltflib as g

    V, Q, UV = _grid()
    T = np.concatenate([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]]).astype(np.uint32)
    uv = UV.copy()
    uv[:, 1] = 1.0 - uv[:, 1]          # glTF: v = 0 at the image's top
    png = _png(_halves(top_bottom=True))
    blobs = [V.astype(np.float32).tobytes(), T.tobytes(), uv.astype(np.float32).tobytes(), png]
    offsets = np.cumsum([0] + [len(b) + (-len(b)) % 4 for b in blobs])
    blob = b"".join(b + b"\0" * ((-len(b)) % 4) for b in blobs)
    views = [g.BufferView(buffer=0, byteOffset=int(o), byteLength=len(b)) for o, b in zip(offsets, blobs)]
    acc = [g.Accessor(bufferView=0, componentType=g.FLOAT, count=len(V), type=g.VEC3,
                      min=V.min(0).tolist(), max=V.max(0).tolist()),
           g.Accessor(bufferView=1, componentType=g.UNSIGNED_INT, count=T.size, type=g.SCALAR),
           g.Accessor(bufferView=2, componentType=g.FLOAT, count=len(V), type=g.VEC2)]
    mat = g.Material(name="skin", pbrMetallicRoughness=g.PbrMetallicRoughness(
        baseColorFactor=[1.0, 1.0, 0.5, 1.0], baseColorTexture=g.TextureInfo(index=0)))
    prim = g.Primitive(attributes=g.Attributes(POSITION=0, TEXCOORD_0=2), indices=1, material=0)
    gltf = g.GLTF2(scene=0, scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0)],
                   meshes=[g.Mesh(name="Head", primitives=[prim])], accessors=acc, bufferViews=views,
                   buffers=[g.Buffer(byteLength=len(blob))], materials=[mat],
                   textures=[g.Texture(source=0)], images=[g.Image(bufferView=3, mimeType="image/png")])
    gltf.set_binary_blob(blob)
    gltf.save_binary(str(tmp_path / "head.glb"))
    ch = load_character(tmp_path / "head.glb")
    assert ch.appearance is not None and ch.appearance.materials[0].texture.shape == (16, 16, 3)
    np.testing.assert_allclose(ch.texcoords, UV, atol=1e-6)        # v back to OBJ's convention
    cam = Camera.fit(V, 64)
    img = Look(ch).render(ch.neutral, cam)
    top, bottom = _colour_at(img, cam, 0.5, 0.85), _colour_at(img, cam, 0.5, 0.15)
    assert top[0] > 150 and top[2] < 30, top                         # red: the image's top half
    assert bottom[2] > 60 and bottom[0] < 30, bottom                 # blue x factor 0.5
    # an embedded image as a data: URI reads the same
    gltf.images[0] = g.Image(uri="data:image/png;base64," + base64.b64encode(png).decode(), mimeType="image/png")
    gltf.save_binary(str(tmp_path / "head2.glb"))
    ch2 = load_character(tmp_path / "head2.glb")
    assert (ch2.appearance.materials[0].texture == ch.appearance.materials[0].texture).all()


@pytest.mark.slow
def test_the_emotion_miner_renders_a_textured_target_in_colour_from_the_command_line(demo, tmp_path):
    """``python run.py target.path=<folder with neutral.obj + MTL + PNG> miner=emotion_landmark``:
    the target's renders (in the run's cache) are colour, the untextured source's grey."""
    from framework.io.character_io import save_character_folder
    from test_pipeline import run_cli

    _, t, _ = demo
    d = tmp_path / "target"
    save_character_folder(t, d)
    lo, hi = t.neutral[:, :2].min(0), t.neutral[:, :2].max(0)
    uv = (t.neutral[:, :2] - lo) / (hi - lo)
    (d / "skin.png").write_bytes(_png(_halves()))
    (d / "look.mtl").write_text("newmtl skin\nmap_Kd skin.png\n")
    lines = ["mtllib look.mtl"] + [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in t.neutral]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uv] + ["usemtl skin"]
    lines += ["f " + " ".join(f"{i + 1}/{i + 1}" for i in q if i >= 0) for q in t.polygons]
    (d / "neutral.obj").write_text("\n".join(lines) + "\n")
    cache = tmp_path / "cache"
    run_cli(f"target.path={d}", "backend=latent", "miner=emotion_landmark", "experiment=smoke", "tracking=none",
            f"output_dir={tmp_path / 'out'}", f"cache_dir={cache}")
    shapes = sorted(np.load(f)["images"].shape for f in cache.glob("render-*.npz"))
    assert len(shapes) == 2 and len(shapes[0]) == 3 and shapes[1][-1] == 3, shapes   # grey source, colour target
    colour = next(np.load(f)["images"] for f in cache.glob("render-*.npz") if np.load(f)["images"].ndim == 4)
    left, right = colour[0][:, :100].reshape(-1, 3), colour[0][:, 156:].reshape(-1, 3)
    assert (left[:, 0] > 2 * left[:, 2] + 20).mean() > 0.2      # the texture's red half on the face's left ...
    assert (right[:, 2] > 2 * right[:, 0] + 20).mean() > 0.2    # ... and its blue half on the right
