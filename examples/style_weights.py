"""How close do the transfers come to the truth once restyled by the rig? Per weight pair, with the truth.

    python examples/style_weights.py [--cases bench_cases] [--only ict_anime_vrchat ict_cartoon_vroid]
                                     [--weights 0.3,0.02 4,0.5 3,0.02 ...] [--shapes]

For each realistic-rig case (cases folder as ``examples/benchmark.py`` builds it), ``rig_regions``'
geometric transfers (its ``init`` with its registration, slid by the rig) before any rule of its own, and
the same transfers restyled by :func:`plugins.backends.rig_regions.style_map` at each ``smooth,ridge``
pair: the per-shape mean relative error of each against the case's truth, and the share of the rig
their non-negative mixes explain. This is how ``style_smooth`` / ``style_ridge`` (0.3 / 0.02) were
chosen, on ``ict_anime_vrchat`` and ``ict_cartoon_vroid`` alone (README *Realistic rigs*). ``--shapes``
lists per case the five shapes the map helps most and the five it hurts most at the first pair.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.benchmark import load_case  # noqa: E402
from framework.registry import create, load_plugins  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=str(REPO / "bench_cases"), help="the benchmark's cases folder")
    ap.add_argument("--only", nargs="*", default=["ict_anime_vrchat", "ict_cartoon_vroid"])
    ap.add_argument("--weights", nargs="*", default=["0.3,0.02", "1,0.1", "3,0.02", "4,0.5"],
                    help="smooth,ridge pairs")
    ap.add_argument("--shapes", action="store_true")
    a = ap.parse_args(argv)
    load_plugins()
    from plugins.backends.hybrid import explained_share
    from plugins.backends.rig_dictionary import geometric_starts
    from plugins.backends.rig_regions import rig_atoms, style_map

    pairs = [tuple(float(x) for x in w.split(",")) for w in a.weights]
    print("| case | rig | transfers | " + " | ".join(f"restyled {s:g} / {r:g}" for s, r in pairs) + " |")
    print("|---|---|---|" + "---|" * len(pairs))
    for case in a.only:
        try:
            src, tgt, truth = load_case(a.cases, case)
        except FileNotFoundError as e:
            print(e, file=sys.stderr)
            return 2
        backend = create("backend", "rig_regions")
        backend.report_ = {}
        base, _ = geometric_starts(backend, src, tgt)
        names = [n for n in base if n in truth]
        N = tgt.neutral.astype(np.float64)
        G = np.stack([base[n] - N for n in names])
        T = np.stack([truth[n] - N for n in names])
        _, A, kind = rig_atoms(tgt, backend.max_frames, backend.seed, backend.recover_controllers)

        def rel(X):
            return (np.linalg.norm((X - T).reshape(len(T), -1), axis=1)
                    / np.linalg.norm(T.reshape(len(T), -1), axis=1))

        r0 = rel(G)
        cells, first = [], None
        for s, r in pairs:
            Gs, _ = style_map(G, A, tgt.triangles, s, r)
            rs = rel(Gs)
            first = rs if first is None else first
            cells.append(f"{rs.mean():.4f} (explains {np.mean(explained_share(Gs, A)):.3f})")
        print(f"| {case} | {len(A)} {kind} | {r0.mean():.4f} (explains {np.mean(explained_share(G, A)):.3f}) | "
              + " | ".join(cells) + " |")
        if a.shapes:
            order = np.argsort(first - r0)
            print("  helped most: " + ", ".join(f"{names[k]} {r0[k]:.3f} -> {first[k]:.3f}" for k in order[:5]))
            print("  hurt most:   " + ", ".join(f"{names[k]} {r0[k]:.3f} -> {first[k]:.3f}" for k in order[-5:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
