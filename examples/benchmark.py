"""Run backends on every benchmark case and write a markdown table.

    python examples/benchmark.py [--variants wrap deformation_transfer "latent vae+mlp" ...]
                                 [--cases bench_cases] [--out bench_out] [--shared ../shared/data]
                                 [--frames 1200] [--set experiment=paper ...] [--heldout]

Cases (framework/benchmark.py) are built once from ../shared/data into --cases: four stylized ICT
identities (synthetic, ground truth known exactly) and the MPFB hm08 head (artist-made shapes),
each with the hidden full rig and with VRChat / VRoid rigs (rig given, or only an animation);
``--rigs mmd`` builds MMD-morph rigs instead (``framework.rigs.MMD``, a kind no rule was chosen on;
give it its own ``--cases`` and ``--out``).
``--heldout`` builds and runs instead the held-out set (``framework.benchmark.HELDOUT_CASES``,
default folders heldout_cases/ and heldout_out/): four other identities, two proportions the
default cases lack, wider artist sizes; no default of any backend was chosen on it. ``--fresh``
the third set (``FRESH_CASES``, fresh_cases/ and fresh_out/): four more identities, other random
draws, made after every rule had been chosen, to check them once on cases none was tried on. ``--source
mpfb`` builds the cases with the MakeHuman head as the source (another artist's motions).
The tables give per case the mean per-shape relative error, the global one (all shapes' motion
together) and the mean cosine side by side, then means per rig kind.
Each run goes through the same pipeline as ``python run.py`` with scoring on; its run folder
lands in --out/<case>/<backend>/.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework.benchmark import RIG_KINDS, SETS, build_cases, rig_index, rig_kind  # noqa: E402
from framework.evaluation import best_size_error, scaled_sq_error  # noqa: E402
from framework.pipeline import run  # noqa: E402
from framework.registry import load_plugins  # noqa: E402
from framework.rigs import RIG_RECIPES  # noqa: E402


#: the default variants: label -> Hydra overrides (the same tokens as on run.py's command line)
VARIANTS = {
    "wrap": ["backend=wrap"],
    "deformation_transfer": ["backend=deformation_transfer"],
    "hybrid": ["backend=hybrid"],
    "rig_dictionary": ["backend=rig_dictionary"],
    "rig_regions": ["backend=rig_regions"],
    "blend": ["backend=blend"],
    "latent vae+mlp": ["backend=latent", "extractor=vae", "converter=mlp"],
    "latent vae+rbf": ["backend=latent", "extractor=vae", "converter=rbf"],
    "latent pca+mlp": ["backend=latent", "extractor=pca", "converter=mlp"],
    "latent pca+rbf": ["backend=latent", "extractor=pca", "converter=rbf"],
}


def _config(overrides: list[str], case: Path, out: Path, extra: list[str]):
    """Compose configs/config.yaml exactly as run.py does, with the case's paths."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        return compose("config", overrides=overrides + extra + [
            f"source.path={case / 'source'}", f"target.path={case / 'target'}",
            f"target.groundtruth={case / 'truth'}", f"output_dir={out}", "tracking=none"])


#: how the tables name the realistic rig kinds
RIG_NAMES = {"vrchat": "VRChat", "vroid": "VRoid", "mmd": "MMD"}


