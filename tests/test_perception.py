"""The renderer's cache, the packaged face models on real renders, automatic landmarks, and the
miners that use them (emotion_landmark, expression)."""
import json

import numpy as np
import pytest

from conftest import needs_shared, posed
from framework import landmarks as lm
from framework.cache import Cache, content_key
from framework.dataset import EMOTIONS
from framework.perception import EMOTION_CLASSES, FaceLandmarker, analyze_frames, jensen_shannon
from framework.render import Camera, render_frames


def test_content_key_tells_arrays_apart():
    a = np.zeros((3, 2), np.float32)
    assert content_key(a, 1) == content_key(a.copy(), 1)
    assert content_key(a, 1) != content_key(a, 2)
    assert content_key(a) != content_key(a.astype(np.float64))     # dtype counts
    assert content_key(a) != content_key(a.reshape(2, 3))          # shape counts
    b = a.copy()
    b[1, 1] = 1e-7
    assert content_key(a) != content_key(b)


def test_cache_round_trip_and_off(tmp_path):
    c = Cache(tmp_path)
    assert c.get("k") is None
    c.put("k", x=np.arange(5), y=np.eye(2))
    got = c.get("k")
    np.testing.assert_array_equal(got["x"], np.arange(5))
    np.testing.assert_array_equal(got["y"], np.eye(2))
    (tmp_path / "bad.npz").write_bytes(b"not a zip")       # a damaged entry is a miss
    assert c.get("bad") is None
    off = Cache("off")
    off.put("k", x=np.arange(3))
    assert off.get("k") is None


def test_render_frames_renders_once_then_reads_the_cache(demo, tmp_path, monkeypatch):
    s, _, _ = demo
    cam = Camera.fit_face(s.neutral, s.landmarks, 64)
    frames = np.stack([s.neutral, s.blendshapes["jawOpen"], s.blendshapes["mouthSmileLeft"]])
    cache = Cache(tmp_path)
    first = render_frames(frames, s.triangles, cam, cache=cache)
    assert first.shape == (3, 64, 64) and first.dtype == np.uint8
    assert (first[0] != first[1]).mean() > 0.01             # jawOpen changes the picture
    import framework.render as render

    def fail(*a, **k):
        raise AssertionError("rendered again although the frames are cached")

    monkeypatch.setattr(render, "render_grey", fail)
    np.testing.assert_array_equal(render_frames(frames, s.triangles, cam, cache=cache), first)
    with pytest.raises(AssertionError, match="rendered again"):       # other frames: a miss
        render_frames(frames[:2] * 1.01, s.triangles, cam, cache=cache)


def test_grid_image_notes_write_only_into_their_cell():
    from framework.render import grid_image

    cells = [[np.full((40, 40, 3), 200, np.uint8)] * 3 for _ in range(2)]
    plain = np.asarray(grid_image(cells, ["a", "b"], ["x", "y", "z"], title="t"))
    noted = np.asarray(grid_image(cells, ["a", "b"], ["x", "y", "z"], title="t",
                                  notes=[[None, None, None], [None, "0.42", None]]))
    assert plain.shape == noted.shape
    rows, cols = np.nonzero((plain != noted).any(2))
    left, top = 110, 58                             # labels column; title and column labels
    assert rows.size > 0 and rows.min() >= top + 40 and rows.max() < top + 80
    assert cols.min() >= left + 40 and cols.max() < left + 80
    assert (noted[rows, cols, 0] > noted[rows, cols, 2]).all()      # red text


def test_jensen_shannon_known_values():
    P = np.array([[1, 0, 0], [0.5, 0.5, 0], [1 / 3, 1 / 3, 1 / 3]])
    J = jensen_shannon(P, P)
    np.testing.assert_allclose(np.diag(J), 0, atol=1e-6)
    np.testing.assert_allclose(J, J.T, atol=1e-6)
    assert jensen_shannon(np.array([[1, 0]]), np.array([[0, 1]]))[0, 0] == pytest.approx(1.0, abs=1e-6)  # bits
    # JSD([1,0],[.5,.5]) = 1 - 0.75*log2(4/3)... computed directly
    m = np.array([0.75, 0.25])
    kl = lambda p, q: sum(a * np.log2(a / b) for a, b in zip(p, q) if a > 0)  # noqa: E731
    want = 0.5 * kl([1, 0], m) + 0.5 * kl([0.5, 0.5], m)
    assert jensen_shannon(np.array([[1, 0]]), np.array([[0.5, 0.5]]))[0, 0] == pytest.approx(want, abs=1e-5)


