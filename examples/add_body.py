"""Benchmark cases whose target's head is part of a whole figure in one mesh (a torso and arms under
and beside it, as VRChat avatars' "Body" is), to measure what a backend does on such avatars.

    python examples/add_body.py --cases bench_cases --out body_cases mpfb_hm08_vrchat ict_chibi_vroid
    python examples/benchmark.py --cases body_cases --out body_out --variants rig_regions deformation_transfer

Each named case is copied to OUT/<case>_body: its target with the body appended after the head's
vertices (every rig shape and frame too; :func:`framework.benchmark.on_a_body`), its truth with the
same body, unmoved. The target's landmarks.json is left out, so that a run finds the face on the
figure (``--keep-landmarks`` keeps it). case.json gains ``"body_vertices"``.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from framework.benchmark import copy_case, named_cases, on_a_body, variant_parser  # noqa: E402
from framework.io import write_obj  # noqa: E402


def main(argv=None) -> int:
    ap = variant_parser(__doc__, "folder for the cases on a body", "cases to copy")
    ap.add_argument("--keep-landmarks", action="store_true", help="keep the target's landmarks.json")
    a = ap.parse_args(argv)
    for name, _, target, truth in named_cases(ap, a.cases, a.names):
        figure, body = on_a_body(target if a.keep_landmarks else target.replace(landmarks=None))
        dst = copy_case(Path(a.cases) / name, Path(a.out) / f"{name}_body", figure, body_vertices=len(body))
        for f in (dst / "truth").glob("*.obj"):
            f.unlink()
        for n, s in truth.items():
            write_obj(dst / "truth" / f"{n}.obj", np.concatenate([s, body]), figure.polygons)
        print(f"{dst}: {target.n_vertices} head vertices and {len(body)} of its body")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