def tables(results: dict, backends: list[str], cases_dir: Path) -> str:
    """Markdown: per case mean / global relative error and mean cosine per backend, means per rig
    kind (synthetic and artist apart), and seconds per run."""
    infos = {c: json.loads((cases_dir / c / "case.json").read_text()) for c in results}
    f = lambda m: f"{m['rel_mean']:.3f} / {m['rel_global']:.3f} / {m['cos_mean']:.3f}"  # noqa: E731
    head = "| case | rig | " + " | ".join(backends) + " |\n|---|---|" + "---|" * len(backends)
    lines = [head]
    for case, row in results.items():
        lines.append(f"| {case} | {rig_kind(infos[case])} | " +
                     " | ".join(f(row[b]["summary"]["all"]) for b in backends) + " |")
    groups: dict[str, list[str]] = {}
    kinds = sorted({i.get("rig", "full") for i in infos.values()} - {"full"}, key=rig_index)
    everyone = f"all realistic rigs ({', '.join(RIG_NAMES.get(k, k) for k in kinds)})"
    for case, info in infos.items():
        groups.setdefault(f"{rig_kind(info)}, {info['kind']}", []).append(case)
        if info.get("rig", "full") != "full":
            groups.setdefault(everyone, []).append(case)
            groups.setdefault(f"all realistic rigs, {info['kind']}", []).append(case)
    group_head = head.replace("| case | rig |", "| mean over | cases |")
    means = [group_head]
    for label, group in sorted(groups.items()):
        cells = []
        for b in backends:
            a = [results[c][b]["summary"]["all"] for c in group]
            cells.append(" / ".join(f"{np.mean([m[k] for m in a]):.3f}" for k in ("rel_mean", "rel_global", "cos_mean")))
        means.append(f"| {label} | {len(group)} | " + " | ".join(cells) + " |")
    worse = ["", "Cases where a backend's mean error is above deformation_transfer's: " + ", ".join(
        f"{b} {sum(1 for c in results if results[c][b]['summary']['all']['rel_mean'] > results[c]['deformation_transfer']['summary']['all']['rel_mean'])}"
        f"/{len(results)}" for b in backends if b != "deformation_transfer")] if "deformation_transfer" in backends else []
    shapes = per_shape(results, backends, [c for c in results if infos[c].get("rig", "full") != "full"])
    shapes += size_or_direction(results, backends, groups, group_head)
    secs = ["| case | " + " | ".join(f"{b} s" for b in backends) + " |", "|---|" + "---|" * len(backends)]
    for case, row in results.items():
        secs.append(f"| {case} | " + " | ".join(f"{row[b]['seconds']:.1f}" for b in backends) + " |")
    return ("Relative error |R-G|/|G-N| per shape, mean / global (all shapes' motion together) / mean "
            "cosine (lower, lower, higher is better; 1 = the neutral).\n\n" + "\n".join(lines) + "\n\n" +
            "\n".join(means) + "\n" + "\n".join(worse) + "\n" + shapes +
            "\nSeconds per run (2-core CPU):\n\n" + "\n".join(secs) + "\n")


def _scaled_sq(m: dict, f: float) -> float:
    """:func:`framework.evaluation.scaled_sq_error` of a shape's metrics ``m`` (its size and cosine)."""
    return float(scaled_sq_error(m["size"], m["cos"], f))