@pytest.fixture(scope="module")
def smiles(demo):
    """Neutral and smile renders of both demo characters through both models."""
    s, t, gt = demo
    out = {}
    for ch, shapes in ((s, s.blendshapes), (t, gt)):
        frames = np.stack([ch.neutral, posed(ch, shapes, EMOTIONS["happy"]), posed(ch, shapes, {"jawOpen": 1.0})])
        out[ch.name] = analyze_frames(ch, frames, ("emotion", "blendshapes"), cache=Cache("off"))
    return out


def test_emotion_classifier_reads_a_smile_as_happier_than_the_neutral(smiles):
    happy = EMOTION_CLASSES.index("happy")
    for name, a in smiles.items():
        assert a.emotion.shape == (3, 7)
        np.testing.assert_allclose(a.emotion.sum(1), 1, atol=1e-4)
        assert a.emotion_face_found.all(), name
        assert a.emotion[1, happy] > a.emotion[0, happy] + 0.08, (name, a.emotion[:2, happy])


def test_face_landmarker_scores_respond_to_the_expression(smiles):
    names = FaceLandmarker.blendshape_names
    assert len(names) == 51 and "jawOpen" in names and "tongueOut" not in names and "_neutral" not in names
    smile = [names.index("mouthSmileLeft"), names.index("mouthSmileRight")]
    jaw = names.index("jawOpen")
    for name, a in smiles.items():
        assert a.landmarker_face_found.all(), name
        assert a.blendshapes[1, smile].mean() > a.blendshapes[0, smile].mean() + 0.3, name
        assert a.blendshapes[2, jaw] > a.blendshapes[0, jaw] + 0.3, name


def test_analyze_frames_second_call_comes_from_the_cache(demo, tmp_path):
    s, _, _ = demo
    frames = np.stack([s.neutral, s.blendshapes["jawOpen"]])
    a = analyze_frames(s, frames, ("emotion", "blendshapes"), size=128, cache=Cache(tmp_path))
    b = analyze_frames(s, frames, ("emotion", "blendshapes"), size=128, cache=Cache(tmp_path))
    assert a.cached == {"emotion": False, "blendshapes": False}
    assert b.cached == {"emotion": True, "blendshapes": True}
    np.testing.assert_array_equal(a.emotion, b.emotion)
    np.testing.assert_array_equal(a.blendshapes, b.blendshapes)


def _detect_as_if_unknown(ch):
    import copy

    c = copy.copy(ch)
    truth, c.landmarks = ch.landmarks, None
    ids, rep = lm.detect_landmarks(c)
    return lm.landmark_errors(ids, truth, ch.neutral), ids, rep


def test_automatic_landmarks_land_near_the_known_ones_on_the_demo_pair(demo):
    s, t, _ = demo
    for ch in (s, t):
        e, ids, rep = _detect_as_if_unknown(ch)
        assert ids.shape == (68,) and ids.min() >= 0 and ids.max() < ch.n_vertices
        # in outer-eye-corner distances (measured: inner 0.05-0.06, jaw 0.12-0.16)
        assert np.nanmean(e[lm.INNER_49]) < 0.12, (ch.name, np.nanmean(e[lm.INNER_49]))
        assert np.nanmean(e[lm.JAW]) < 0.3, ch.name
        assert np.nanmax(e[lm.INNER_49]) < 0.4, ch.name


@needs_shared
def test_automatic_landmarks_on_ict_ground_truth(ict_face_head):
    e, _, rep = _detect_as_if_unknown(ict_face_head)
    assert np.nanmean(e[lm.INNER_49]) < 0.08, np.nanmean(e[lm.INNER_49])   # measured 0.038
    # the head has no eyeballs: eyelid rays fall into the holes and must not land inside the skull
    assert np.nanmax(e[lm.EYE_LEFT + lm.EYE_RIGHT]) < 0.2


