import numpy as np
import pytest

from conftest import ICT_NPZ, REPO, needs_shared
from framework.geometry.registration import (barycentric, closest_points, similarity_transform,
                                             tps_warp)


def test_similarity_recovers_a_known_transform():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(30, 3))
    from framework.geometry.dr import _exp_rotation

    R = _exp_rotation(np.array([[0.2, -0.4, 0.1]]))[0]
    Q = 2.5 * P @ R.T + np.array([1, -2, 3])
    s, R2, t = similarity_transform(P, Q)
    assert abs(s - 2.5) < 1e-9
    np.testing.assert_allclose(R2, R, atol=1e-9)
    np.testing.assert_allclose(t, [1, -2, 3], atol=1e-9)


def test_tps_interpolates_controls_and_keeps_affine_maps():
    rng = np.random.default_rng(1)
    C = rng.normal(size=(12, 3))
    D = C + 0.1 * rng.normal(size=C.shape)
    np.testing.assert_allclose(tps_warp(C, D, C), D, atol=1e-8)
    A = np.array([[1.1, 0.1, 0], [0, 0.9, 0.2], [0, 0, 1.3]])
    pts = rng.normal(size=(40, 3))
    np.testing.assert_allclose(tps_warp(C, C @ A.T + 1, pts), pts @ A.T + 1, atol=1e-8)


def test_closest_points_and_barycentric_against_brute_force():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5]], float)
    F = np.array([[0, 1, 2], [1, 3, 2]])
    P = np.array([[0.2, 0.2, 1.0], [0.9, 0.9, 0.2]])
    dist, face, C, bary = closest_points(P, V, F)
    assert face[0] == 0
    np.testing.assert_allclose(C[0], [0.2, 0.2, 0], atol=1e-9)
    np.testing.assert_allclose(dist[0], 1.0, atol=1e-9)
    np.testing.assert_allclose((V[F[face]] * bary[:, :, None]).sum(1), C, atol=1e-9)
    b = barycentric(np.array([[0.25, 0.25, 0]]), V[[0]], V[[1]], V[[2]])
    np.testing.assert_allclose(b, [[0.5, 0.25, 0.25]])


@needs_shared
def test_the_registration_oracle_knows_a_synthetic_cases_true_correspondence(tmp_path, capsys):
    """examples/registration_oracle.py: a synthetic case's source vertices at their true places
    lie on the target's surface, the landmark registration is off by a fraction of a percent of
    the head, the registration slid by the target's performance is closer to those places, and
    the wrap from the true correspondence is closer to the truth than from the registration."""
    import importlib.util
    import json

    from framework.benchmark import SOURCE_EDGE, CaseSpec, benchmark_source, make_ict_case
    from framework.io import load_character
    from framework.synth import load_ict, remesh

    spec = importlib.util.spec_from_file_location("registration_oracle", REPO / "examples" / "registration_oracle.py")
    oracle = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(oracle)
    source = benchmark_source(ICT_NPZ)
    (case,) = make_ict_case(ICT_NPZ, CaseSpec("oracle_anime", identity=23, preset="anime", edge=1.2),
                            tmp_path, source, n_frames=50, rigs=())
    generic = load_ict(ICT_NPZ)
    _, resampling = remesh(generic, SOURCE_EDGE)
    P = oracle.true_places(json.loads((case / "case.json").read_text()), ICT_NPZ, generic, resampling)
    target = load_character(case / "target")
    dist, _, _, _ = closest_points(P, target.neutral.astype(np.float64), target.triangles)
    assert P.shape == source.neutral.shape and np.median(dist) < 2e-3 * target.diagonal
    assert oracle.main(["--cases", str(tmp_path), "--backends", "wrap", "--ict", str(ICT_NPZ)]) == 0
    row = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| oracle_anime")][0]
    cells = [c.strip() for c in row.strip("|").split("|")]
    err, slid = (float(c.strip().rstrip("%")) for c in cells[1].split(","))
    registered, true = (float(c.split("/")[0]) for c in cells[2:4])
    assert 0.1 < err < 3.0 and true < 0.9 * registered
    assert slid < 0.9 * err   # its 50-frame performance slides the source closer to its true places


