"""Heads that face another way than +Z with Y up: turned for the work, written as they came."""
import json

import numpy as np
import pytest

from framework import orientation as O
from framework.io import load_character, save_character_folder
from framework.io.gltf import read_gltf, write_glb
from test_parts import head_parts
from test_pipeline import run_cli


def test_the_quarter_turns_are_exact_and_the_landmarks_name_the_one_a_head_needs(demo):
    """For each of the 24 quarter turns Q, a head turned by Q is found to need Q's inverse, and
    turning it back gives the very numbers it had; an upright head, or one tilted 30 degrees,
    needs none."""
    _, t, _ = demo
    assert len(O._ROTATIONS) == 24 and O.facing_turn(t.neutral, t.landmarks) is None
    for Q in O._ROTATIONS:
        V = O.turn_points(t.neutral, Q)
        R = O.facing_turn(V, t.landmarks)
        if np.array_equal(Q, np.eye(3)):
            assert R is None
            continue
        np.testing.assert_array_equal(R, Q.T)
        assert np.array_equal(O.turn_points(V, R), t.neutral)   # bit for bit
    a = np.radians(30)
    tilt = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    assert O.facing_turn(t.neutral @ tilt.T, t.landmarks) is None
    assert [O.describe(R) for R in O.FACINGS] == ["faces +Z with Y up", "faces -Z with Y up", "faces -Y with Z up",
                                                  "faces +Y with Z up", "faces +X with Y up", "faces -X with Y up"]
    # a character turned twice knows its turn from the positions read, and comes back as read
    R1, R2 = O.FACINGS[2], O.FACINGS[4]
    c = O.turn_character(O.turn_character(t, R1), R2)
    np.testing.assert_array_equal(c.turn, R2 @ R1)
    back = O.as_read(c)
    assert back.turn is None and np.array_equal(back.neutral, t.neutral)
    assert all(np.array_equal(back.blendshapes[n], t.blendshapes[n]) for n in t.blendshapes)


def test_a_head_without_landmarks_is_looked_for_in_each_facing(demo):
    """The demo target exported Z-up (facing -Y) with no landmarks: the detector finds no face
    as it lies, finds it turned, and the landmarks are those of the upright head exactly (the
    turned positions are the upright ones, bit for bit, so the renders are the same)."""
    from framework.landmarks import LandmarkDetectionError, detect_landmarks, detect_landmarks_any_facing

    _, t, _ = demo
    up, rep_up = detect_landmarks(t.replace(landmarks=None))
    zup = O.turn_character(t.replace(landmarks=None), O.FACINGS[2].T)   # as a Z-up file holds it
    with pytest.raises(LandmarkDetectionError):
        detect_landmarks(zup)
    ids, rep, R = detect_landmarks_any_facing(zup)
    np.testing.assert_array_equal(R, O.FACINGS[2])
    np.testing.assert_array_equal(ids, up)
    assert rep["facing"] == "faces -Y with Z up"
    none, _, R0 = detect_landmarks_any_facing(t.replace(landmarks=None))
    assert R0 is None and np.array_equal(none, up)


def _turned_avatar(t, folder, R):
    """The demo target with its eyes, teeth, lashes and hair as a GLB, every mesh turned by ``R``
    (``R`` None: upright), its landmarks beside it."""
    folder.mkdir()
    extra = head_parts(t)
    turn = (lambda X: O.turn_points(X, R))
    write_glb(folder / "avatar.glb", turn(t.neutral), t.triangles, name="Head",
              meshes=[(n, turn(V), F, {}) for n, V, F in extra])
    (folder / "landmarks.json").write_text(json.dumps({"scheme": "multipie68", "vertices": t.landmarks.tolist()}))
    return folder / "avatar.glb"


