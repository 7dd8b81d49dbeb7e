"""Whole heads: pieces and meshes besides the skin are found, classified and moved by their kind,
and written back into every output. The shipped demo target gets eyeballs, two rows of teeth,
a lash strip and a far-away hair mesh; known motions are checked with numbers."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from conftest import ICT_NPZ, needs_shared
from framework import parts as P
from framework.io import load_character, write_obj
from framework.io.gltf import read_gltf, write_glb
from test_pipeline import run_cli


def _sphere(centre, radius, subdiv=2):
    m = trimesh.creation.icosphere(subdivisions=subdiv, radius=radius)
    return (m.vertices + centre).astype(np.float32), m.faces.astype(np.int32)


def _box(centre, size):
    m = trimesh.creation.box(extents=size)
    return (m.vertices + centre).astype(np.float32), m.faces.astype(np.int32)


def head_parts(t):
    """(name, vertices, triangles) of parts placed on the demo target from its landmarks."""
    f = P.face_frame(t.neutral, t.landmarks)
    X, Y, Z = f.axes
    s = f.size
    lip = f.lip_line
    out = []
    for side in ("Left", "Right"):
        out.append((f"Eye{side}", *_sphere(f.eyes[side] - 0.32 * s * Z, 0.26 * s)))
    upper = _box(lip + 0.12 * s * Y - 0.25 * s * Z, (0.7 * s, 0.16 * s, 0.15 * s))
    lower = _box(lip - 0.12 * s * Y - 0.3 * s * Z, (0.6 * s, 0.16 * s, 0.15 * s))
    out.append(("Teeth", np.concatenate([upper[0], lower[0]]), np.concatenate([upper[1], lower[1] + len(upper[0])])))
    # a lash strip: a row of skin points above the left eye, lifted a little off the skin
    ids = np.argsort(np.linalg.norm(t.neutral - (f.eyes["Left"] + 0.12 * s * Y), axis=1))[:12]
    pts = t.neutral[ids] + 0.02 * s * Z
    tri = trimesh.Trimesh(np.concatenate([pts, pts + 0.03 * s * Y]), process=False).convex_hull
    out.append(("LashLeft", tri.vertices.astype(np.float32), tri.faces.astype(np.int32)))
    # an anime eye: a cap of a sphere over the right eye's opening, bulging out of the face
    cV, cF = _sphere(f.eyes["Right"] - 0.35 * s * Z, 0.45 * s, subdiv=3)
    keep = (cV - (f.eyes["Right"] - 0.35 * s * Z)) @ Z > 0.3 * s          # the front third of the sphere
    remap = np.cumsum(keep) - 1
    cap = (cV[keep], remap[cF[keep[cF].all(1)]].astype(np.int32))
    out.append(("IrisRight", *cap))
    out.append(("Hair", *_sphere(f.origin + 3.5 * s * Y, 1.5 * s)))
    return out


@pytest.fixture(scope="module")
def avatar(demo, tmp_path_factory):
    """The demo target as a glTF avatar: its skin ('Head') and five more meshes."""
    _, t, _ = demo
    d = tmp_path_factory.mktemp("avatar")
    extra = head_parts(t)
    write_glb(d / "avatar.glb", t.neutral, t.triangles, name="Head", meshes=[(n, V, F, {}) for n, V, F in extra])
    (d / "landmarks.json").write_text(json.dumps({"scheme": "multipie68", "vertices": t.landmarks.tolist()}))
    return d / "avatar.glb", dict((n, (V, F)) for n, V, F in extra)


def test_pieces_weld_primitives_split_by_material():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [5, 5, 5], [6, 5, 5], [5, 6, 5]],
                 np.float32)
    T = np.array([[0, 1, 2], [3, 5, 4], [6, 7, 8]])
    np.testing.assert_array_equal(P.pieces(V, T), [0, 0, 0, 0, 0, 0, 1, 1, 1])


def test_kabsch_and_the_hinged_jaw_recover_a_known_motion():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 3)) + [0, -3, 1]
    pivot = np.array([0.0, 1.0, -2.0])
    from framework.geometry.dr import _exp_rotation

    R = _exp_rotation(np.array([[0.3, 0.05, -0.02]]))[0]
    Y = (X - pivot) @ R.T + pivot
    R1, t1 = P.kabsch(X, Y)
    np.testing.assert_allclose(X @ R1.T + t1, Y, atol=1e-9)
    R2, t2 = P.jaw_fit(X, Y, pivot)  # a pure turn about the hinge: no translation to pay for
    np.testing.assert_allclose(X @ R2.T + t2, Y, atol=1e-6)
    shifted = Y + [0.0, 0.0, 0.4]    # a jaw pushed forward: the translation is paid, mostly made
    R3, t3 = P.jaw_fit(X, shifted, pivot)
    assert np.linalg.norm(X @ R3.T + t3 - shifted) < 0.35 * np.linalg.norm(shifted - X)


def test_eye_convention_turns_each_eye_the_arkit_way(demo):
    _, t, _ = demo
    f = P.face_frame(t.neutral, t.landmarks)
    X, Y, Z = f.axes
    look = lambda n, side: P.eye_rotation(n, side, 30.0, f) @ Z  # noqa: E731  where the eye points
    assert look("eyeLookOutLeft", "Left") @ X == pytest.approx(0.5)     # the character's left: +x
    assert look("eyeLookInLeft", "Left") @ X == pytest.approx(-0.5)
    assert look("eyeLookOutRight", "Right") @ X == pytest.approx(-0.5)
    assert look("eyeLookInRight", "Right") @ X == pytest.approx(0.5)
    assert look("eyeLookUpLeft", "Left") @ Y == pytest.approx(0.5)
    assert look("eyeLookDownRight", "Right") @ Y == pytest.approx(-0.5)
    assert P.eye_rotation("eyeLookOutLeft", "Right", 30.0, f) is None and P.eye_rotation("jawOpen", "Left", 30, f) is None


def test_parts_are_classified_from_the_landmarks(avatar):
    ch = load_character(avatar[0])
    assert [m.name for m in ch.meshes] == ["EyeLeft", "EyeRight", "Teeth", "LashLeft", "IrisRight", "Hair"]
    head = P.find_parts(ch)
    kinds = {p.name: (p.kind, p.side) for p in head.parts}
    assert kinds == {"EyeLeft": ("eye", "Left"), "EyeRight": ("eye", "Right"), "Teeth/piece0": ("static", ""),
                     "Teeth/piece1": ("jaw", ""), "LashLeft": ("bound", ""), "IrisRight": ("eye", "Right"),
                     "Hair": ("untouched", "")}, kinds
    forced = P.find_parts(ch, {"Hair": "bound", "Teeth": "static"})
    assert {p.name: p.kind for p in forced.parts}["Hair"] == "bound"
    assert {p.name: p.kind for p in forced.parts}["Teeth/piece1"] == "static"
    with pytest.raises(ValueError, match="unknown part kind 'teeth'"):
        P.find_parts(ch, {"Teeth": "teeth"})
    import shutil

    vrm = shutil.copy(avatar[0], avatar[0].with_name("avatar_vrm.vrm"))  # VRoid's VRM: a GLB by another name
    assert [m.name for m in load_character(vrm).meshes] == [m.name for m in ch.meshes]


def test_each_kind_moves_by_its_rule(avatar, demo):
    s, t, gt = demo
    ch = load_character(avatar[0])
    head = P.find_parts(ch)
    full, meshes, report = P.move_parts(head, {n: gt[n] for n in ("jawOpen", "eyeLookOutLeft", "eyeBlinkLeft",
                                                                    "mouthSmileLeft")})
    N = {m.name: m.neutral.astype(np.float64) for m in ch.meshes}
    T = meshes["Teeth"]
    upper, lower = [p for p in head.parts if p.mesh == "Teeth"]
    # jawOpen: the lower row moves rigidly (pairwise distances kept), down; the upper stays
    L0, L1 = N["Teeth"][lower.ids], T["jawOpen"][lower.ids]
    d0, d1 = (np.linalg.norm(a[:, None] - a[None], axis=2) for a in (L0, L1))
    assert np.abs(d1 - d0).max() < 1e-4 * head.frame.size
    assert ((L1 - L0) @ head.frame.axes[1]).mean() < -0.02 * head.frame.size
    np.testing.assert_array_equal(T["jawOpen"][upper.ids], N["Teeth"][upper.ids])
    np.testing.assert_array_equal(T["mouthSmileLeft"], N["Teeth"])       # the mouth's shapes move no bone
    # eyeLookOutLeft: the left eye turns 30 degrees about its centre towards the character's left
    E0, E1 = N["EyeLeft"], meshes["EyeLeft"]["eyeLookOutLeft"]
    c = next(p for p in head.parts if p.mesh == "EyeLeft").centre
    np.testing.assert_allclose(np.linalg.norm(E1 - c, axis=1), np.linalg.norm(E0 - c, axis=1), rtol=1e-5)
    k = np.argmax((E0 - c) @ head.frame.axes[2])          # the eye's front (its pupil)
    ang = np.degrees(np.arccos(np.clip((E0[k] - c) @ (E1[k] - c) / np.linalg.norm(E0[k] - c) ** 2, -1, 1)))
    assert ang == pytest.approx(30.0, abs=0.5)
    assert (E1[k] - E0[k]) @ head.frame.axes[0] > 0.1 * head.frame.size
    assert "EyeRight" not in meshes  # none of these four shapes turns the right eye: it passes through
    np.testing.assert_array_equal(meshes["EyeLeft"]["eyeBlinkLeft"], N["EyeLeft"])
    # eyeBlinkLeft: the lash strip follows the lid (about as far as the skin under it moves)
    lash = meshes["LashLeft"]["eyeBlinkLeft"] - N["LashLeft"]
    near = np.argsort(np.linalg.norm(t.neutral[:, None] - N["LashLeft"][None], axis=2).min(1))[:12]
    lid = (gt["eyeBlinkLeft"] - t.neutral)[near]
    assert np.linalg.norm(lash, axis=1).mean() == pytest.approx(np.linalg.norm(lid, axis=1).mean(), rel=0.5)
    assert "Hair" not in meshes and report["Teeth/piece1"]["shapes_moved"] == 1  # jawOpen only


def test_an_avatar_comes_back_whole_from_the_command_line(avatar, tmp_path):
    path, extra = avatar
    out = tmp_path / "out"
    p = run_cli(f"target.path={path}", f"output_dir={out}", "backend=deformation_transfer", "tracking=none")
    assert "parts: 1 jaw, 3 eye, 1 bound, 1 static, 1 untouched" in p.stdout, p.stdout[-2000:]
    g = read_gltf(out / "avatar.glb")
    assert g.name == "Head" and [o.name for o in g.others] == list(extra)
    for o in g.others:  # every input mesh, in its own vertex order; the face's carry the shapes
        np.testing.assert_allclose(o.vertices, extra[o.name][0], atol=1e-6)
        assert len(o.target_names) == (0 if o.name == "Hair" else len(g.target_names) == 51 and 51)
    d = dict(zip(g.others[2].target_names, g.others[2].target_deltas))  # Teeth
    assert np.abs(d["jawOpen"]).max() > 0 and np.abs(d["eyeBlinkLeft"]).max() == 0
    eye = dict(zip(g.others[0].target_names, g.others[0].target_deltas))
    assert np.abs(eye["eyeLookUpLeft"]).max() > 0 and np.abs(eye["jawOpen"]).max() == 0
    assert sorted(q.name for q in (out / "parts").iterdir()) == ["EyeLeft", "EyeRight", "IrisRight", "LashLeft", "Teeth"]
    teeth_obj = load_character(out / "parts" / "Teeth" / "jawOpen.obj")
    np.testing.assert_allclose(teeth_obj.neutral, extra["Teeth"][0] + d["jawOpen"], atol=1e-5)
    from framework.io.usd import read_usd_blendshapes

    V, shapes = read_usd_blendshapes(out / "avatar.usdc", prim="Teeth")
    np.testing.assert_allclose(shapes["jawOpen"], d["jawOpen"], atol=1e-6)
    m = json.loads((out / "metrics.json").read_text())
    assert m["parts"]["EyeLeft"]["kind"] == "eye" and "round" in m["parts"]["EyeLeft"]["why"]
    assert isinstance(m["penetration"], dict)
    assert "Parts" in (out / "report.html").read_text()
    # parts=off: the head alone moves, the file's other meshes get no shapes (as before parts)
    off = run_cli(f"target.path={path}", f"output_dir={tmp_path / 'off'}", "backend=deformation_transfer",
                  "tracking=none", "parts=off")
    assert "parts:" not in off.stdout and not (tmp_path / "off" / "parts").exists()


def test_a_glb_copy_keeps_the_artists_targets_and_their_animation(tmp_path, demo):
    from framework.io.gltf import write_gltf_with_shapes

    _, t, gt = demo
    src = tmp_path / "in.glb"
    viseme = {"viseme_aa": gt["jawOpen"] - t.neutral, "jawOpen": 0.5 * (gt["jawOpen"] - t.neutral)}
    W = np.array([[0.0, 0.0], [1.0, 0.5]], np.float32)
    write_glb(src, t.neutral, t.triangles, viseme, weights=W, name="Head", meshes=[("Teeth", *_box([0, 0, 0], (1, 1, 1)), {})])
    g0 = read_gltf(src)
    new = {"jawOpen": gt["jawOpen"] - t.neutral, "eyeBlinkLeft": gt["eyeBlinkLeft"] - t.neutral}
    teeth = {"jawOpen": np.full((8, 3), 0.1, np.float32)}
    write_gltf_with_shapes(src, tmp_path / "out.glb", {0: new, 1: teeth}, {0: g0.matrix, 1: g0.others[0].matrix},
                           {0: g0.primitive_sizes, 1: g0.others[0].primitive_sizes})
    g = read_gltf(tmp_path / "out.glb")
    assert g.target_names == ["viseme_aa", "jawOpen", "eyeBlinkLeft"]  # replaced in place, then appended
    np.testing.assert_allclose(g.target_deltas[0], viseme["viseme_aa"], atol=1e-6)
    np.testing.assert_allclose(g.target_deltas[1], new["jawOpen"], atol=1e-6)
    assert g.weights.shape == (2, 3) and (g.weights[:, :2] == W).all() and (g.weights[:, 2] == 0).all()
    assert g.others[0].target_names == ["jawOpen"] and np.allclose(g.others[0].target_deltas[0], 0.1)


def test_obj_objects_name_the_parts_and_come_back_in_outputs(demo, tmp_path):
    from framework.io.obj import read_obj

    _, t, _ = demo
    f = P.face_frame(t.neutral, t.landmarks)
    eye_v, eye_f = _sphere(f.eyes["Left"] - 0.32 * f.size * f.axes[2], 0.26 * f.size)
    V = np.concatenate([t.neutral, eye_v])
    F = np.concatenate([t.triangles, eye_f + t.n_vertices])
    obj = tmp_path / "head.obj"
    write_obj(obj, V, F, groups=[("Skin", 0), ("EyeL", len(t.triangles))])
    back = read_obj(obj)
    assert back.groups == [("Skin", 0), ("EyeL", len(t.triangles))] and len(back.vertices) == len(V)
    ch = load_character(obj).replace(landmarks=t.landmarks)
    head = P.find_parts(ch)
    assert [(p.name, p.kind) for p in head.parts] == [("EyeL", "eye")] and len(head.skin_ids) == t.n_vertices


@needs_shared
@pytest.mark.slow
def test_ict_whole_head_moves_its_teeth_with_the_jaw(tmp_path):
    """ICT FaceKit's full head as a multi-mesh avatar: jaw* on the lower teeth, gums and tongue
    within 0.5 of ICT's own, eyeLook* on the eyes (truth made at 25 degrees, the tool's 30)."""
    from framework.benchmark import benchmark_source, make_multipart_case

    case = make_multipart_case(ICT_NPZ, tmp_path, benchmark_source(ICT_NPZ))
    out = tmp_path / "out"
    run_cli(f"source.path={case / 'source'}", f"target.path={case / 'target'}", f"target.groundtruth={case / 'truth'}",
            f"output_dir={out}", "backend=deformation_transfer", "tracking=none")
    m = json.loads((out / "metrics.json").read_text())
    s = m["part_scores"]
    assert s["jaw"]["n_shapes"] == 4 and max(v["rel"] for v in s["jaw"]["per_shape"].values()) < 0.5, s["jaw"]
    assert s["eye"]["n_shapes"] == 8 and s["eye"]["rel_mean"] == pytest.approx(0.2, abs=0.03)
    assert s["skin"]["rel_mean"] == pytest.approx(m["summary"]["all"]["rel_mean"])


def test_two_runs_of_an_avatar_write_the_same_files(avatar, tmp_path):
    import filecmp
    import shutil

    out, outs = tmp_path / "out", [tmp_path / "a", tmp_path / "b"]
    for keep in outs:  # the same command twice (its output_dir is in config.yaml)
        run_cli(f"target.path={avatar[0]}", f"output_dir={out}", "backend=deformation_transfer", "tracking=none")
        shutil.move(out, keep)
    files = sorted(str(p.relative_to(outs[0])) for p in outs[0].rglob("*") if p.is_file())
    assert "avatar.glb" in files and "parts/Teeth/jawOpen.obj" in files
    differ = [f for f in files if f not in ("timings.json", "memory.json", "report.html")
              and not filecmp.cmp(outs[0] / f, outs[1] / f, shallow=False)]
    assert differ == []


def test_the_meshs_own_rig_moves_its_teeth_where_the_head_shares_it(avatar, demo):
    _, t, gt = demo
    ch = load_character(avatar[0])
    teeth = next(m for m in ch.meshes if m.name == "Teeth")
    head = P.find_parts(ch)
    lower = next(p for p in head.parts if p.name == "Teeth/piece1")
    drawn = teeth.neutral.copy()
    drawn[lower.ids] += np.array([0.0, -0.3, 0.1], np.float32) * head.frame.size   # the artist's viseme_aa teeth
    ch.rig = {"viseme_aa": gt["jawOpen"], "viseme_O": gt["mouthFunnel"]}
    teeth.rig = {"viseme_aa": drawn, "viseme_O": teeth.neutral.copy()}
    full, meshes, report = P.move_parts(head, {"jawOpen": 0.5 * (gt["jawOpen"] - t.neutral) + t.neutral,
                                               "jawLeft": gt["jawLeft"]})
    # half the head's viseme_aa makes this jawOpen: half the artist's teeth motion
    np.testing.assert_allclose(meshes["Teeth"]["jawOpen"], 0.5 * (drawn - teeth.neutral) + teeth.neutral, atol=1e-4)
    assert report["Teeth/piece1"]["from_rig"] == {"jawOpen": {"viseme_aa": 0.5}}
    # jawLeft is nothing the visemes make: the jaw's rigid rule
    assert np.abs(meshes["Teeth"]["jawLeft"] - teeth.neutral).max() > 0 and "jawLeft" not in report["Teeth/piece1"]["from_rig"]


def test_landmarks_are_found_on_the_head_with_its_eyes_and_teeth(avatar, demo):
    """Rendered with its inner meshes, an avatar's eyes are not holes: fewer rays fall through,
    and the 68 points land as close to the stored ones as on the bare head (measured 0.067 vs
    0.071 eye-corner distances, 2 vs 14 rays missed)."""
    from framework.landmarks import detect_landmarks, with_inner_meshes

    _, t, _ = demo
    ch = load_character(avatar[0])
    V, T = with_inner_meshes(ch)
    assert len(V) == t.n_vertices + sum(len(m.neutral) for m in ch.meshes if m.name != "Hair")  # hair is outside
    bare, rb = detect_landmarks(t.replace(meshes=[]))
    ids, ra = detect_landmarks(ch)
    assert ids.max() < t.n_vertices  # head vertices only
    eye = np.linalg.norm(t.neutral[t.landmarks[36]] - t.neutral[t.landmarks[45]])
    err = lambda x: np.linalg.norm(t.neutral[x] - t.neutral[t.landmarks], axis=1).mean() / eye  # noqa: E731
    assert err(ids) <= err(bare) + 0.01 and ra["rays_missed"] < rb["rays_missed"]


def test_a_textured_avatar_renders_its_eyes_with_the_skin(avatar):
    """The eyes of a textured file are drawn with the skin (the emotion miner's renders): the
    skin's appearance gets the eye parts as static pieces, in their own material."""
    from framework.appearance import Appearance, Material
    from framework.render import Camera, Look

    ch = load_character(avatar[0])
    ch = ch.replace(appearance=Appearance([Material("skin", np.array([0.9, 0.7, 0.6], np.float32)),
                                           Material("iris", np.array([0.05, 0.05, 0.3], np.float32))],
                                          np.zeros(len(ch.polygons), np.int32)))
    for m in ch.meshes:
        m.triangle_materials = np.ones(len(m.triangles), np.int32)
    head = P.find_parts(ch)
    assert sorted(p.name for p in head.skin.appearance.pieces) == ["EyeLeft", "EyeRight", "IrisRight"]
    cam = Camera.fit_face(head.skin.neutral, head.skin.landmarks, 128)
    img = Look(head.skin).render(head.skin.neutral, cam).astype(int)
    f = P.face_frame(ch.neutral, ch.landmarks)
    c, r = cam.project(f.eyes["Right"][None])[0].astype(int)
    assert img[r, c, 2] > 2 * img[r, c, 0], img[r, c]            # the iris cap, bulging out of the face: blue
    c, r = cam.project(f.origin[None])[0].astype(int)
    assert img[r, c, 0] > img[r, c, 2], img[r, c]                # the skin between: skin colour
    untextured = P.find_parts(load_character(avatar[0]))
    assert untextured.skin.appearance is None


def test_penetration_is_how_far_the_skin_passes_into_a_part_beyond_the_neutral(avatar):
    """The skin point nearest the left eyeball pushed into it by a known depth reads as that depth
    (in eye distances) where the eye stays, and where the eye itself moves onto the skin the same
    depth comes from the eye's move; a shape that moves neither is left out."""
    ch = load_character(avatar[0])
    head = P.find_parts(ch)
    eye = next(p for p in head.parts if p.name == "EyeLeft")
    E = next(m for m in ch.meshes if m.name == "EyeLeft").neutral.astype(np.float64)
    centre, s = E.mean(0), head.frame.size
    radius = np.linalg.norm(E - centre, axis=1).mean()
    skin = ch.neutral.astype(np.float64)
    near = head.skin_ids[np.argmin(np.linalg.norm(skin[head.skin_ids] - centre, axis=1))]
    out = skin[near] - centre
    out /= np.linalg.norm(out)
    gap = np.linalg.norm(skin[near] - centre) - radius          # the skin point lies this far outside
    depth = 0.05 * s
    pushed = skin.copy()
    pushed[near] = centre + out * (radius - depth)
    full = {"pushed": pushed.astype(np.float32), "still": ch.neutral, "eyeMoves": ch.neutral}
    moved = E + out * (gap + depth)                             # the eye moves onto the point instead
    got = P.penetration(head, full, {"EyeLeft": {"eyeMoves": moved.astype(np.float32)}})
    assert gap > 0 and "still" not in got["EyeLeft"]
    # the icosphere's faces lie a little inside its vertices' radius: the depth to its surface is a bit less
    assert got["EyeLeft"]["pushed"] == pytest.approx(depth / s, rel=0.1)
    assert got["EyeLeft"]["eyeMoves"] == pytest.approx(depth / s, rel=0.1)
    assert eye.kind == "eye"
