"""Malformed inputs, made by hypothesis: every loader gives a clear error or a correct result.

Each property starts from a small valid file (the octahedron test character, with blendshapes, a
rig, an animation and landmarks), damages it in ways a broken exporter or a truncated copy does,
and loads it the way ``python run.py`` does. What may come back:

- an :class:`InputError` that names the damaged file or its folder, or
- a character that passes :meth:`Character.validate` again (finite, every array the neutral's
  vertex count, faces within range): the damage did not matter (a NaN in a comment line, say).

Anything else -- an ``IndexError``, a ``KeyError``, a ``MemoryError`` from a count the file does not
hold, a hang (hypothesis' deadline) -- fails the property. The command-line side (one line on
stderr, exit status 2, no output folder, no MLflow run left RUNNING) is in tests/test_cli_errors.py.
"""
from __future__ import annotations

import json
import os
import struct
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from framework.character import Character
from framework.errors import InputError
from framework.io import load_character, load_shapes, save_character_folder, write_character_glb
from conftest import tetra_character

#: examples per property: 8 properties x 400 inputs (about 3,200, ~30 s) plus 8 CSV files in the
#: suite; BLENDFORGE_FUZZ_EXAMPLES=5000 BLENDFORGE_FUZZ_RANDOM=1 searches wider (new inputs each run)
N = int(os.environ.get("BLENDFORGE_FUZZ_EXAMPLES", 400))
FUZZ = settings(max_examples=N, deadline=4000, derandomize=not os.environ.get("BLENDFORGE_FUZZ_RANDOM"), database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def rich_character() -> Character:
    ch = tetra_character("fuzzed")
    V = ch.neutral
    ch.blendshapes = {"jawOpen": V + [0, -0.1, 0], "eyeBlinkLeft": V * 1.05}
    ch.rig = {"vrc.v_aa": V + [0, -0.2, 0]}
    ch.animation = np.stack([V, V + 0.01, V - 0.01])
    ch.landmarks = np.full(68, -1, np.int32)
    ch.landmarks[:6] = np.arange(6)
    return ch.validate()


def outcome(load, path: Path) -> str:
    """Load; 'error' for a clear InputError, 'ok' for a valid result; anything else raises."""
    try:
        ch = load(path)
    except InputError as e:
        msg = str(e)
        assert msg and "\n" not in msg.strip(), f"a multi-line message: {msg!r}"
        named = {str(path), path.name, str(path.parent)}
        assert any(n in msg for n in named), f"the message does not name the file: {msg!r}"
        return "error"
    if isinstance(ch, dict):  # load_shapes
        for s in ch.values():
            assert s.dtype == np.float32 and np.isfinite(s).all()
        return "ok"
    ch.validate()
    assert np.isfinite(ch.neutral).all() and ch.polygons.max() < ch.n_vertices
    return "ok"


# ---- OBJ -----------------------------------------------------------------------------------

BAD_TOKENS = ["nan", "inf", "-inf", "1e999", "abc", "", "0x10", "1,5", "99999999999", "-0", "1/2/3",
              "\x00", "\xff\xfe", "0", "-1", "-99", "7", "3.5"]

line_edits = st.lists(st.tuples(
    st.sampled_from(["token", "delete", "duplicate", "insert", "truncate_line"]),
    st.integers(0, 10_000), st.integers(0, 5), st.sampled_from(BAD_TOKENS),
    st.sampled_from(["v 1 2", "f 1", "f 1 2 3 4 5 6 7 8", "vt 0.5", "f 1/1 2/99 3/1", "v 1 2 3 4",
                     "o second", "g part", "usemtl x", "# nan", "vn 0 0 1", "f -1 -2 -3", "f 0 1 2"])),
    min_size=1, max_size=4)


def edit_lines(text: str, edits) -> str:
    lines = text.splitlines()
    for kind, at, col, tok, extra in edits:
        if not lines:
            lines = [extra]
            continue
        i = at % len(lines)
        if kind == "token":
            parts = lines[i].split(" ")
            parts[min(col, len(parts) - 1)] = tok
            lines[i] = " ".join(parts)
        elif kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "insert":
            lines.insert(i, extra)
        else:
            lines[i] = lines[i][: col]
    return "\n".join(lines) + "\n"


@FUZZ
@given(edits=line_edits, which=st.sampled_from(["neutral.obj", "blendshapes/jawOpen.obj",
                                                "rig/vrc.v_aa.obj"]))
def test_damaged_obj_lines(edits, which):
    with tempfile.TemporaryDirectory() as d:
        folder = save_character_folder(rich_character(), Path(d) / "c")
        f = folder / which
        f.write_text(edit_lines(f.read_text(), edits))
        outcome(load_character, folder)


@FUZZ
@given(cut=st.floats(0, 1), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=6),
       which=st.sampled_from(["neutral.obj", "blendshapes/eyeBlinkLeft.obj", "animation.npz",
                              "landmarks.json"]))
