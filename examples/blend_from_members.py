"""Score ``backend=blend`` from its members' saved runs, with the backend's own mixing.

    python examples/benchmark.py --variants rig_regions "latent vae+mlp" --out OUT [--only ...]
    python examples/blend_from_members.py --out OUT [--cases bench_cases] [--latent-weight W] [--no-trust-rig]
                                          [--latent-min-scale 1] [--symmetry auto|off] [--where all|...]
                                          [--outside 0] [--hybrid OUT_H --hybrid-share 0.25]

``blend`` is, per shape, a mix of ``rig_regions``' and ``latent``'s shapes (the same members it
runs, with the same defaults); this mixes the shapes the two runs wrote (OUT/<case>/rig_regions,
OUT/<case>/latent_vae-mlp) with :meth:`BlendBackend.weights` and :meth:`BlendBackend._mix`, so
that mixing rules are compared on the same members without running them again. The shapes
rig_regions grew to their controller's size come from its ``metrics.json`` (``rig/grown``), or
for older runs from its ``shape_sources.json`` ("at its controller's size"); where its report's
``rig/threshold_scale`` is below ``--latent-min-scale`` the blend is its shapes alone, as the
backend's (``BlendBackend.another_artist``). The mix then goes
through the run's symmetry stage (``--symmetry``, as ``symmetry=``). ``--where`` takes the learned
member only on some shapes, to see where its share gains (the backend mixes it on all): ``learned``
the shapes its own report (``learned_share/<name>``) says are at least half learned, ``unlearned``
the others (its hybrid geometric transfer, mostly), ``no-rig-mix`` those whose ``rig_regions``
source takes no mix of the rig ("geometric transfer ...", the dictionary's), ``unlearned-no-rig-mix``
both; ``--outside F`` leaves the other shapes F x the share instead of none. ``--hybrid-share A
--hybrid OUT_H`` first mixes A of ``hybrid``'s shapes (OUT_H/<case>/hybrid) into the rig member's
where its source takes no mix of the rig (on a rig the transfers explain; the shapes a controller
sized keep theirs): the rig member's column is then that mix. Prints, per case,
per-shape mean / global relative error / mean cosine of each member and of the blend, then the
means.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework import symmetry  # noqa: E402
from framework.benchmark import rig_kind  # noqa: E402
from framework.evaluation import evaluate  # noqa: E402
from framework.io import load_character, load_shapes, read_obj  # noqa: E402
from framework.registry import create, load_plugins  # noqa: E402


def _shapes(run: Path) -> dict[str, np.ndarray]:
    return {p.stem: read_obj(p, vertices_only=True).vertices for p in sorted((run / "blendshapes").glob("*.obj"))}


def _report(run: Path) -> dict:
    return json.loads((run / "metrics.json").read_text()).get("report", {})


def _grown(run: Path, rep: dict) -> set[str]:
    if "rig/grown" in rep:
        return set(rep["rig/grown"])
    src = run / "shape_sources.json"
    sources = json.loads(src.read_text()) if src.exists() else {}
    return {n for n, s in sources.items() if "at its controller's size" in str(s)}


#: a ``rig_regions`` source that takes the rig's mix: "0.91 from Fcl_MTH_A", "0.88 31% from ..."
_FROM_RIG = re.compile(r"^-?\d\.\d\d (\d+% )?from ")


def _where(where: str, names, learned: dict, sources: dict) -> set[str]:
    """The shapes of ``names`` that ``--where`` lets the learned member take a share of."""
    unlearned = {n for n in names if float(learned.get(f"learned_share/{n}", 1.0)) < 0.5}
    no_mix = {n for n in names if not _FROM_RIG.match(str(sources.get(n, "")))}
    return {"all": set(names), "learned": set(names) - unlearned, "unlearned": unlearned,
            "no-rig-mix": no_mix, "unlearned-no-rig-mix": unlearned & no_mix}[where]


def _outside(weights: dict[str, float], some: set[str], outside: float) -> dict[str, float]:
    """The weights with the shapes outside ``some`` at ``outside`` x theirs (0: the rig member's alone)."""
    return {n: w if n in some else outside * w for n, w in weights.items()}


def _with_hybrid(A: dict[str, np.ndarray], H: dict[str, np.ndarray], share: float, rep: dict,
                 grown: set[str]) -> dict[str, np.ndarray]:
    """The rig member's shapes with ``share`` of ``hybrid``'s mixed back where its source takes no
    mix of the rig and no controller sized it, on a rig the transfers explain (threshold scale 1)."""
    if float(rep.get("rig/threshold_scale", 1.0)) < 1.0:
        return A
    no_mix = _where("no-rig-mix", A, {}, rep.get("sources") or {}) - set(grown)
    return {n: (1.0 - share) * v + share * H[n] if n in no_mix and n in H else v for n, v in A.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="the benchmark's output folder holding both members' runs")
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--latent-weight", type=float, default=None,
                    help="the learned member's share (as backend.latent_weight; default: the backend's)")
    ap.add_argument("--no-trust-rig", action="store_true")
    ap.add_argument("--latent-min-scale", type=float, default=1.0,
                    help="as backend.latent_min_scale: 0 mixes the learned member on every case")
    ap.add_argument("--symmetry", default="auto", choices=("auto", "off"), help="the run's symmetry stage (as symmetry=)")
    ap.add_argument("--where", default="all", choices=("all", "learned", "unlearned", "no-rig-mix", "unlearned-no-rig-mix"),
                    help="the shapes the learned member takes its share of (an analysis; the backend: all)")
    ap.add_argument("--hybrid", default=None,
                    help="a runs folder holding <case>/hybrid (backend=hybrid's runs), for --hybrid-share")
    ap.add_argument("--hybrid-share", type=float, default=0.0,
                    help="mix this share of hybrid's shapes into the rig member's where its source takes no mix "
                         "of the rig (threshold scale 1, no controller's size): the cases without a hybrid run "
                         "are left out")
    ap.add_argument("--outside", type=float, default=0.0,
                    help="with --where: the learned member's share on the other shapes, as a fraction of its share "
                         "(default 0: none; 0.5: half of it)")
    a = ap.parse_args(argv)
    if a.hybrid_share > 0 and not a.hybrid:
        ap.error("--hybrid-share needs --hybrid")
    load_plugins()
    weight = {} if a.latent_weight is None else {"latent_weight": a.latent_weight}
    blend = create("backend", "blend", trust_rig=not a.no_trust_rig, latent_min_scale=a.latent_min_scale, **weight)
    cols = ("rig_regions", "latent vae+mlp", "blend")
    rows, kinds = [], []
    print("| case | " + " | ".join(cols) + " | shapes at their controller's size |")
    print("|---" * (len(cols) + 2) + "|")
    for cdir in sorted(Path(a.out).iterdir()):
        rr, lat = cdir / "rig_regions", cdir / "latent_vae-mlp"
        if not ((rr / "metrics.json").exists() and (lat / "metrics.json").exists()):
            continue
        case = Path(a.cases) / cdir.name
        target = load_character(case / "target")
        truth = load_shapes(case / "truth", target)
        A, B = _shapes(rr), _shapes(lat)
        rep = _report(rr)
        grown = _grown(rr, rep)
        if a.hybrid_share > 0:
            hy = Path(a.hybrid) / cdir.name / "hybrid"
            if not (hy / "metrics.json").exists():
                continue
            A = _with_hybrid(A, _shapes(hy), a.hybrid_share, rep, grown)
        # the backend's own rule: no learned member where the rig says another artist made it
        away = blend.another_artist(rep)
        weights = blend.weights(A, B, set(target.blendshapes), grown)
        if a.where != "all":
            some = _where(a.where, weights, _report(lat), rep.get("sources") or {})
            weights = _outside(weights, some, a.outside)
        mixed = A if away else blend._mix(A, B, weights)
        # then the run's symmetry stage, as a backend=blend run has it (the members' runs had it
        # too, but a pair mixed with other weights on its two sides is no longer mirror images)
        mixed, _ = symmetry.for_run({"symmetry": a.symmetry}, target, mixed, say=lambda *_: None)
        r = []
        for shapes in (A, B, mixed):
            s = evaluate(shapes, truth, target)["summary"]["all"]
            r.append((s["rel_mean"], s["rel_global"], s["cos_mean"]))
        info = json.loads((case / "case.json").read_text()) if (case / "case.json").exists() else {}
        kinds.append(f"{rig_kind(info)}, {info.get('kind', '?')}")
        rows.append(r)
        print(f"| {cdir.name} | " + " | ".join(f"{m:.3f} / {g:.3f} / {c:.3f}" for m, g, c in r) + f" | {len(grown)} |",
              flush=True)
    if rows:
        R = np.array(rows)   # (cases, members, 3)
        realistic = [i for i, k in enumerate(kinds) if not k.startswith("full")]
        for what, sel in ((f"mean ({len(rows)} cases)", R), (f"realistic rigs ({len(realistic)} cases)", R[realistic])):
            if len(sel):   # to four places: the shares compared differ in the third
                print(f"| {what} | " + " | ".join(" / ".join(f"{v:.4f}" for v in sel[:, k].mean(0))
                                                  for k in range(len(cols))) + " | |")
        for kind in sorted(set(kinds)):
            sel = R[[i for i, k in enumerate(kinds) if k == kind]]
            print(f"| {kind} ({len(sel)}) | " + " | ".join(" / ".join(f"{v:.3f}" for v in sel[:, k].mean(0))
                                                         for k in range(len(cols))) + " | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