@needs_shared
def test_eye_points_on_a_head_with_closed_sockets_sit_on_its_lids_not_inside():
    """MakeHuman hm08 has no eye holes: its lids roll into sockets the mesh closes, and rays for
    the eye points passed the lid margins into them (0.3 eye-corner distances behind its stored
    points); the front-most visible vertex under each point is on the lid."""
    from conftest import MPFB

    from framework.io import load_character

    e, ids, rep = _detect_as_if_unknown(load_character(MPFB))
    assert rep["openings"] == []                                       # no holes to put them on
    assert np.nanmean(e[lm.EYE_RIGHT + lm.EYE_LEFT]) < 0.1, np.nanmean(e[lm.EYE_RIGHT + lm.EYE_LEFT])  # measured 0.044 (0.227)
    assert np.nanmean(e[lm.INNER_49]) < 0.07                           # measured 0.046 (0.091)


def _face_with_openings(n: int = 61, holes=True, found_lower: float = 0.0):
    """A flat face (a grid over [-1, 1]^2, facing +Z) with an elliptic hole for each eye and a
    slit for the mouth, and the 68 ids a detector might give: every point near its feature but
    the lids and inner lips off their rims (a lower lid drawn up to the upper one, a corner inside
    the eye), as MediaPipe's points land on a render of a hollow eye; ``found_lower``: the points
    found that much lower than the features."""
    g = np.linspace(-1, 1, n)
    X, Y = np.meshgrid(g, g)
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(n * n)], 1)
    q = np.arange(n * n).reshape(n, n)
    a, b, c, d = q[:-1, :-1].ravel(), q[:-1, 1:].ravel(), q[1:, 1:].ravel(), q[1:, :-1].ravel()
    T = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    features = {"right eye": (-0.45, 0.3, 0.2, 0.08), "left eye": (0.45, 0.3, 0.2, 0.08), "mouth": (0.0, -0.45, 0.3, 0.04)}
    if holes:
        cen = V[T].mean(1)
        inside = np.zeros(len(T), bool)
        for cx, cy, rx, ry in features.values():
            inside |= ((cen[:, 0] - cx) / rx) ** 2 + ((cen[:, 1] - cy) / ry) ** 2 < 1
        T = T[~inside]
    near = lambda x, y: int(np.argmin(np.linalg.norm(V[:, :2] - [x, y], axis=1)))   # noqa: E731
    ids = np.array([near(0.9 * np.cos(t), -0.2 + 0.6 * np.sin(t)) for t in np.linspace(np.pi, 2 * np.pi, 68)])
    for name, (lo, hi), upper, lower in lm.OPENINGS:
        cx, cy, rx, ry = features[name]
        cy -= found_lower
        ids[lo], ids[hi] = near(cx - 0.7 * rx, cy), near(cx + 0.8 * rx, cy)
        for i, t in upper:
            ids[i] = near(cx - rx + 2 * rx * t, cy + 2.0 * ry)
        for i, t in lower:
            ids[i] = near(cx - rx + 2 * rx * t, cy + 0.6 * ry)         # drawn up, near the upper rim
    return V, T, ids, features


