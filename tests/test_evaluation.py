import numpy as np
import pytest

from conftest import tetra_character
from framework.evaluation import evaluate, shape_metrics


def _benchmark_script():
    """examples/benchmark.py as a module (it is a script, not part of the package)."""
    import importlib.util

    from conftest import REPO

    spec = importlib.util.spec_from_file_location("benchmark_script", REPO / "examples" / "benchmark.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_metrics_on_known_cases():
    ch = tetra_character()
    N = ch.neutral.astype(np.float64)
    G = N + np.array([0, 0.1, 0])
    m = shape_metrics(G, G, N, 2.0)
    assert m["rel"] == 0 and abs(m["cos"] - 1) < 1e-12 and m["eq10"] == 0
    m = shape_metrics(N, G, N, 2.0)            # the neutral itself: rel 1
    assert abs(m["rel"] - 1) < 1e-12
    m = shape_metrics(N + 2 * (G - N), G, N, 2.0)  # twice the motion: rel 1, cos 1
    assert abs(m["rel"] - 1) < 1e-12 and abs(m["cos"] - 1) < 1e-12
    assert abs(m["mean_dist"] - 0.1) < 1e-7
    assert abs(m["eq10"] - 6 * (0.1 / 2.0) ** 2) < 1e-9


def test_summaries_and_subsets():
    ch = tetra_character()
    N = ch.neutral
    truth = {"jawOpen": N + 0.1, "eyeBlinkLeft": N + np.array([0, 0.2, 0], np.float32), "browInnerUp": N}
    res = {"jawOpen": N + 0.1, "eyeBlinkLeft": N.copy()}
    ev = evaluate(res, truth, ch)
    assert ev["per_shape"]["jawOpen"]["rel"] < 1e-6 and abs(ev["per_shape"]["eyeBlinkLeft"]["rel"] - 1) < 1e-6
    assert ev["static_truth"] == [] and ev["missing"] == ["browInnerUp"]
    s = ev["summary"]["all"]
    assert abs(s["rel_mean"] - 0.5) < 1e-6 and s["n_shapes"] == 2
    expected_global = np.sqrt(0.2 ** 2 * 6 / (0.2 ** 2 * 6 + 0.1 ** 2 * 18))
    assert abs(s["rel_global"] - expected_global) < 1e-5
    assert ev["summary"]["seed7"]["n_shapes"] == 2


def test_the_benchmarks_per_shape_table_means_each_shape_over_the_realistic_cases():
    """examples/benchmark.py's per-shape table: each shape's mean relative error over the cases
    given, one column per backend, the last backend's worst shape first; no cases, no table."""
    bench = _benchmark_script()
    ps = lambda **r: {n: {"rel": v} for n, v in r.items()}  # noqa: E731
    results = {"a": {"dt": {"per_shape": ps(jawOpen=0.4, eyeBlinkLeft=0.2)},
                     "new": {"per_shape": ps(jawOpen=0.1, eyeBlinkLeft=0.3)}},
               "b": {"dt": {"per_shape": ps(jawOpen=0.6, eyeBlinkLeft=0.4)},
                     "new": {"per_shape": ps(jawOpen=0.4, eyeBlinkLeft=0.1)}},
               "full": {"dt": {"per_shape": ps(jawOpen=9.0, eyeBlinkLeft=9.0)},
                        "new": {"per_shape": ps(jawOpen=9.0, eyeBlinkLeft=9.0)}}}
    table = bench.per_shape(results, ["dt", "new"], ["a", "b"])
    rows = [ln for ln in table.splitlines() if ln.startswith("| jaw") or ln.startswith("| eye")]
    assert "over the 2 realistic cases" in table
    assert rows == ["| jawOpen | 0.500 | 0.250 |", "| eyeBlinkLeft | 0.300 | 0.200 |"]  # the new one's worst first
    assert bench.per_shape(results, ["dt", "new"], []) == ""


def test_size_and_the_error_left_at_the_best_size():
    """A shape that moves along the truth but twice as far errs 1 (the neutral's error), all of it
    size: at its best size it errs 0. One at 90 degrees errs the same at any size (1), and one that
    points away is best left at the neutral (1)."""
    ch = tetra_character()
    N = ch.neutral.astype(np.float64)
    d = np.zeros_like(N)
    d[:, 1] = 0.1
    side = np.zeros_like(N)
    side[:, 0] = 0.1
    twice = shape_metrics(N + 2 * d, N + d, N, 2.0)
    assert twice["size"] == pytest.approx(2.0) and twice["rel"] == pytest.approx(1.0)
    assert twice["rel_best_size"] == pytest.approx(0.0, abs=1e-7)
    turned = shape_metrics(N + 0.5 * d + 0.5 * side, N + d, N, 2.0)       # 45 degrees, short
    assert turned["size"] == pytest.approx(np.sqrt(0.5))
    assert turned["rel_best_size"] == pytest.approx(np.sqrt(0.5))           # sin 45
    assert turned["rel_best_size"] < turned["rel"] + 1e-12
    # the error at the best size is the least relative error over every size s >= 0
    errs = [shape_metrics(N + s * (0.5 * d + 0.5 * side), N + d, N, 2.0)["rel"] for s in np.linspace(0, 3, 301)]
    assert min(errs) == pytest.approx(turned["rel_best_size"], abs=1e-4)
    assert shape_metrics(N + side, N + d, N, 2.0)["rel_best_size"] == pytest.approx(1.0)
    assert shape_metrics(N - d, N + d, N, 2.0)["rel_best_size"] == 1.0
    ev = evaluate({"jawOpen": (N + 2 * d).astype(np.float32), "eyeBlinkLeft": (N + 0.5 * d).astype(np.float32)},
                  {"jawOpen": (N + d).astype(np.float32), "eyeBlinkLeft": (N + d).astype(np.float32)}, ch)
    s = ev["summary"]["all"]
    assert s["rel_mean"] == pytest.approx(0.75, abs=1e-5)                   # 1 and 0.5, all of it size
    assert s["rel_best_size_mean"] == pytest.approx(0.0, abs=1e-3)
    assert s["size_median"] == pytest.approx(1.25, abs=1e-5)


def test_the_benchmarks_size_table_splits_each_backends_error_into_size_and_direction():
    """examples/benchmark.py's size-or-direction table: per group the per-shape mean, the mean at
    the best size (from each shape's cosine), the median size and the mean at the one best scale of
    all shapes with the global error there; '-' where a run has no sizes."""
    bench = _benchmark_script()
    m = lambda rel, cos, size=None: {"rel": rel, "cos": cos, "motion_sq": 1.0,  # noqa: E731
                                     **({} if size is None else {"size": size})}
    results = {"a": {"dt": {"per_shape": {"jawOpen": m(1.0, 1.0, 2.0), "eyeBlinkLeft": m(0.6, 0.8, 1.0)}},
                     "old": {"per_shape": {"jawOpen": m(0.5, 0.6), "eyeBlinkLeft": m(1.0, -0.2)}}}}
    table = bench.size_or_direction(results, ["dt", "old"], {"realistic": ["a"]}, "| mean over | cases | dt | old |")
    row = [ln for ln in table.splitlines() if ln.startswith("| realistic")]
    # dt: mean rel 0.8; at the best size (0 + 0.6) / 2 = 0.3; median size 1.5; one scale f for both,
    # (|2f - 1| + sqrt(f^2 - 1.6 f + 1)) / 2, least at the grid's 0.5: (0 + sqrt(0.45)) / 2, global
    # sqrt(0.45 / 2). old: (0.8 + 1) / 2 = 0.9 at the best sizes, no sizes
    assert row == ["| realistic | 1 | 0.800 / 0.300 / 1.50 / 0.335 (x0.50, global 0.474) | 0.750 / 0.900 / - |"]


def test_the_benchmarks_tables_name_the_rig_kinds_they_hold(tmp_path):
    """examples/benchmark.py's means: the all-realistic row names the kinds its cases have, in
    framework.rigs' order (an MMD set: "all realistic rigs (MMD)"; with VRChat cases beside it
    "(VRChat, MMD)"), and each kind has its own row."""
    import json

    bench = _benchmark_script()
    info = {"a": {"kind": "synthetic", "rig": "mmd", "given": "rig"},
            "b": {"kind": "synthetic", "rig": "vrchat", "given": "animation"},
            "full": {"kind": "synthetic", "rig": "full", "given": "animation"}}
    for c, i in info.items():
        (tmp_path / c).mkdir()
        (tmp_path / c / "case.json").write_text(json.dumps(i))
    run = lambda rel: {"summary": {"all": {"rel_mean": rel, "rel_global": rel, "cos_mean": 0.9}},  # noqa: E731
                       "per_shape": {"jawOpen": {"rel": rel, "cos": 0.9, "motion_sq": 1.0}}, "seconds": 1.0}
    results = {c: {"deformation_transfer": run(0.4), "new": run(0.2)} for c in info}
    table = bench.tables(results, ["deformation_transfer", "new"], tmp_path)
    assert "| all realistic rigs (VRChat, MMD) | 2 | 0.400 / 0.400 / 0.900 | 0.200 / 0.200 / 0.900 |" in table
    assert "| mmd (rig given), synthetic | 1 |" in table and "| vrchat (animation only), synthetic | 1 |" in table
    only_mmd = bench.tables({"a": results["a"]}, ["deformation_transfer", "new"], tmp_path)
    assert "| all realistic rigs (MMD) | 1 |" in only_mmd