def size_or_direction(results: dict, backends: list[str], groups: dict[str, list[str]], head: str) -> str:
    """Markdown: per group of cases and backend, the per-shape mean error; the same at each shape's
    best size (:func:`framework.evaluation.best_size_error`: the direction's part, what no choice of
    sizes removes); the median size against the truth's (above 1: the shapes move too far); and the
    mean with every shape of the group scaled by the one factor that errs least, that factor (a
    backend whose shapes are all too short by the same share would gain here as much as at the best
    sizes) and, at that scale, the global error. '-' for runs scored before sizes were."""
    lines = ["\nSize or direction: per-shape mean / the same at each shape's best size / median size "
             "(x the truth's) / the mean at the one best scale of all shapes (that scale, the global error "
             "there). The first minus the second is what the shapes' sizes cost.\n", head]
    scales = np.linspace(0.5, 2.0, 151)
    for label, group in sorted(groups.items()):
        cells = []
        for b in backends:
            per = [list(results[c][b].get("per_shape", {}).values()) for c in group]
            per = [p for p in per if p]
            rel = np.mean([np.mean([m["rel"] for m in p]) for p in per])
            best = np.mean([np.mean([best_size_error(m["cos"]) for m in p]) for p in per])
            cell = f"{rel:.3f} / {best:.3f} / -"
            if all("size" in m for p in per for m in p):
                size = np.median([m["size"] for p in per for m in p])
                err = [np.mean([np.mean([np.sqrt(_scaled_sq(m, f)) for m in p]) for p in per]) for f in scales]
                f = scales[int(np.argmin(err))]
                glob_ = np.mean([np.sqrt(sum(m["motion_sq"] * _scaled_sq(m, f) for m in p) /
                                         max(sum(m["motion_sq"] for m in p), 1e-30)) for p in per])
                cell = f"{rel:.3f} / {best:.3f} / {size:.2f} / {min(err):.3f} (x{f:.2f}, global {glob_:.3f})"
            cells.append(cell)
        lines.append(f"| {label} | {len(group)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def per_shape(results: dict, backends: list[str], cases: list[str]) -> str:
    """Markdown: each ARKit shape's relative error per backend, the mean over ``cases`` (the
    realistic ones), the shapes the last backend errs most on first; '' without such cases."""
    if not cases:
        return ""
    names = sorted({n for c in cases for n in results[c][backends[-1]].get("per_shape", {})})
    mean = {n: [np.mean([results[c][b]["per_shape"][n]["rel"] for c in cases
                         if n in results[c][b].get("per_shape", {})] or [np.nan]) for b in backends] for n in names}
    lines = [f"\nPer shape over the {len(cases)} realistic cases (mean relative error):\n",
             "| shape | " + " | ".join(backends) + " |", "|---|" + "---|" * len(backends)]
    lines += [f"| {n} | " + " | ".join(f"{v:.3f}" for v in mean[n]) + " |"
              for n in sorted(names, key=lambda n: -mean[n][-1])]
    return "\n".join(lines) + "\n"


def main() -> None:
    load_plugins()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="+", default=None,
                    help=f"labels of VARIANTS (default all: {', '.join(VARIANTS)}) or 'label=override,override'")
    ap.add_argument("--cases", default=None,
                    help="cases folder (default bench_cases; heldout_cases with --heldout, fresh_cases with --fresh)")
    ap.add_argument("--out", default=None,
                    help="runs folder (default bench_out; heldout_out with --heldout, fresh_out with --fresh)")
    ap.add_argument("--heldout", action="store_true",
                    help="the held-out cases (framework.benchmark.HELDOUT_CASES) instead of the default ones")
    ap.add_argument("--fresh", action="store_true",
                    help="the third set (framework.benchmark.FRESH_CASES), tried by no rule before its first run")
    ap.add_argument("--source", default="ict", choices=["ict", "mpfb"],
                    help="when building: the source head of every case (mpfb: the MakeHuman head's artist-made shapes)")
    ap.add_argument("--shared", default=str(REPO.parent / "shared" / "data"))
    ap.add_argument("--frames", type=int, default=1200, help="frames of each target's animation")
    ap.add_argument("--rigs", nargs="+", default=list(RIG_KINDS), choices=list(RIG_RECIPES),
                    help="when building: the realistic rig kinds of each identity (default %(default)s; "
                         "mmd: MikuMikuDance's morphs, a kind no rule was chosen on)")
    ap.add_argument("--only", nargs="*", default=None, help="case names to run")
    ap.add_argument("--set", nargs="*", default=[], help="extra overrides for every run, e.g. experiment=paper")
    ap.add_argument("--collect", action="store_true",
                    help="run nothing: make the tables from the run folders already in --out "
                         "(e.g. after runs split over several processes with --only)")
    args = ap.parse_args()
    if args.heldout and args.fresh:
        ap.error("--heldout and --fresh are two different sets: give one")
    stem = "heldout" if args.heldout else "fresh" if args.fresh else "bench"
    cases_dir = Path(args.cases or REPO / f"{stem}_cases")
    out = Path(args.out or REPO / f"{stem}_out")
    cases = sorted(p for p in cases_dir.glob("*") if (p / "case.json").exists()) if cases_dir.exists() else []
    if not cases or not any(json.loads((c / "case.json").read_text()).get("rig", "full") != "full" for c in cases):
        print(f"building benchmark cases into {cases_dir} ...")
        cases = build_cases(args.shared, cases_dir, n_frames=args.frames, source=args.source, rigs=args.rigs,
                            **SETS[stem])
    if args.only:
        cases = [c for c in cases if c.name in args.only]
    variants = {}
    for v in args.variants or list(VARIANTS):
        label, _, ov = v.partition("=")
        variants[label] = ov.split(",") if ov else VARIANTS[label]
    backends = list(variants)
    results: dict[str, dict[str, dict]] = {}
    for case in cases:
        folders = {b: out / case.name / b.replace(" ", "_").replace("+", "-") for b in backends}
        if args.collect:
            if all((d / "metrics.json").exists() for d in folders.values()):
                for b, d in folders.items():
                    m = json.loads((d / "metrics.json").read_text())
                    # the run's wall time when this script wrote it, else the sum of its stages
                    secs = d / "seconds.txt"
                    stages = m.get("timings") or json.loads((d / "timings.json").read_text())
                    m["seconds"] = float(secs.read_text()) if secs.exists() else \
                        sum(v for k, v in stages.items() if "/" not in k)  # 'transfer/...' lie inside 'transfer'
                    results.setdefault(case.name, {})[b] = m
            continue
        for b, d in folders.items():
            t = time.perf_counter()
            m = run(_config(variants[b], case, d, args.set))
            m["seconds"] = time.perf_counter() - t
            results.setdefault(case.name, {})[b] = m
            (d / "seconds.txt").write_text(f"{m['seconds']:.2f}\n")
    table = tables(results, backends, cases_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "benchmark.md").write_text(table)
    (out / "benchmark.json").write_text(json.dumps(
        {c: {b: {"summary": m["summary"], "seconds": m["seconds"]} for b, m in row.items()}
         for c, row in results.items()}, indent=1))
    print(table)
    print(f"wrote {out / 'benchmark.md'}")


if __name__ == "__main__":
    main()