def test_boundary_loops_find_each_hole_once_in_order():
    from framework.geometry.operators import boundary_loops

    V, T, _, features = _face_with_openings()
    loops = boundary_loops(T)
    assert len(loops) == 4                                      # the border and three holes
    edges = {tuple(e) for t in T for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    for lp in loops:
        assert len(set(lp.tolist())) == len(lp)
        for u, v in zip(lp, np.roll(lp, -1)):                   # consecutive ids share a triangle edge
            assert (u, v) in edges and (v, u) not in edges        # ... which only one triangle has
    assert boundary_loops(_face_with_openings(n=11, holes=False)[1]) and \
        len(boundary_loops(_face_with_openings(n=11, holes=False)[1])) == 1


def test_detected_lids_and_lips_move_onto_the_rims_of_the_meshs_openings():
    from framework.geometry.operators import boundary_loops

    V, T, ids, features = _face_with_openings()
    out, moved = lm.snap_to_openings(V, T, ids)
    assert moved == ["right eye", "left eye", "mouth"]
    rims = {v for lp in boundary_loops(T) for v in lp.tolist()}
    for name, (lo, hi), upper, lower in lm.OPENINGS:
        cx, cy, rx, ry = features[name]
        ring = [lo, hi] + [i for i, _ in upper + lower]
        assert all(int(out[i]) in rims for i in ring)
        x0, x1 = V[out[lo], 0], V[out[hi], 0]
        assert x0 == pytest.approx(cx - rx, abs=0.04) and x1 == pytest.approx(cx + rx, abs=0.04)   # the corners
        for points, sign in ((upper, 1), (lower, -1)):
            for i, t in points:
                assert sign * (V[out[i], 1] - cy) > 0                              # on its own half of the rim
                assert V[out[i], 0] == pytest.approx(x0 + t * (x1 - x0), abs=0.04)   # at its place
    others = [i for i in range(68) if i not in {j for _, c, u, l in lm.OPENINGS for j in c + tuple(k for k, _ in u + l)}]
    np.testing.assert_array_equal(out[others], ids[others])       # jaw, brows, nose, outer lips stay


def test_features_without_an_opening_keep_their_detected_points():
    V, T, ids, _ = _face_with_openings(holes=False)               # only the border: far too wide for any feature
    out, moved = lm.snap_to_openings(V, T, ids)
    assert moved == [] and np.array_equal(out, ids)
    V, T, ids, _ = _face_with_openings(found_lower=0.35)         # holes, but none where a feature was found
    out, moved = lm.snap_to_openings(V, T, ids)
    assert moved == [] and np.array_equal(out, ids)


def test_a_rim_is_used_only_where_both_detected_meshes_have_that_opening(capsys):
    """Both sides detected: an eye whose rim only one mesh has keeps the detector's points on
    that mesh (a rim there and a rendered lid on the other would not mean the same place)."""
    from framework.character import Character
    from framework.pipeline import agree_on_openings

    V, T, ids, _ = _face_with_openings()
    snapped, moved = lm.snap_to_openings(V, T, ids)
    closed = _face_with_openings(holes=False)
    hollow = Character(name="hollow", neutral=V.astype(np.float32), polygons=T)
    hollow.landmarks = snapped.copy()
    shut = Character(name="shut", neutral=closed[0].astype(np.float32), polygons=closed[1])
    shut.landmarks = closed[2].copy()
    found = {"source": (hollow, {"openings": list(moved), "unsnapped": ids}),
             "target": (shut, {"openings": [], "unsnapped": closed[2]})}
    agree_on_openings(found)
    np.testing.assert_array_equal(hollow.landmarks, ids)          # every feature back where it was found
    assert found["source"][1]["openings"] == []
    assert "the detector's points kept for the right eye, left eye, mouth" in capsys.readouterr().out
    # the mouth on both: only the eyes go back
    hollow.landmarks = snapped.copy()
    found = {"source": (hollow, {"openings": list(moved), "unsnapped": ids}),
             "target": (shut, {"openings": ["mouth"], "unsnapped": closed[2]})}
    agree_on_openings(found)
    mouth = [60, 61, 62, 63, 64, 65, 66, 67]
    np.testing.assert_array_equal(hollow.landmarks[mouth], snapped[mouth])
    np.testing.assert_array_equal(hollow.landmarks[36:48], ids[36:48])
    # one side detected (the other's landmarks.json kept): its rims stay
    hollow.landmarks = snapped.copy()
    agree_on_openings({"target": (hollow, {"openings": list(moved), "unsnapped": ids})})
    np.testing.assert_array_equal(hollow.landmarks, snapped)


def _ball():
    """A unit sphere: a closed mesh with no face on it."""
    import trimesh

    from framework.character import Character

    sph = trimesh.creation.icosphere(subdivisions=3)
    return Character(name="ball", neutral=np.asarray(sph.vertices, np.float32), polygons=np.asarray(sph.faces, np.int32))


def test_landmark_detection_fails_clearly_on_something_that_is_not_a_face():
    ch = _ball()
    with pytest.raises(lm.LandmarkDetectionError, match="landmarks.json") as e:
        lm.detect_landmarks(ch)
    assert "multipie68" in str(e.value)            # it says how to supply them


def test_auto_landmarks_keep_a_stored_set_when_its_detection_fails(demo, capsys):
    """landmarks=auto detects both sides once one lacks landmarks; a side whose own detection
    fails keeps its landmarks.json instead of stopping the run, a missing side's failure stops it."""
    import copy

    from framework.pipeline import fill_landmarks

    _, t, _ = demo
    ball = _ball()
    stored = np.arange(68, dtype=np.int32)
    ball.landmarks = stored.copy()
    target = copy.copy(t)
    target.landmarks = None
    found = fill_landmarks({"landmarks": "auto"}, {"source": ball, "target": target})
    assert list(found) == ["target"] and target.landmarks.shape == (68,)
    np.testing.assert_array_equal(ball.landmarks, stored)
    assert "keeping its landmarks.json" in capsys.readouterr().out
    ball.landmarks = None
    with pytest.raises(lm.LandmarkDetectionError, match="landmarks.json"):
        fill_landmarks({"landmarks": "auto"}, {"source": ball, "target": target})
    with pytest.raises(ValueError, match="landmarks: must be one of 'auto', 'fill', 'off'"):
        fill_landmarks({"landmarks": "maybe"}, {"source": ball, "target": target})


def test_mediapipe_map_covers_the_68_points():
    assert len(lm.MEDIAPIPE_TO_68) == 68
    assert all(0 <= i < 478 for ids in lm.MEDIAPIPE_TO_68 for i in ids)
    P = np.random.default_rng(0).normal(size=(478, 3))
    out = lm.mediapipe_to_68(P)
    np.testing.assert_allclose(out[3], P[[132, 58]].mean(0))
    np.testing.assert_allclose(out[36], P[33])


@pytest.mark.parametrize("name", ["emotion_landmark", "expression"])
def test_perceptual_miners_pass_the_miner_contract(demo, name):
    from framework.registry import create, load_plugins
    from framework.testing import check_miner

    load_plugins()
    s, _, _ = demo
    from framework.dataset import sample_rig

    frames = sample_rig(s, 40, seed=1, shapes="blendshapes").frames
    check_miner(lambda: create("miner", name, n_pairs=0), s, frames)


def test_emotion_landmark_miner_reports_what_it_did(demo):
    from framework.dataset import sample_rig
    from framework.interfaces import FrameSet
    from framework.registry import create, load_plugins

    load_plugins()
    s, t, _ = demo
    fs = FrameSet(s, sample_rig(s, 30, seed=2, shapes="blendshapes").frames)
    ft = FrameSet(t, sample_rig(t, 40, seed=3).frames)
    m = create("miner", "emotion_landmark", top_k=5, n_pairs=20)
    pairs = m.mine(fs, ft)
    r = pairs.report
    assert len(pairs) == 20 and r["pairs"] == 20 and r["top_k"] == 5
    for k in ("emotion_no_face_source", "emotion_no_face_target", "histogram_counts", "perceptual_histogram",
              "source_frames_comparable"):
        assert k in r, k
    assert sum(r["histogram_counts"]) == r["source_frames_comparable"]
    # the chosen target frame is among the 5 closest by emotion, so the landmark distance can
    # only be worse than the best over all target frames
    assert r["distance_median_all"] >= r["landmark_distance_median_unconstrained"] - 1e-6
    json.dumps(r)
    again = create("miner", "emotion_landmark", top_k=5, n_pairs=20).mine(fs, ft)
    assert again.report["renders_cached"] is True
    np.testing.assert_array_equal(again.target, pairs.target)


def test_emotion_reference_neutral_removes_the_characters_own_bias():
    from framework.perception import FrameAnalysis
    from framework.registry import create, load_plugins

    load_plugins()
    bias = np.array([0.05, 0.05, 0.05, 0.05, 0.7, 0.05, 0.05])      # reads "sad" on its neutral
    happier = bias * np.array([1, 1, 1, 4, 1, 1, 1])
    x = FrameAnalysis(emotion=np.stack([bias, bias, happier / happier.sum()]))
    m = create("miner", "emotion_landmark", reference="neutral")
    p = m._emotions(x)
    np.testing.assert_allclose(p[0], np.full(7, 1 / 7), atol=1e-6)   # the neutral itself: no emotion left
    assert p[1].argmax() == EMOTION_CLASSES.index("happy") and p[1, 3] == pytest.approx(4 / 10, abs=1e-6)
    np.testing.assert_allclose(create("miner", "emotion_landmark")._emotions(x), x.emotion[1:])  # the seed's
    with pytest.raises(ValueError, match="reference"):
        create("miner", "emotion_landmark", reference="mean")


@pytest.mark.slow
def test_cli_detects_missing_landmarks_and_writes_them_for_checking(demo, tmp_path):
    from test_pipeline import run_cli

    from framework.io import read_landmarks, save_character_folder, write_obj

    s, t, gt = demo
    save_character_folder(s, tmp_path / "source")
    save_character_folder(t, tmp_path / "target")
    (tmp_path / "target" / "landmarks.json").unlink()
    (tmp_path / "truth").mkdir()
    for n, x in gt.items():
        write_obj(tmp_path / "truth" / f"{n}.obj", x, t.polygons)
    args = [f"source.path={tmp_path / 'source'}", f"target.path={tmp_path / 'target'}",
            f"target.groundtruth={tmp_path / 'truth'}", "backend=deformation_transfer", "tracking=none"]
    p = run_cli(*args, f"output_dir={tmp_path / 'out'}")
    assert "target 'target' has no landmarks.json" in p.stdout
    assert "source 'source' has a landmarks.json, set aside" in p.stdout     # both sides: one detector
    # the demo heads have holes for the eyes and the mouth: their lids and inner lips sit on the rims
    assert p.stdout.count("placed on the rims of the mesh's own openings: right eye, left eye, mouth") == 2
    lm_dir = tmp_path / "out" / "landmarks"
    found = read_landmarks(lm_dir / "target_landmarks.json")
    assert (lm_dir / "target_landmarks.png").stat().st_size > 10_000
    assert (lm_dir / "source_landmarks.json").exists()
    e = lm.landmark_errors(found, t.landmarks, t.neutral)
    assert np.nanmean(e[lm.INNER_49]) < 0.12
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["landmarks_detected"] == ["source", "target"]
    assert m["landmarks_on_openings"] == {side: ["right eye", "left eye", "mouth"] for side in ("source", "target")}
    page = (tmp_path / "out" / "report.html").read_text()
    assert 'src="landmarks/target_landmarks.png"' in page and 'src="landmarks/source_landmarks.png"' in page
    # measured 0.295 (0.377 with the lids and inner lips where MediaPipe put them; 0.272 with the shipped landmarks)
    assert m["summary"]["all"]["rel_mean"] < 0.34
    # landmarks=fill keeps the source's own file and detects only the target's
    p = run_cli(*args, f"output_dir={tmp_path / 'out1'}", "landmarks=fill")
    assert "set aside" not in p.stdout
    assert json.loads((tmp_path / "out1" / "metrics.json").read_text())["landmarks_detected"] == ["target"]
    # turned off, the missing landmarks are an error that names the file to supply
    p = run_cli(*args, f"output_dir={tmp_path / 'out2'}", "landmarks=off", check=False)
    assert p.returncode != 0 and "landmarks.json" in p.stderr + p.stdout
    assert not (tmp_path / "out2").exists()


@pytest.mark.slow
def test_emotion_landmark_run_logs_the_miner_report_to_mlflow(tmp_path):
    from test_pipeline import run_cli

    db = tmp_path / "t.db"
    run_cli("backend=latent", "extractor=pca", "converter=rbf", "miner=emotion_landmark", "experiment=smoke",
            f"output_dir={tmp_path / 'o'}", f"tracking.uri=sqlite:///{db}",
            f"tracking.artifact_location={tmp_path / 'art'}", "tracking.experiment=miners")
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=f"sqlite:///{db}")
    run = client.search_runs([client.get_experiment_by_name("miners").experiment_id])[0]
    m = run.data.metrics
    assert m["miner/source_frames"] == 80 and 0 < m["miner/pairs"] <= 60    # the smoke budget
    assert m["miner/emotion_no_face_source"] >= 0 and m["miner/emotion_no_face_target"] >= 0
    hist = client.get_metric_history(run.info.run_id, "miner/histogram_counts")
    assert [h.step for h in sorted(hist, key=lambda h: h.step)] == list(range(10))
    assert sum(h.value for h in hist) == m["miner/source_frames_comparable"]
    report = json.loads((tmp_path / "o" / "metrics.json").read_text())["report"]
    assert len(report["miner/emotion_top_class_counts_source"]) == 7
    page = (tmp_path / "o" / "report.html").read_text()      # the histogram as bars, one per bin
    assert "Landmark distance of the mined pairs" in page and page.count("background:#4a7") == 10
    assert "landmarks/" not in page                           # nothing was detected