def test_truncated_and_flipped_bytes(cut, flips, which):
    with tempfile.TemporaryDirectory() as d:
        folder = save_character_folder(rich_character(), Path(d) / "c")
        f = folder / which
        b = bytearray(f.read_bytes())
        for pos, val in flips:
            if b:
                b[int(pos * (len(b) - 1))] = val
        f.write_bytes(bytes(b[: max(0, int(cut * len(b)))] if cut < 0.98 else b))
        outcome(load_character, folder)


# ---- JSON ------------------------------------------------------------------------------------

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=70) | st.dictionaries(
        st.sampled_from(["scheme", "vertices", "units", "x"]) | st.text(max_size=5), kids, max_size=4),
    max_leaves=80)


@FUZZ
@given(value=json_values, which=st.sampled_from(["landmarks.json", "character.json"]),
       raw=st.booleans())
def test_any_json_in_the_character_files(value, which, raw):
    with tempfile.TemporaryDirectory() as d:
        folder = save_character_folder(rich_character(), Path(d) / "c")
        text = json.dumps(value) if raw else json.dumps({"scheme": "multipie68", "vertices": value}
                                                         if which == "landmarks.json" else {"units": value})
        (folder / which).write_text(text)
        outcome(load_character, folder)


# ---- glTF / GLB --------------------------------------------------------------------------------

def glb_parts(ch: Character) -> tuple[dict, bytes]:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.glb"
        shapes = dict(ch.blendshapes)
        write_character_glb(p, ch, shapes)
        b = p.read_bytes()
    n = struct.unpack_from("<I", b, 12)[0]
    gltf = json.loads(b[20:20 + n])
    rest = b[20 + n:]
    blen = struct.unpack_from("<I", rest, 0)[0]
    return gltf, rest[8:8 + blen]


def make_glb(gltf: dict, blob: bytes) -> bytes:
    j = json.dumps(gltf).encode()
    j += b" " * (-len(j) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(j), b"JSON") + j + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


GLTF_FIELDS = [("accessors", "count"), ("accessors", "byteOffset"), ("accessors", "componentType"),
               ("accessors", "type"), ("accessors", "bufferView"), ("accessors", "normalized"),
               ("bufferViews", "byteLength"), ("bufferViews", "byteOffset"),
               ("bufferViews", "byteStride"), ("bufferViews", "buffer"), ("buffers", "byteLength"),
               ("buffers", "uri"), ("meshes", "primitives"), ("nodes", "mesh"), ("nodes", "matrix"),
               ("nodes", "scale"), ("scenes", "nodes")]
gltf_values = (st.integers(-3, 12) | st.sampled_from([2**31, 2**40, 8 * 1024**3, 5120, 5121, 5123, 5125, 5126])
               | st.sampled_from(["VEC3", "SCALAR", "MAT4", "nope", "data:,", "missing.bin", ""])
               | st.none() | st.floats(allow_nan=True) | st.lists(st.floats(allow_nan=True), max_size=16))


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(GLTF_FIELDS), st.integers(0, 40), gltf_values),
                      min_size=1, max_size=3),
       prim_edit=st.sampled_from([None, "indices", "POSITION", "target", "mode", "weights", "names",
                                  "sparse"]),
       prim_value=gltf_values)
