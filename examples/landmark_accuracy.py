"""How close are automatic landmarks to known ones? MediaPipe on renders vs stored landmarks.

    python examples/landmark_accuracy.py [--cases bench_cases] [--shared ../shared/data] [--pictures DIR]
                                         [--transfer deformation_transfer ...] [--only CASE ...] [--skip-accuracy]

For each character with known landmarks (ICT FaceKit's 68 ground-truth vertices, the shipped demo
pair, the benchmark's sources and stylized targets, whose landmarks are ICT's carried through the
warp and remesh, and MPFB hm08, whose stored landmarks were themselves placed automatically), the
landmarks are detected again as if the character had none (framework.landmarks.detect_landmarks)
and compared, point by point, in units of the true outer-eye-corner distance.

With ``--transfer BACKEND ...`` it also runs those backends on every benchmark case (``--only``
some) three ways: with the stored landmarks, with the target's detected (source stored), and with
both detected, and prints the final blendshape error of each (``--skip-accuracy``: only that).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from framework import landmarks as lm  # noqa: E402
from framework.io import load_character  # noqa: E402
from framework.pipeline import DEMO_SOURCE, DEMO_TARGET  # noqa: E402


def characters(cases: Path, shared: Path):
    ict = shared / "ict-facekit" / "ict_facekit.npz"
    if ict.exists():
        from framework.synth import load_ict

        yield "ICT FaceKit generic, face+head (11,248 v)", load_ict(ict)
        yield "ICT FaceKit generic, full head with eyes (26,719 v)", load_ict(ict, face_head_only=False)
    yield "demo source (shipped)", load_character(DEMO_SOURCE)
    yield "demo target, stylized (shipped)", load_character(DEMO_TARGET)
    source_done = False
    for case in sorted(p for p in cases.glob("*") if (p / "case.json").exists()):
        if case.name.startswith("ict") and not source_done:  # the ICT cases share one source
            yield "benchmark source (ICT remeshed)", load_character(case / "source")
            source_done = True
        yield f"{case.name} target" + (" (stored landmarks are automatic)" if "mpfb" in case.name else ""), \
            load_character(case / "target")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--shared", default=str(REPO.parent / "shared" / "data"))
    ap.add_argument("--pictures", default=None, help="write each detection's picture here")
    ap.add_argument("--transfer", nargs="*", default=[], help="backends to score with detected landmarks")
    ap.add_argument("--only", nargs="*", default=None, help="with --transfer: these cases only")
    ap.add_argument("--skip-accuracy", action="store_true", help="with --transfer: only its table")
    a = ap.parse_args()
    groups = {"inner49": lm.INNER_49, "jaw": lm.JAW, "brows": lm.BROWS, "nose": lm.NOSE,
              "eyes": lm.EYE_RIGHT + lm.EYE_LEFT, "mouth": lm.MOUTH}
    rows = ["| character | vertices | inner49 mean | inner49 median | " + " | ".join(f"{g} mean" for g in list(groups)[1:])
            + " | rays into holes |", "|---|---|---|---|" + "---|" * (len(groups) - 1) + "---|"]
    from framework.perception import FaceLandmarker

    det = FaceLandmarker()
    for label, ch in ([] if a.skip_accuracy else characters(Path(a.cases), Path(a.shared))):
        truth = ch.landmarks
        ch.landmarks = None
        try:
            ids, rep = lm.detect_landmarks(ch, landmarker=det)
        except lm.LandmarkDetectionError as e:
            rows.append(f"| {label} | {ch.n_vertices} | no face found: {e.problem[:60]}... |")
            continue
        e = lm.landmark_errors(ids, truth, ch.neutral)
        rows.append(f"| {label} | {ch.n_vertices} | {np.nanmean(e[lm.INNER_49]):.3f} | {np.nanmedian(e[lm.INNER_49]):.3f} | "
                    + " | ".join(f"{np.nanmean(e[g]):.3f}" for k, g in list(groups.items())[1:])
                    + f" | {rep['rays_missed']} |")
        print(rows[-1], flush=True)
        if a.pictures:
            Path(a.pictures).mkdir(parents=True, exist_ok=True)
            lm.landmark_picture(ch, ids, rep).save(Path(a.pictures) / f"{label.split(' (')[0].replace(' ', '_').replace(',', '')}.png")
    print("\nAutomatic landmarks vs known ones, distance in outer-eye-corner distances:\n")
    print("\n".join(rows))
    if a.transfer:
        transfer_table(Path(a.cases), a.transfer, det, a.only)


def transfer_table(cases: Path, backends: list[str], det, only: list[str] | None = None) -> None:
    """Final error (mean relative error) of ``backends`` with stored vs detected landmarks: the
    target's alone (``landmarks=fill``: its lids on its rims whatever the source has) and both
    (``landmarks=auto``: rims only where both meshes have that opening, as the command line does)."""
    import copy

    from framework.evaluation import evaluate
    from framework.io import load_shapes
    from framework.pipeline import agree_on_openings
    from framework.registry import create, load_plugins

    load_plugins()
    rows = ["| case | backend | stored landmarks | target detected | both detected |", "|---|---|---|---|---|"]
    for case in sorted(p for p in cases.glob("*") if (p / "case.json").exists()):
        if only and case.name not in only:
            continue
        src, tgt = load_character(case / "source"), load_character(case / "target")
        truth = load_shapes(case / "truth", tgt)
        found = {}
        for side, ch in (("source", src), ("target", tgt)):
            c = copy.copy(ch)
            c.landmarks = None
            ids, rep = lm.detect_landmarks(c, landmarker=det)
            c.landmarks = ids
            found[side] = (c, rep)
        target_alone = found["target"][0].landmarks.copy()   # landmarks=fill: its rims whatever the source has
        both = {side: (copy.copy(c), dict(rep)) for side, (c, rep) in found.items()}
        agree_on_openings(both)                                # landmarks=auto: rims only where both have them
        for b in backends:
            errs = []
            for detected in ((), ("target",), ("source", "target")):
                pair = [copy.copy(src), copy.copy(tgt)]
                for p, side in zip(pair, ("source", "target")):
                    if side in detected:
                        p.landmarks = both[side][0].landmarks if len(detected) == 2 else target_alone
                out = create("backend", b).transfer(*pair)
                errs.append(evaluate(out, truth, pair[1])["summary"]["all"]["rel_mean"])
            rows.append(f"| {case.name} | {b} | " + " | ".join(f"{e:.3f}" for e in errs) + " |")
            print(rows[-1], flush=True)
    print("\nFinal blendshape error (mean |R-G|/|G-N|) with stored vs detected landmarks:\n")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