def _on_a_body(ch, rig: bool):
    from framework.benchmark import on_a_body

    return on_a_body(ch.replace(landmarks=None, blendshapes={}, animation=None, rig=ch.rig if rig else {}))[0]


def test_a_face_that_is_part_of_a_whole_body_mesh_is_found_where_its_rig_moves_or_at_the_top(demo):
    """A head inside one mesh with a torso and arms (a VRChat "Body"): the whole figure, its upper part
    and its front half show no face big enough to find, so the detector failed on it; it is looked for
    where the rig's shapes move, and without a rig at the top of the figure, and lands where it does
    on the head alone (in outer-eye-corner distances; measured 0 and 0.002 mean)."""
    _, t, _ = demo
    alone, _ = lm.detect_landmarks(t.replace(landmarks=None))
    for rig, where in ((True, "part its shapes move"), (False, "top ")):
        ch = _on_a_body(t, rig)
        ids, rep, turn = lm.detect_landmarks_any_facing(ch)
        assert turn is None and rep["render"].startswith(where), rep["render"]
        assert ids.max() < t.n_vertices                                      # all on the head
        e = lm.landmark_errors(ids, alone, t.neutral)
        assert np.nanmean(e[lm.INNER_49]) < 0.1, (where, np.nanmean(e[lm.INNER_49]))
    moving = lm.moving_vertices(_on_a_body(t, True))
    assert moving[:t.n_vertices].any() and not moving[t.n_vertices:].any()
    assert lm.moving_vertices(_on_a_body(t, False)) is None


