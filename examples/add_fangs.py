"""Benchmark cases whose targets carry VRoid's skin fangs beside their rig, to measure what rig
shapes that are no expression do to a backend.

    python examples/add_fangs.py --cases bench_cases --out fang_cases ict_chibi_vrchat ict_anime_vroid ...
    python examples/benchmark.py --cases fang_cases --out fang_out --variants rig_regions --only ict_chibi_vrchat ...

Each named case (one whose target has rig controllers) is copied to OUT with
:func:`framework.rigs.with_fangs` added to its target's rig: ``Fcl_MTH_SkinFung``, ``_L``, ``_R``,
bumps under the upper lip that no mix of ARKit shapes makes. Source, truth and case.json stay as
they are (case.json gains ``"fangs": true``).
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.benchmark import copy_case, variant_parser  # noqa: E402
from framework.io import load_character  # noqa: E402
from framework.rigs import with_fangs  # noqa: E402


def main(argv=None) -> int:
    ap = variant_parser(__doc__, "folder for the cases with fangs",
                        "cases to copy (their targets must have rig controllers)")
    a = ap.parse_args(argv)
    cases, out = Path(a.cases), Path(a.out)
    for name in a.names:
        case = cases / name
        target = load_character(case / "target")
        if not target.rig:
            ap.error(f"{name}: its target has no rig controllers (an animation-only case?)")
        dst = copy_case(case, out / name, with_fangs(target), fangs=True)
        print(f"{dst}: {len(target.rig)} + 3 rig controllers")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
