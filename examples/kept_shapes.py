"""What do ARKit shapes the target already has do for the others? Per case and kept set, with the truth.

    python examples/kept_shapes.py [--cases bench_cases] [--only ict_anime_vrchat mpfb_hm08_vroid ...]
                                   [--keep eyeBlinkLeft,eyeBlinkRight jawOpen,mouthSmileLeft,mouthSmileRight ...]
                                   [--backend rig_regions]

For each case (cases folder as ``examples/benchmark.py`` builds it), the backend runs once on the
target as it is (its rig, or its performance) and once per kept set with those shapes of the truth
given to the target as its own (``target.blendshapes``, as a GLB with eyeBlinkLeft among its
visemes has them). Printed: the mean relative error of the shapes that are not kept (all of them
are generated both times), the kind of rig the backend used and its size, and the sizes a kept
shape gave (``rig/kept_size``). Kept shapes are the artist's own: they should make the others no
worse (README *Backends*, the ``rig_regions`` bullet on ARKit shapes the target already has).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.evaluation import evaluate  # noqa: E402
from framework.benchmark import load_case  # noqa: E402
from framework.registry import create, load_plugins  # noqa: E402

DEFAULT_CASES = ["ict_anime_vrchat", "ict_chibi_vroid", "ict_cartoon_vrchat", "ict_anime_vroid_anim",
                 "mpfb_hm08_vroid", "mpfb_hm08_vrchat", "mpfb_hm08_vroid_anim"]
DEFAULT_KEEP = ["eyeBlinkLeft,eyeBlinkRight", "jawOpen,mouthSmileLeft,mouthSmileRight", "mouthFunnel,browInnerUp",
                "eyeBlinkLeft,eyeBlinkRight,jawOpen,mouthPucker"]


def others_error(out: dict, truth: dict, target, kept) -> float:
    """Mean relative error over the shapes of ``out`` that are not in ``kept``."""
    ps = evaluate(out, truth, target)["per_shape"]
    return float(np.mean([v["rel"] for n, v in ps.items() if n not in kept]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=str(REPO / "bench_cases"), help="the benchmark's cases folder")
    ap.add_argument("--only", nargs="*", default=DEFAULT_CASES)
    ap.add_argument("--keep", nargs="*", default=DEFAULT_KEEP, help="comma-separated sets of kept shapes")
    ap.add_argument("--backend", default="rig_regions")
    a = ap.parse_args(argv)
    load_plugins()
    sets = [tuple(k.split(",")) for k in a.keep]
    try:                                                # every case checked before the long runs
        loaded = [load_case(a.cases, case) for case in a.only]
    except FileNotFoundError as e:
        print(e, file=sys.stderr)
        return 2
    for case, (_, _, truth) in zip(a.only, loaded):
        missing = sorted({n for s in sets for n in s} - set(truth))
        if missing:
            print(f"{case}: the truth has no {', '.join(missing)}", file=sys.stderr)
            return 2
    print("| case | kept | rig | the others, rig alone | the others, with the kept shapes | kept sizes |")
    print("|---|---|---|---|---|---|")
    for case, (src, tgt, truth) in zip(a.only, loaded):
        alone = create("backend", a.backend).transfer(src, tgt)
        for kept in sets:
            backend = create("backend", a.backend)
            with_kept = tgt.replace(blendshapes={**tgt.blendshapes, **{n: truth[n] for n in kept}})
            out = backend.transfer(src, with_kept)
            rep = getattr(backend, "report_", {})
            sizes = ", ".join(f"{n} {v:.2f}" for n, v in rep.get("rig/kept_size", {}).items() if v != 1.0)
            print(f"| {case} | {' + '.join(kept)} | {rep.get('rig/kind', '-')} ({rep.get('rig/atoms', '-')}) | "
                  f"{others_error(alone, truth, tgt, kept):.4f} | {others_error(out, truth, tgt, kept):.4f} | "
                  f"{sizes or '-'} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