def test_unmapped_motion_splits_the_truths_motion_and_the_error_by_where_the_source_reaches(demo):
    """examples/unmapped_motion.py on the demo pair: the three groups cover the target once; a run
    equal to the truth errs nowhere; a run that leaves the face neutral has relative error 1, and
    would have none were its vertices without a counterpart right only if they carry all the motion;
    a run right on the mapped vertices alone is right once those are."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("unmapped_motion", REPO / "examples" / "unmapped_motion.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    s, t, gt = demo
    g = mod.groups(s, t)
    assert sum(m.astype(int) for m in g.values()).tolist() == [1] * t.n_vertices
    assert g["mapped"].mean() > 0.8 and (~g["mapped"]).any()
    r = mod.measure(s, t, gt, gt)
    assert r["rel_mean"] == 0.0 and sum(r["truth_motion"].values()) == pytest.approx(1.0)
    r = mod.measure(s, t, gt, {n: t.neutral for n in gt})
    assert r["rel_mean"] == pytest.approx(1.0) and r["run_error"] == pytest.approx(r["truth_motion"])
    assert 0 < r["unmapped_right"] < 1 and r["unmapped_right"] <= r["left_right"] <= 1
    half = {n: np.where(g["mapped"][:, None], v, t.neutral) for n, v in gt.items()}
    r = mod.measure(s, t, gt, half)
    assert r["unmapped_right"] == 0.0 and 0 < r["rel_mean"] < 1 and r["run_error"]["mapped"] == 0.0


def _sheet_with_bumps(n: int = 31, seed: int = 0):
    """A flat sheet (n x n vertices on the unit square) and six shapes that each move a
    Gaussian patch of it, up and sideways, so that where a point is shows in how it moves."""
    from framework.character import Character

    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([u.ravel(), v.ravel(), np.zeros(n * n)], 1).astype(np.float32)
    ids = np.arange(n * n).reshape(n, n)
    a, b, c, d = ids[:-1, :-1].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel(), ids[:-1, 1:].ravel()
    quads = np.stack([a, b, c, d], 1).astype(np.int32)
    rng = np.random.default_rng(seed)
    shapes = {}
    for k in range(6):
        cx, cy = rng.uniform(0.25, 0.75, 2)
        g = np.exp(-((V[:, 0] - cx) ** 2 + (V[:, 1] - cy) ** 2) / (2 * 0.1 ** 2))
        direction = np.array([0.3 * rng.normal(), 0.3 * rng.normal(), 1.0])
        shapes[f"shape{k}"] = (V + 0.05 * g[:, None] * direction).astype(np.float32)
    return Character("sheet", V, quads, blendshapes=shapes)


def _slid_registration(source, target, slide):
    """A registration of ``source`` onto ``target`` (the same sheet) that slid every source point
    by ``slide`` along the surface: what a landmark placement half an edge off does."""
    from framework.geometry.registration import Registration, surface_map, vertex_normals

    X = source.neutral.astype(np.float64) + np.asarray(slide, np.float64)
    m = surface_map(target.neutral, vertex_normals(target.neutral, target.triangles), X,
                    source.triangles, 0.04 * target.diagonal, 0.0)
    return Registration(X.astype(np.float32), 1.0, np.eye(3), np.zeros(3), m, 0.0, {},
                        source_faces=np.arange(len(source.triangles)),
                        target_skin=np.ones(target.n_vertices, bool))


def test_the_motion_refinement_slides_a_registration_back_to_where_the_targets_rig_moves_as_the_source():
    """The target is the source's sheet; its rig controllers are non-negative mixes of the
    source's shapes, so the true correspondence is the identity. A registration slid by 0.6 of
    an edge comes back by more than half, and the share of the rig the wrapped shapes leave
    unexplained falls by more than half."""
    from plugins.backends.correspondence import motion_refined

    source = _sheet_with_bumps()
    N = source.neutral
    D = np.stack([s - N for s in source.blendshapes.values()])
    mixes = np.array([[1, 0.5, 0, 0, 0, 0], [0, 0, 1, 0, 0.7, 0], [0, 0, 0, 1, 0, 0],
                      [0.3, 0, 0, 0, 0, 1], [0, 1, 0, 0.4, 0, 0]], np.float64)
    target = source.replace(name="sheet_rigged", blendshapes={},
                            rig={f"ctrl{j}": (N + 1.3 * np.tensordot(w, D, 1)).astype(np.float32)
                                 for j, w in enumerate(mixes)})
    edge = 1.0 / 30
    reg = _slid_registration(source, target, [0.5 * edge, -0.35 * edge, 0.0])
    atoms = np.stack([s - N for s in target.rig.values()]).astype(np.float64)
    out = motion_refined(reg, source, target, atoms)
    inner = np.all((N[:, :2] > 0.2) & (N[:, :2] < 0.8), axis=1)        # where the shapes move
    before = np.linalg.norm(reg.registered - N, axis=1)[inner].mean()
    after = np.linalg.norm(out.registered - N, axis=1)[inner].mean()
    assert after < 0.5 * before, (before, after)
    assert out.report["motion/rounds"] >= 1
    assert 1 - out.report["motion/explained"] < 0.5 * (1 - out.report["motion/explained_start"])
    assert out.report["motion/slide"] > 0
    np.testing.assert_allclose(out.registered[:, 2], 0.0, atol=1e-6)   # still on the target's surface
    again = _slid_registration(source, target, [0.5 * edge, -0.35 * edge, 0.0])
    np.testing.assert_array_equal(reg.registered, again.registered)   # the input is left as it was


def test_the_motion_refinement_leaves_a_registration_alone_where_the_rig_is_another_artists():
    """Controllers that no mix of the source's shapes makes (they move the sheet's corners, which
    no source shape moves) are no evidence of where the source lies: nothing slides."""
    from plugins.backends.correspondence import motion_refined

    source = _sheet_with_bumps()
    N = source.neutral
    corner = np.exp(-((N[:, 0] - 0.05) ** 2 + (N[:, 1] - 0.95) ** 2) / (2 * 0.08 ** 2))
    rig = {"wink": (N + 0.05 * corner[:, None] * np.array([0.0, 0.0, 1.0])).astype(np.float32),
           "shift": (N + 0.05 * corner[:, None] * np.array([1.0, 0.0, 0.0])).astype(np.float32)}
    target = source.replace(name="sheet_other", blendshapes={}, rig=rig)
    reg = _slid_registration(source, target, [0.015, 0.0, 0.0])
    atoms = np.stack([s - N for s in rig.values()]).astype(np.float64)
    out = motion_refined(reg, source, target, atoms)
    assert out.report["motion/explained_start"] < out.report["motion/min_explained"]
    assert out.report["motion/rounds"] == 0 and out.report["motion/slide"] == 0.0
    np.testing.assert_array_equal(out.registered, reg.registered)
    assert out.target_on_source is reg.target_on_source


def _same_registration(a, b):
    for f in ("registered", "rotation", "translation", "source_faces", "target_skin"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    for f in ("face", "bary", "distance", "valid"):
        np.testing.assert_array_equal(getattr(a.target_on_source, f), getattr(b.target_on_source, f))
    assert (a.scale, a.residual, a.report) == (b.scale, b.residual, b.report)


def test_a_pairs_registration_is_kept_in_the_cache_folder_bit_for_bit(demo, tmp_path):
    """A rerun registers the pair from the run's cache folder (``cache_dir``): the landmarks'
    registration and its slide by the target's rig come back the same, bit for bit; another rig
    or another source shape is another slide, and ``cache_dir=off`` keeps nothing."""
    from framework.cache import for_run
    from plugins.backends import correspondence as c

    s, t, truth = demo
    rigged = t.replace(rig={"A": truth["jawOpen"], "B": truth["mouthSmileLeft"], "C": truth["eyeBlinkLeft"]})
    folder = tmp_path / "cache"

    def fresh(src=s, tgt=rigged, motion=False, where=str(folder)):
        c._CACHE.clear()                  # the process's own copy: only the folder is left
        with for_run(where):
            return c.register_pair(src, tgt, motion=motion)

    first, again = fresh(), fresh()
    assert first is not again and len(list(folder.glob("registration-*.npz"))) == 1
    _same_registration(first, again)
    slid, slid_again = fresh(motion=True), fresh(motion=True)
    _same_registration(slid, slid_again)
    assert "motion/explained" in slid.report and len(list(folder.glob("registration-*.npz"))) == 2
    other_rig = rigged.replace(rig={**rigged.rig, "B": truth["mouthSmileRight"]})
    louder = s.replace(blendshapes={**s.blendshapes, "jawOpen": s.neutral + 2 * (s.blendshapes["jawOpen"] - s.neutral)})
    fresh(tgt=other_rig, motion=True), fresh(src=louder, motion=True)
    assert len(list(folder.glob("registration-*.npz"))) == 4
    off = tmp_path / "none"
    _same_registration(fresh(where="off"), first)
    assert not off.exists() and len(list(folder.glob("registration-*.npz"))) == 4
    c._CACHE.clear()
