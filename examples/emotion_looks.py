"""Does the seed's emotion miner help once the classifier sees a face it can read?

    python examples/emotion_looks.py [--cases ict_anime ...] [--bench bench_cases]
                                     [--miners emotion_landmark transfer]

Per case, the learned pipeline (``backend=latent extractor=vae converter=mlp``, the fast budget)
with each miner, on grey renders (the benchmark's heads have no materials) and on "painted"
heads (examples/pair_quality.py's ``painted``: a landmark-made base-colour texture and two
eyeballs, rendered through the textured path): the classifier's most frequent class and its
share, the pairs' error by geometry (median; the pair's target pose against the target's true
shapes mixed by the source frame's weights) and the final per-shape mean / global relative error.
``transfer`` (the fast budget's default, which renders nothing) is the reference. A benchmark,
not a test.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.perception import EMOTION_CLASSES as CLASSES  # noqa: E402


def main() -> None:
    from examples.benchmark import _config
    from examples.latent_stages import case_parser, ensure_cases, scored_pairs
    from examples.pair_quality import painted
    from framework.evaluation import evaluate
    from framework.io import load_character, load_shapes
    from framework.pipeline import _to_dict, make_backend
    from framework.registry import load_plugins

    load_plugins()
    ap = case_parser(__doc__, ["ict_anime", "ict_cartoon"])
    ap.add_argument("--miners", nargs="+", default=["emotion_landmark", "emotion_landmark:reference=neutral",
                                                    "landmark", "transfer"],
                    help="miner names, optionally with ':key=value,...' arguments")
    a = ap.parse_args()
    bench = ensure_cases(Path(a.bench), a.cases)
    rows = ["| case | miner | renders | top class source / target | pair error (geometry) | mean / global rel. error | seconds |",
            "|---|---|---|---|---|---|---|"]
    for case in a.cases:
        src0, tgt0 = load_character(bench / case / "source"), load_character(bench / case / "target")
        truth = load_shapes(bench / case / "truth", tgt0)
        for miner in a.miners:
            for look in (("grey", "painted") if miner.startswith("emotion") else ("-",)):
                src, tgt = (painted(src0), painted(tgt0)) if look == "painted" else (src0, tgt0)
                name, _, args = miner.partition(":")
                cfg = _config(["backend=latent", "extractor=vae", "converter=mlp", f"miner={name}"], bench / case,
                              REPO / "bench_out" / "looks" / case, [f"miner.{kv}" for kv in args.split(",") if kv])
                b = make_backend(_to_dict(cfg))
                t0 = time.perf_counter()
                shapes = b.transfer(src, tgt)
                seconds = time.perf_counter() - t0
                m = evaluate(shapes, truth, tgt)["summary"]["all"]
                # the pairs again (from the cache of renders and classifier outputs), scored by geometry
                pairs, pe = scored_pairs(b, src, tgt, truth)
                pe = float(np.median(pe))
                top = "-"
                counts = [pairs.report.get(f"emotion_top_class_counts_{s}") for s in ("source", "target")]
                if all(counts):
                    top = " / ".join(f"{CLASSES[int(np.argmax(c))]} {max(c) / max(sum(c), 1):.0%}" for c in counts)
                rows.append(f"| {case} | {miner} | {look} | {top} | {pe:.3f} | {m['rel_mean']:.3f} / "
                            f"{m['rel_global']:.3f} | {seconds:.0f} |")
                print(rows[-1], flush=True)
    print("\n".join(rows))


if __name__ == "__main__":
    main()
