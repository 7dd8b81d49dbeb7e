import numpy as np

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
    the head, and the wrap from the true correspondence is closer to the truth than from it."""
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
    err = float(cells[1].rstrip("%"))
    registered, true = (float(c.split("/")[0]) for c in cells[2:4])
    assert 0.1 < err < 3.0 and true < 0.9 * registered