def test_damaged_gltf_json(edits, prim_edit, prim_value):
    gltf, blob = glb_parts(rich_character())
    prim = gltf["meshes"][0]["primitives"][0]
    if prim_edit == "indices":
        prim["indices"] = prim_value
    elif prim_edit == "POSITION":
        prim["attributes"]["POSITION"] = prim_value
    elif prim_edit == "target":
        prim.setdefault("targets", [{}])[0]["POSITION"] = prim_value
    elif prim_edit == "mode":
        prim["mode"] = prim_value
    elif prim_edit == "weights":
        gltf["meshes"][0]["weights"] = prim_value
    elif prim_edit == "names":
        gltf["meshes"][0].setdefault("extras", {})["targetNames"] = prim_value
    elif prim_edit == "sparse":  # a sparse accessor whose indices may point anywhere
        gltf["accessors"][prim["attributes"]["POSITION"]]["sparse"] = {
            "count": prim_value if isinstance(prim_value, int) else 2,
            "indices": {"bufferView": 0, "byteOffset": 0, "componentType": 5125},
            "values": {"bufferView": 0, "byteOffset": 0}}
    for (top, key), i, val in edits:
        items = gltf.get(top) or []
        if items:
            items[i % len(items)][key] = val
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.glb"
        p.write_bytes(make_glb(gltf, blob))
        outcome(load_character, p)


@FUZZ
@given(cut=st.floats(0, 1), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=8),
       as_text=st.booleans())
def test_damaged_glb_bytes(cut, flips, as_text):
    gltf, blob = glb_parts(rich_character())
    with tempfile.TemporaryDirectory() as d:
        if as_text:  # .gltf with the buffer as a data: URI
            import base64

            gltf["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
            b = bytearray(json.dumps(gltf).encode())
            p = Path(d) / "c.gltf"
        else:
            b = bytearray(make_glb(gltf, blob))
            p = Path(d) / "c.glb"
        for pos, val in flips:
            b[int(pos * (len(b) - 1))] = val
        p.write_bytes(bytes(b[: int(cut * len(b))] if cut < 0.98 else b))
        outcome(load_character, p)


# ---- npz ---------------------------------------------------------------------------------------

NPZ_KEYS = ["neutral", "polygons", "faces", "triangles", "names", "deltas", "blendshape_names",
            "blendshape_deltas", "rig_names", "rig_deltas", "expression_names", "expression_deltas",
            "animation", "landmarks", "landmarks_multipie68", "units", "name"]


@st.composite
def npz_arrays(draw):
    ch = rich_character()
    arrays = {"neutral": ch.neutral, "polygons": ch.polygons,
              "blendshape_names": np.array(list(ch.blendshapes)),
              "blendshape_deltas": np.stack([s - ch.neutral for s in ch.blendshapes.values()]),
              "rig_names": np.array(list(ch.rig)), "rig_deltas": np.stack([s - ch.neutral for s in ch.rig.values()]),
              "animation": ch.animation, "landmarks": ch.landmarks, "units": np.array("m")}
    for _ in range(draw(st.integers(1, 3))):
        key = draw(st.sampled_from(NPZ_KEYS))
        kind = draw(st.sampled_from(["drop", "shape", "dtype", "value", "strings"]))
        if kind == "drop":
            arrays.pop(key, None)
            continue
        shape = tuple(draw(st.lists(st.integers(0, 7), min_size=0, max_size=3)))
        if kind == "strings":
            arrays[key] = np.array(draw(st.lists(st.sampled_from(["jawOpen", "JawOpen", "x", ""]), max_size=4)))
        elif kind == "dtype":
            arrays[key] = np.zeros(shape, draw(st.sampled_from([np.int8, np.float16, np.complex64, np.bool_, "U3"])))
        elif kind == "value" and key in arrays and arrays[key].dtype.kind in "fi" and arrays[key].size:
            a = arrays[key].astype(np.float64).copy()
            a.flat[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -1, 1e9, 6, 68]))
            arrays[key] = a.astype(arrays[key].dtype) if arrays[key].dtype.kind == "f" else a.astype(np.int64)
        else:
            arrays[key] = np.full(shape, draw(st.sampled_from([0.0, 1.0, -1.0, np.nan])))
    return arrays


