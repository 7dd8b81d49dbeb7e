"""MikuMikuDance models (.pmx): the whole mesh in the file's vertex order, mirrored from MMD's
left-handed space, its vertex and group morphs as shapes; bone, UV and material morphs left out and
said; damaged files refused in one line."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO
from framework.errors import InputError
from framework.io import load_character, read_obj
from pmx_file import write_pmx

MIRROR = np.array([1.0, 1.0, -1.0], np.float32)


def _demo_pmx(path, t, **kw):
    """The demo target in MMD's space with two of its rig controllers as まばたき and あ, an ARKit
    eyeBlink_L, and a group morph 笑い = 0.5 まばたき + 1 あ."""
    ctrl = list(t.rig)
    morphs = {"まばたき": (t.rig[ctrl[0]] - t.neutral) * MIRROR, "あ": (t.rig[ctrl[1]] - t.neutral) * MIRROR,
              "eyeBlink_L": np.full_like(t.neutral, 0.25) * MIRROR}
    write_pmx(path, t.neutral * MIRROR, t.triangles, morphs, {"笑い": [("まばたき", 0.5), ("あ", 1.0)]}, **kw)
    return ctrl


@pytest.mark.parametrize("utf8,sizes", [(False, (2, 1, 1, 2, 2, 1)), (True, (4, 2, 4, 4, 4, 4))])
def test_a_pmx_reads_as_its_mesh_with_its_vertex_and_group_morphs(demo, tmp_path, utf8, sizes):
    _, t, _ = demo
    ctrl = _demo_pmx(tmp_path / "miku.pmx", t, utf8=utf8, sizes=sizes)
    with pytest.warns(UserWarning, match=r"3 morphs move no vertex of the mesh and are left out: uv \(a UV morph\); "
                                         r"照れ \(a material morph\); 目玉 \(a bone morph \(it turns bones\)\)"):
        ch = load_character(tmp_path / "miku.pmx")
    assert ch.name == "miku" and ch.n_vertices == t.n_vertices
    np.testing.assert_allclose(ch.neutral, t.neutral, atol=1e-6)                  # mirrored back, order kept
    np.testing.assert_array_equal(ch.triangles, t.triangles)
    assert sorted(ch.rig) == sorted(["まばたき", "あ", "笑い"]) and list(ch.blendshapes) == ["eyeBlinkLeft"]
    np.testing.assert_allclose(ch.rig["まばたき"], t.rig[ctrl[0]], atol=1e-5)
    np.testing.assert_allclose(ch.rig["笑い"] - ch.neutral,
                               0.5 * (t.rig[ctrl[0]] - t.neutral) + (t.rig[ctrl[1]] - t.neutral), atol=1e-5)
    np.testing.assert_allclose(ch.blendshapes["eyeBlinkLeft"] - ch.neutral, 0.25, atol=1e-6)


def test_a_morph_name_given_twice_reads_as_its_first_morph_and_says_so(demo, tmp_path):
    """Two vertex morphs named あ (models merged in PMX Editor do this): the first is the one, as MMD's
    lookup by name finds it; a group morph sums the morphs it points at by index."""
    import warnings

    _, t, _ = demo
    ctrl = list(t.rig)
    a1, a2 = (t.rig[ctrl[0]] - t.neutral) * MIRROR, (t.rig[ctrl[1]] - t.neutral) * MIRROR
    write_pmx(tmp_path / "twice.pmx", t.neutral * MIRROR, t.triangles, [("あ", a1), ("い", a2 * 0.5), ("あ", a2)],
              {"笑い": [("い", 2.0)]})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ch = load_character(tmp_path / "twice.pmx")
    said = [str(w.message) for w in caught if "given to more than one morph" in str(w.message)]
    assert len(said) == 1 and said[0].endswith("1 morph names are given to more than one morph; the first of "
                                               "each is used, as MMD does: あ")
    assert sorted(ch.rig) == ["あ", "い", "笑い"]
    np.testing.assert_allclose(ch.rig["あ"], t.rig[ctrl[0]], atol=1e-5)            # the first あ, not the last
    np.testing.assert_allclose(ch.rig["笑い"], t.rig[ctrl[1]], atol=1e-5)


def test_written_back_a_vertex_morph_of_the_same_name_is_replaced_in_place_and_the_rest_appended(demo, tmp_path):
    """write_pmx_with_morphs: jawOpen, which the model has as a vertex morph, is rewritten at its own
    index (so the group morph pointing at it follows, and a rerun updates it); mouthClose is
    appended; 笑い, a group morph there, is left as it is; the bytes before the morphs are the file's."""
    from framework.io.pmx import read_pmx, write_pmx_with_morphs

    _, t, _ = demo
    ctrl = list(t.rig)
    d0, d1 = (t.rig[ctrl[0]] - t.neutral) * MIRROR, (t.rig[ctrl[1]] - t.neutral) * MIRROR
    src, out = tmp_path / "in.pmx", tmp_path / "out.pmx"
    write_pmx(src, t.neutral * MIRROR, t.triangles, {"jawOpen": d0, "あ": d1}, {"笑い": [("jawOpen", 1.0)]})
    new = {"jawOpen": 2.0 * d1 * MIRROR, "mouthClose": 0.5 * d0 * MIRROR, "笑い": d0 * MIRROR}
    assert write_pmx_with_morphs(src, out, new) == ["jawOpen", "mouthClose"]
    a, b = read_pmx(src), read_pmx(out)
    assert b["names"] == a["names"] + ["mouthClose"]
    np.testing.assert_allclose(b["morphs"]["jawOpen"], new["jawOpen"], atol=1e-6)
    np.testing.assert_allclose(b["morphs"]["笑い"], new["jawOpen"], atol=1e-6)          # the group follows
    np.testing.assert_allclose(b["morphs"]["mouthClose"], new["mouthClose"], atol=1e-6)
    np.testing.assert_allclose(b["morphs"]["あ"], a["morphs"]["あ"], atol=0)
    start = a["layout"]["morph_start"]
    assert out.read_bytes()[:start] == src.read_bytes()[:start]


