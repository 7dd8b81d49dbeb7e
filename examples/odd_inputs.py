"""Inputs a user's files carry and no benchmark case does: a controller out of scale, broken frames, a short dense performance.

    python examples/odd_inputs.py [--case bench_cases/ict_anime_vroid] [--backends rig_regions]
                                  [--out odd_out]

From a benchmark case whose target has a rig (``rig/*.obj``), this writes variants of its target
and runs each backend with ``run.py`` on them, printing the per-shape mean / global error / mean
cosine against the case's truth, and what the run did about it:

- the rig as made, and with its largest controller (the one that moves a vertex farthest: a
  VRoid rig's ``Fcl_MTH_A``) made 3, 10 and 100 x as large (``framework.reach``: a controller that
  moves a vertex beyond a face's reach sizes nothing in ``rig_regions``);
- a performance of the rig (1,200 independent frames, :func:`framework.dataset.sample_rig`, no rig
  given), as made, with frame 5 at the origin (a vertex cache's broken frame), and with one vertex
  of frame 5 thrown 100 head sizes along each axis; each broken one also with ``glitches=keep``;
- a short dense performance: 120 frames with about a third of the controllers at once (each
  controller's weight uniform in [-1.5, 1], clipped at 0), and the same with
  ``backend.recover_controllers=false`` (the frames are the rig) where the backend takes it.

Needs the case folder (``python examples/benchmark.py`` builds them). A benchmark, not a test.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def variants(case: Path, out: Path, tgt):
    """(label, case folder, target folder, extra overrides) for each variant of the case's target."""
    from framework.benchmark import copy_case, with_performance
    from framework.dataset import sample_rig

    N = tgt.neutral.astype(np.float64)
    names = sorted(tgt.rig)
    D = np.stack([tgt.rig[k].astype(np.float64) - N for k in names])
    yield "rig as made", case, case / "target", []
    big = names[int(np.argmax(np.linalg.norm(D, axis=2).max(1)))]
    for f in (3, 10, 100):
        d = copy_case(case, out / f"big{f}", tgt.replace(rig={**tgt.rig, big: (N + f * D[names.index(big)]).astype(np.float32)}))
        yield f"{big} x {f}", d, d / "target", []
    ds = sample_rig(tgt, 1200, seed=7, shapes="rig")
    frames = ds.frames
    broken = {"clean": frames, "frame 5 at the origin": frames.copy(), "a vertex of frame 5 thrown": frames.copy()}
    broken["frame 5 at the origin"][5] = 0.0
    broken["a vertex of frame 5 thrown"][5, len(N) // 2] += 100.0 * tgt.diagonal      # 100 head sizes along each axis
    for k, (label, F) in enumerate(broken.items()):
        d = with_performance(case, out / f"perf{k}" / "target", F)
        yield f"performance, 1200 frames: {label}", case, d, []
        if label != "clean":
            yield f"performance, 1200 frames: {label}, glitches=keep", case, d, ["glitches=keep"]
    W = np.clip(np.random.default_rng(2).uniform(-1.5, 1.0, (120, len(names))), 0, 1)
    d = with_performance(case, out / "dense" / "target", N[None] + np.einsum("fk,kvc->fvc", W, D))
    yield f"short dense performance: 120 frames, {(W >= 0.1).sum(1).mean():.1f} controllers at once", case, d, []
    yield "short dense performance, backend.recover_controllers=false", case, d, ["backend.recover_controllers=false"]


def main(argv=None) -> int:
    from framework.benchmark import performance_args, run_scored

    a, tgt = performance_args(__doc__, ["rig_regions"], "odd_out", argv)
    case, out = Path(a.case), Path(a.out)
    print(f"| {case.name} | " + " | ".join(f"{b}: per shape / global / cosine; what it did" for b in a.backends) + " |")
    print("|---|" + "---|" * len(a.backends))
    for i, (label, c, t, extra) in enumerate(variants(case, out, tgt)):
        cells = []
        for b in a.backends:
            if extra and extra[0].startswith("backend.") and b != "rig_regions":
                cells.append("-")
                continue
            m, p = run_scored(c, t, out / "runs" / f"{i:02d}_{b}", f"backend={b}", *extra)
            if m is None:
                cells.append("failed: " + (p.stderr.strip().splitlines() or ["?"])[-1][:120])
                continue
            s, rep = m["summary"]["all"], m.get("report") or {}
            did = []
            if "glitches" in m:
                did.append(f"left out frames {m['glitches']['target']['left_out']}")
            if rep.get("rig/out_of_scale"):
                did.append(f"out of scale: {', '.join(rep['rig/out_of_scale'])}")
            if "rig/atoms" in rep:
                did.append(f"rig: {rep['rig/atoms']} {rep['rig/kind']}")
            cells.append(f"{s['rel_mean']:.3f} / {s['rel_global']:.3f} / {s['cos_mean']:.3f}"
                         + (f"; {'; '.join(did)}" if did else ""))
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