def test_an_avatar_facing_minus_z_comes_back_as_it_faces_with_the_upright_ones_shapes(demo, tmp_path):
    """A VRM 0.x-like avatar (facing -Z, head and five more meshes): the run says it turned it,
    its parts are found as on the upright avatar, and its output GLB holds the upright run's
    shapes turned the avatar's way, on the head and on the teeth and eyes, in its own vertex
    order (to float precision), so that the shapes play on the file as the artist made it."""
    _, t, _ = demo
    R = O.FACINGS[1].T                        # what turns an upright head to face -Z
    runs = {}
    for name, turn in (("upright", None), ("back", R)):
        path = _turned_avatar(t, tmp_path / name, turn)
        out = tmp_path / f"out_{name}"
        p = run_cli(f"target.path={path}", f"output_dir={out}", "backend=deformation_transfer", "tracking=none")
        runs[name] = (p.stdout, read_gltf(out / "avatar.glb"), json.loads((out / "metrics.json").read_text()))
    (up_log, up, up_m), (back_log, back, back_m) = runs["upright"], runs["back"]
    assert "target 'avatar' faces -Z with Y up (from its landmarks): turned to face +Z with Y up" in back_log
    assert "turned to face" not in up_log and "turned" not in up_m and back_m["turned"] == {"target": "faces -Z with Y up"}
    assert [(k, v["kind"]) for k, v in back_m["parts"].items()] == [(k, v["kind"]) for k, v in up_m["parts"].items()]
    np.testing.assert_array_equal(back.vertices, O.turn_points(up.vertices, R))
    assert back.target_names == up.target_names and len(up.target_names) == 51
    scale = float(np.abs(np.stack(up.target_deltas)).max())
    for a, b in zip(up.target_deltas, back.target_deltas):
        np.testing.assert_allclose(b, O.turn_points(a, R), atol=1e-5 * scale)
    moved = 0
    for o_up, o_back in zip(up.others, back.others):
        assert o_up.name == o_back.name and o_up.target_names == o_back.target_names
        for a, b in zip(o_up.target_deltas, o_back.target_deltas):
            np.testing.assert_allclose(b, O.turn_points(a, R), atol=1e-5 * scale)
            moved += bool(np.abs(a).max() > 0)
    assert moved > 0


def test_a_folder_head_lying_z_up_without_landmarks_runs_and_scores_as_upright(demo, tmp_path):
    """A folder target exported Z-up (facing -Y) without a landmarks.json, scored against truth
    given in its own frame: the run finds its face turned and scores it as the upright head
    (the same detected landmarks, the same shapes)."""
    _, t, gt = demo
    R = O.FACINGS[2].T
    scores = {}
    for name, turn in (("upright", None), ("zup", R)):
        ch = O.turn_character(t.replace(landmarks=None), turn)
        save_character_folder(ch, tmp_path / name / "target")
        truth = tmp_path / name / "truth"
        truth.mkdir()
        from framework.io import write_obj

        for n, x in gt.items():
            write_obj(truth / f"{n}.obj", O.turn_points(x, turn), t.polygons)
        out = tmp_path / f"out_{name}"
        p = run_cli(f"target.path={tmp_path / name / 'target'}", f"target.groundtruth={truth}", f"output_dir={out}",
                    "backend=deformation_transfer", "tracking=none")
        scores[name] = (p.stdout, json.loads((out / "metrics.json").read_text()), load_character(out / "target.glb"))
    (_, up, up_glb), (log, zup, zup_glb) = scores["upright"], scores["zup"]
    assert "faces -Y with Z up (its face was found so)" in log
    assert zup["summary"]["all"]["rel_mean"] == pytest.approx(up["summary"]["all"]["rel_mean"], abs=1e-6)
    for n in ("eyeBlinkLeft", "mouthSmileRight", "jawOpen"):
        assert zup["per_shape"][n]["rel"] == pytest.approx(up["per_shape"][n]["rel"], abs=1e-6)
        np.testing.assert_allclose(zup_glb.blendshapes[n], O.turn_points(up_glb.blendshapes[n], R), atol=1e-5)
