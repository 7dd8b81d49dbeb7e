"""Benchmark cases whose targets keep only some of their rig's controllers, to measure what a
backend does with the few shapes many avatars ship (two blinks; a blink and a vowel).

    python examples/cut_rigs.py --cases bench_cases --out cut_cases --keep Blink --suffix b1 ict_anime_vrchat
    python examples/cut_rigs.py --cases bench_cases --out cut_cases --keep Fcl_EYE_Close_L Fcl_EYE_Close_R \\
        --suffix b2 ict_chibi_vroid
    python examples/benchmark.py --cases cut_cases --out cut_out --variants rig_regions \\
        "nostyle=backend=rig_regions,backend.style_map=false" hybrid deformation_transfer

Each named case (one whose target has all the ``--keep`` controllers) is copied to
OUT/<case>_<suffix> with only those controllers in its target's rig. Source, truth and case.json
stay as they are (case.json gains ``"kept": [...]``).
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.benchmark import copy_case, variant_parser  # noqa: E402
from framework.io import load_character  # noqa: E402


def main(argv=None) -> int:
    ap = variant_parser(__doc__, "folder for the cut cases", "cases to copy (their targets must have these controllers)")
    ap.add_argument("--keep", nargs="+", required=True, help="the rig controllers to keep")
    ap.add_argument("--suffix", required=True, help="the cut cases' names are <case>_<suffix>")
    a = ap.parse_args(argv)
    cases, out = Path(a.cases), Path(a.out)
    for name in a.names:
        case = cases / name
        target = load_character(case / "target")
        missing = [n for n in a.keep if n not in target.rig]
        if missing:
            ap.error(f"{name}: its target's rig has no {', '.join(missing)} "
                     f"(it has: {', '.join(sorted(target.rig)) or 'no controllers'})")
        cut = target.replace(rig={n: target.rig[n] for n in a.keep})
        dst = copy_case(case, out / f"{name}_{a.suffix}", cut, kept=list(a.keep))
        print(f"{dst}: {len(a.keep)} of {len(target.rig)} rig controllers")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