def test_a_damaged_or_older_mmd_file_is_one_line_naming_it(demo, tmp_path):
    _, t, _ = demo
    _demo_pmx(tmp_path / "good.pmx", t)
    data = (tmp_path / "good.pmx").read_bytes()
    cases = {"empty.pmx": (b"", "the file is empty"),
             "old.pmx": (b"Pmd" + data[3:], r"an older PMD model: open it in PMX Editor and save it as \.pmx"),
             "cut.pmx": (data[: len(data) // 2], r"the file ends early .* truncated or not PMX"),
             "v3.pmx": (data[:4] + np.float32(3.0).tobytes() + data[8:], "PMX version 3; only 2.0 and 2.1"),
             "index.pmx": (data[:11] + bytes([3]) + data[12:], r"its vertex index size is 3 bytes"),
             "text.pmx": (b"Not a model at all", "does not start with 'PMX '")}
    for name, (raw, msg) in cases.items():
        (tmp_path / name).write_bytes(raw)
        with pytest.raises(InputError, match=msg):
            load_character(tmp_path / name)


@pytest.mark.slow
def test_the_cli_makes_the_shapes_of_a_pmx_model(demo, tmp_path):
    _, t, _ = demo
    _demo_pmx(tmp_path / "miku.pmx", t)
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, str(REPO / "run.py"), f"target.path={tmp_path / 'miku.pmx'}",
                        f"output_dir={out}", "backend=deformation_transfer", "tracking=none"],
                       cwd=REPO, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    assert f"-> miku ({t.n_vertices} vertices)" in p.stdout
    assert len(list((out / "blendshapes").glob("*.obj"))) == 51 and (out / "miku.glb").exists()
    # miku.pmx: the input model, every byte of it, with the shapes appended as vertex morphs under
    # their ARKit names, but for eyeBlinkLeft, which it has already (as eyeBlink_L) and keeps
    from framework.io.pmx import read_pmx

    m = read_pmx(out / "miku.pmx")
    made = {f.stem: read_obj(f, vertices_only=True).vertices for f in (out / "blendshapes").glob("*.obj")}
    assert m["names"][:7] == ["まばたき", "あ", "eyeBlink_L", "笑い", "目玉", "uv", "照れ"]
    assert sorted(m["names"][7:]) == sorted(set(made) - {"eyeBlinkLeft"}) and len(made) == 51
    for n, x in made.items():
        if n != "eyeBlinkLeft":
            np.testing.assert_allclose(m["morphs"][n] + m["vertices"], x, atol=2e-5)
    np.testing.assert_allclose(m["morphs"]["eyeBlink_L"], 0.25, atol=1e-6)                # its own, kept
    said = __import__("json").loads((out / "arkit_mapping.json").read_text())["pmx"]
    assert said.startswith("miku.pmx: the input model") and "eyeBlink_L, is kept as it was" in said
    with pytest.warns(UserWarning):
        back = load_character(out / "miku.pmx")
    assert sorted(back.rig) == sorted(["まばたき", "あ", "笑い"])
    src, new = (tmp_path / "miku.pmx").read_bytes(), (out / "miku.pmx").read_bytes()
    assert new.endswith(src[-12:]) and new[:200] == src[:200] and len(new) > len(src)