@FUZZ
@given(arrays=npz_arrays(), zip_damage=st.sampled_from([None, "truncate", "not_zip", "pickled"]))
def test_damaged_npz(arrays, zip_damage):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.npz"
        if zip_damage == "pickled":
            arrays = dict(arrays, names=np.array([{"a": 1}], dtype=object))
        np.savez(p, **arrays)
        if zip_damage == "truncate":
            p.write_bytes(p.read_bytes()[:200])
        elif zip_damage == "not_zip":
            p.write_bytes(b"PK\x03\x04" + b"\0" * 40)
        outcome(load_character, p)


# ---- ground truth folder and the animation of a character folder ----------------------------------

@FUZZ
@given(n_vertices=st.integers(0, 9), names=st.lists(st.sampled_from(
    ["jawOpen", "JawOpen", "jaw_open", "mouthSmile_L", "mouthSmileLeft", "notAShape", "eyeBlinkLeft"]),
    min_size=1, max_size=4, unique=True), nan=st.booleans())
def test_ground_truth_folders(n_vertices, names, nan):
    like = rich_character()
    with tempfile.TemporaryDirectory() as d:
        gt = Path(d) / "truth"
        gt.mkdir()
        for n in names:
            V = np.ones((n_vertices, 3)) * (np.nan if nan else 0.5)
            (gt / f"{n}.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V))
        outcome(lambda p: load_shapes(p, like), gt)


@FUZZ
@given(shape=st.lists(st.integers(0, 8), min_size=0, max_size=4), bad=st.sampled_from([None, np.nan, np.inf]),
       key=st.sampled_from(["frames", "poses"]), dtype=st.sampled_from([np.float32, np.float64, np.int32, np.bool_]))
def test_any_animation_npz(shape, bad, key, dtype):
    with tempfile.TemporaryDirectory() as d:
        folder = save_character_folder(rich_character(), Path(d) / "c")
        a = np.zeros(tuple(shape), dtype)
        if bad is not None and a.size and dtype in (np.float32, np.float64):
            a.flat[0] = bad
        np.savez(folder / "animation.npz", **{key: a})
        outcome(load_character, folder)


def test_the_fuzzer_can_fail():
    """The property's checker rejects what it must (so a pass above means something)."""
    with pytest.raises(AssertionError, match="does not name"):
        outcome(lambda p: (_ for _ in ()).throw(InputError("elsewhere.obj", "bad")), Path("/x/c.obj"))
    with pytest.raises(IndexError):
        outcome(lambda p: [][1], Path("/x/c.obj"))


@pytest.mark.parametrize("text", ["", "Timecode,BlendShapeCount\n", "Timecode,EyeBlinkLeft\n00:00:00:01.0,abc\n",
                                  "Timecode,EyeBlinkLeft\n00:00:00:01.0\n", "\xff\xfe\x00", "a,b,c\n1,2,3\n",
                                  "Timecode,EyeBlinkLeft,EyeBlinkLeft\n00:00:00:01.0,0.5,0.5\n",
                                  "Timecode,EyeBlinkLeft\n00:00:00:01.0,nan\n"])
def test_damaged_live_link_csv(tmp_path, text):
    from framework.retarget import read_performance

    p = tmp_path / "take.csv"
    p.write_bytes(text.encode("utf-8", "surrogateescape") if isinstance(text, str) else text)
    try:
        perf = read_performance(p)
    except InputError as e:
        assert "take.csv" in str(e)
        return
    w = np.asarray(perf.weights)
    assert np.isfinite(w).all() and len(perf.names) == w.shape[1]
