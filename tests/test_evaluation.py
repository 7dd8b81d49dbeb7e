import numpy as np

from conftest import tetra_character
from framework.evaluation import evaluate, shape_metrics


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
    import importlib.util

    from conftest import REPO

    spec = importlib.util.spec_from_file_location("benchmark_script", REPO / "examples" / "benchmark.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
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
