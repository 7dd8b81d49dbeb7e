"""A benchmark case's target written as a MikuMikuDance model (.pmx), to check that a model read from
.pmx gives what its folder gives.

    python examples/case_to_pmx.py --cases mmd_cases --out pmx_cases ict_chibi_mmd mpfb_hm08_mmd
    python run.py source.path=mmd_cases/ict_chibi_mmd/source target.path=pmx_cases/ict_chibi_mmd/model.pmx \\
        target.groundtruth=mmd_cases/ict_chibi_mmd/truth output_dir=OUT backend=rig_regions tracking=none

Each named case's target (its neutral, its rig controllers as vertex morphs) is written to
OUT/<case>/model.pmx in MMD's left-handed space by the tests' PMX writer (``tests/pmx_file.py``,
which also writes every kind of block a reader must step over), with its landmarks.json beside it.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from framework.benchmark import named_cases, variant_parser  # noqa: E402
from framework.io.pmx import MIRROR  # noqa: E402
from pmx_file import write_pmx  # noqa: E402


def main(argv=None) -> int:
    ap = variant_parser(__doc__, "folder for the .pmx models", "cases to write")
    a = ap.parse_args(argv)
    for name, _, t, _ in named_cases(ap, a.cases, a.names):
        dst = Path(a.out) / name
        dst.mkdir(parents=True, exist_ok=True)
        write_pmx(dst / "model.pmx", t.neutral * MIRROR, t.triangles,
                  {n: (s - t.neutral) * MIRROR for n, s in t.rig.items()}, sizes=(4, 1, 1, 2, 2, 1))
        lm = Path(a.cases) / name / "target" / "landmarks.json"
        if lm.exists():
            shutil.copy(lm, dst / "landmarks.json")
        print(f"{dst / 'model.pmx'}: {t.n_vertices} vertices, {len(t.rig)} morphs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
