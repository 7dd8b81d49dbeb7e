"""Characters per hour on this machine: one sweep over the same characters with each launcher.

    python examples/bench_batch.py [--cases bench_cases] [--n 6] [--launchers basic joblib ray] [overrides ...]

Takes the target character of the first N realistic-rig benchmark cases (framework/benchmark.py;
built when missing), runs ``blendforge batch`` over them once per launcher (the default backend
unless an override says otherwise) and prints the wall time of each sweep and characters per hour.
A benchmark, not a test: the numbers depend on the machine.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=str(REPO / "bench_cases"))
    ap.add_argument("--n", type=int, default=6)
    ap.add_argument("--launchers", nargs="+", default=["basic", "joblib", "ray"])
    ap.add_argument("overrides", nargs="*")
    a = ap.parse_args()
    cases = Path(a.cases)
    if not any(cases.glob("*/case.json")):
        from framework.benchmark import build_cases

        build_cases(REPO.parent / "shared" / "data", cases)
    picked = sorted(d for d in cases.iterdir() if (d / "case.json").exists() and (d / "target").is_dir()
                    and d.name.endswith(("_vrchat", "_vroid")))[: a.n]
    work = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    chars = work / "characters"
    chars.mkdir()
    for d in picked:
        shutil.copytree(d / "target", chars / d.name)
    rows = []
    for launcher in a.launchers:
        extra = [] if launcher == "basic" else [f"hydra/launcher={launcher}"]
        t = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "framework.cli", "batch", str(chars), "--output",
                            str(work / launcher), "tracking=none", *extra, *a.overrides], cwd=REPO,
                           capture_output=True, text=True)
        secs = time.perf_counter() - t
        ok = sum(1 for _ in (work / launcher).glob("*/metrics.json"))
        rows.append((launcher, secs, ok))
        print(f"{launcher:7s} {secs:7.1f} s  {ok}/{len(picked)} characters  {3600 * ok / secs:6.0f} characters/hour"
              + ("" if p.returncode == 0 else f"  (exit {p.returncode}: {p.stderr.strip().splitlines()[-1:]})"),
              flush=True)
    print("\n| launcher | seconds | characters | characters/hour |\n|---|---|---|---|")
    for launcher, secs, ok in rows:
        print(f"| {launcher} | {secs:.0f} | {ok} | {3600 * ok / secs:.0f} |")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