def test_the_cache_keeps_renders_up_to_their_cap_the_least_recently_used_going_first(demo, tmp_path, monkeypatch):
    """Renders were the one kind of entry the cache kept without a cap: it now trims them as it
    trims fits, and a render read again counts as just used."""
    import os

    import framework.render as render

    s, _, _ = demo
    cam = Camera.fit_face(s.neutral, s.landmarks, 32)
    cache = Cache(tmp_path)
    sets = [np.stack([s.neutral, s.blendshapes[n]]) for n in ("jawOpen", "mouthSmileLeft", "eyeBlinkLeft")]
    render_frames(sets[0], s.triangles, cam, cache=cache)
    size = max(p.stat().st_size for p in tmp_path.glob("render-*.npz"))
    monkeypatch.setattr(render, "RENDER_CACHE_MAX_BYTES", int(2.5 * size))
    render_frames(sets[1], s.triangles, cam, cache=cache)
    for i, p in enumerate(sorted(tmp_path.glob("render-*.npz"), key=lambda p: p.stat().st_mtime)):
        os.utime(p, (1e9 + i, 1e9 + i))                      # distinct times: the first set is the oldest
    render_frames(sets[0], s.triangles, cam, cache=cache)    # read again: now the newest
    render_frames(sets[2], s.triangles, cam, cache=cache)    # a third: room for two
    keys = {render.render_key(f, s.triangles, cam) for f in sets}
    kept = {p.stem[len("render-"):] for p in tmp_path.glob("render-*.npz")}
    assert kept == {render.render_key(sets[0], s.triangles, cam), render.render_key(sets[2], s.triangles, cam)}
    assert kept < keys
