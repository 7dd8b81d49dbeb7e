"""ARKit performance retargeting: a Live Link Face CSV (or plain weights) drives the target's shapes.

    python -m framework.retarget RUN_DIR PERFORMANCE.csv [--out anim.glb] [--gif preview.gif]

RUN_DIR is a run folder (its ``<target>.glb`` holds the generated ARKit morph targets). The
result is the target's GLB with its morph weights keyed over time at the file's frame rate, and
a GIF preview rendered on the CPU.

Live Link Face CSV: header ``Timecode,BlendShapeCount,EyeBlinkLeft,...`` (PascalCase ARKit
names, then head and eye rotations), timecode ``HH:MM:SS:FF.fff``. A plain CSV (one column per
ARKit name, optional ``time`` column in seconds) or JSON (``{"fps": 30, "frames": [{name: w}]}``
or a list of such dicts) works too.
"""
from __future__ import annotations

import argparse
import csv
import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import arkit
from .errors import InputError

_TIMECODE = re.compile(r"^(\d+):(\d{2}):(\d{2})[:;](\d+)(?:\.(\d+))?$")
_STANDARD_FPS = (24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 120.0)
#: Live Link Face columns that are not blendshapes
LIVE_LINK_EXTRA = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
                   "RightEyeYaw", "RightEyePitch", "RightEyeRoll")


@dataclass
class Performance:
    """ARKit weights over time.

    Attributes:
        names: ARKit names, one per column of ``weights``.
        weights: (N, K) float32 in [0, 1].
        times: (N,) seconds from the first frame.
        fps: the frame rate (from the timecodes, or given).
    """

    names: list[str]
    weights: np.ndarray
    times: np.ndarray
    fps: float

    def for_shapes(self, shape_names: list[str]) -> np.ndarray:
        """(N, len(shape_names)) weights in that order; shapes the performance lacks get 0."""
        out = np.zeros((len(self.weights), len(shape_names)), np.float32)
        for k, n in enumerate(shape_names):
            if n in self.names:
                out[:, k] = self.weights[:, self.names.index(n)]
        return out


def _parse_timecode(tc: str, path, row: int) -> tuple[int, int, int, int, float]:
    m = _TIMECODE.match(tc.strip())
    if not m:
        raise InputError(path, f"row {row}: timecode '{tc}' is not HH:MM:SS:FF.fff")
    h, mi, s, f = (int(m.group(i)) for i in range(1, 5))
    frac = float("0." + m.group(5)) if m.group(5) else 0.0
    if mi > 59 or s > 59:
        raise InputError(path, f"row {row}: timecode '{tc}' has minutes or seconds above 59")
    return h, mi, s, f, frac


def _columns(header: list[str], path) -> dict[int, str]:
    """column index -> ARKit name; warns about unknown columns and missing ARKit names."""
    cols, unknown, seen = {}, [], {}
    for i, h in enumerate(header):
        if h in ("Timecode", "BlendShapeCount", "time", "Time") or h in LIVE_LINK_EXTRA:
            continue
        n = arkit.normalize_name(h)
        if n is None or n in arkit.SPLIT_TO_SINGLE:
            unknown.append(h)
            continue
        if n in seen:
            raise InputError(path, f"columns '{seen[n]}' and '{h}' both mean '{n}'")
        seen[n] = h
        cols[i] = n
    if not cols:
        raise InputError(path, "no column is an ARKit blendshape (expected e.g. EyeBlinkLeft, jawOpen)")
    if unknown:
        warnings.warn(f"{path}: ignoring {len(unknown)} columns that are not ARKit blendshapes: "
                      f"{', '.join(unknown[:6])}", stacklevel=3)
    missing = [n for n in arkit.ARKIT_NAMES if n not in seen]
    if missing:
        warnings.warn(f"{path}: {len(missing)} ARKit blendshapes have no column and stay at 0: "
                      f"{', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}", stacklevel=3)
    return cols


def _weights(rows: list[list[str]], cols: dict[int, str], path, first_row: int) -> np.ndarray:
    W = np.zeros((len(rows), len(cols)), np.float32)
    for r, row in enumerate(rows):
        for k, (i, n) in enumerate(cols.items()):
            try:
                W[r, k] = float(row[i])
            except (IndexError, ValueError):
                raise InputError(path, f"row {first_row + r}: column '{n}' holds "
                                       f"'{row[i] if i < len(row) else ''}', not a number") from None
    if not np.isfinite(W).all():
        raise InputError(path, "the weights hold NaN or infinite values")
    out = (W < -1e-6) | (W > 1 + 1e-6)
    if out.any():
        warnings.warn(f"{path}: {int(out.sum())} weights lie outside 0..1 (from {W.min():.3f} to "
                      f"{W.max():.3f}); clipped", stacklevel=3)
    return np.clip(W, 0, 1)


def read_performance(path, fps: float | None = None) -> Performance:
    """Read a Live Link Face CSV, a plain CSV of ARKit weights, or a JSON of weights.

    Args:
        path: the file.
        fps: frame rate of a file without timecodes (default 30), or to override the timecodes'.

    Raises:
        InputError: unreadable file, no ARKit column, a bad timecode, a non-number, time going back.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    if path.suffix.lower() == ".json":
        return _read_json(path, fps)
    with open(path, newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    if len(rows) < 2:
        raise InputError(path, "needs a header and at least one frame")
    header = [h.strip() for h in rows[0]]
    cols = _columns(header, path)
    body = rows[1:]
    W = _weights(body, cols, path, 2)
    names = list(cols.values())
    if "Timecode" in header:
        ti = header.index("Timecode")
        tcs = [_parse_timecode(r[ti] if ti < len(r) else "", path, k + 2) for k, r in enumerate(body)]
        if fps is None:
            top = max(t[3] for t in tcs) + 1
            fps = next((f for f in _STANDARD_FPS if f >= top), float(top))
        times = np.array([h * 3600 + m * 60 + s + (f + fr) / fps for h, m, s, f, fr in tcs])
        if (np.diff(times) < 0).any():
            k = int(np.nonzero(np.diff(times) < 0)[0][0]) + 3
            raise InputError(path, f"row {k}: the timecode goes back in time")
        if len(tcs) and max(t[3] for t in tcs) >= fps:
            raise InputError(path, f"frame numbers reach {max(t[3] for t in tcs)} at {fps:g} fps")
        times = times - times[0]
    elif "time" in header or "Time" in header:
        ti = header.index("time") if "time" in header else header.index("Time")
        times = np.array([float(r[ti]) for r in body])
        times -= times[0]
        fps = fps or (1.0 / float(np.median(np.diff(times))) if len(times) > 1 else 30.0)
    else:
        fps = fps or 30.0
        times = np.arange(len(body)) / fps
    return Performance(names, W, times.astype(np.float32), float(fps))


def _read_json(path: Path, fps: float | None) -> Performance:
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InputError(path, f"not valid JSON ({e})") from None
    frames = data.get("frames") if isinstance(data, dict) else data
    if not isinstance(frames, list) or not frames or not all(isinstance(f, dict) for f in frames):
        raise InputError(path, 'expected {"fps": 30, "frames": [{"jawOpen": 0.5, ...}, ...]} or a list of dicts')
    fps = fps or float(data.get("fps", 30.0)) if isinstance(data, dict) else (fps or 30.0)
    header = sorted({k for f in frames for k in f})
    cols = _columns(header, path)
    rows = [[str(f.get(h, 0.0)) for h in header] for f in frames]
    W = _weights(rows, cols, path, 1)
    return Performance(list(cols.values()), W, (np.arange(len(frames)) / fps).astype(np.float32), fps)


def write_performance_glb(path, run_glb, perf: Performance) -> list[str]:
    """The run's target GLB with the performance's weights keyed over time.

    Returns:
        The morph target names, in the order of the animation's weights.
    """
    from .io import read_gltf, write_glb

    g = read_gltf(run_glb)
    if not g.target_names:
        raise InputError(run_glb, "has no morph targets to animate")
    W = perf.for_shapes(g.target_names)
    write_glb(path, g.vertices, g.triangles, dict(zip(g.target_names, g.target_deltas)), weights=W,
              times=perf.times, name=Path(run_glb).stem)
    return g.target_names


def preview_gif(path, run_glb, perf: Performance, size: int = 192, max_fps: float = 15.0,
                landmarks=None) -> int:
    """Render the performance on the target to a GIF (at most ``max_fps``). Returns the frame count."""
    from PIL import Image

    from .io import read_gltf
    from .render import Camera, render

    g = read_gltf(run_glb)
    W = perf.for_shapes(g.target_names)
    step = max(1, int(round(perf.fps / max_fps)))
    cam = Camera.fit_face(g.vertices, landmarks, size) if landmarks is not None else Camera.fit(g.vertices, size)
    images = [Image.fromarray(render(g.vertices + np.tensordot(w, g.target_deltas, 1), g.triangles, cam))
              for w in W[::step]]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * step / perf.fps),
                   loop=0)
    return len(images)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", help="a run folder of python run.py (holds <target>.glb)")
    ap.add_argument("performance", help="Live Link Face CSV, plain CSV or JSON of ARKit weights")
    ap.add_argument("--out", help="animated GLB (default RUN_DIR/<target>_performance.glb)")
    ap.add_argument("--gif", help="GIF preview (default next to the GLB); 'none' to skip")
    ap.add_argument("--fps", type=float, default=None, help="override the frame rate")
    a = ap.parse_args(argv)
    run = Path(a.run_dir)
    glbs = [p for p in run.glob("*.glb") if not p.stem.endswith("_performance")]
    if not run.is_dir():
        raise InputError(run, "no such run folder (one that python run.py wrote)")
    if len(glbs) != 1:
        raise InputError(run, f"expected one <target>.glb from python run.py, found {len(glbs)}")
    perf = read_performance(a.performance, a.fps)
    out = Path(a.out) if a.out else run / f"{glbs[0].stem}_performance.glb"
    names = write_performance_glb(out, glbs[0], perf)
    used = [n for n in perf.names if n in names]
    print(f"{out}: {len(perf.weights)} frames at {perf.fps:g} fps ({perf.times[-1]:.2f} s), "
          f"{len(used)} of {len(names)} morph targets driven")
    if a.gif != "none":
        gif = Path(a.gif) if a.gif else out.with_suffix(".gif")
        n = preview_gif(gif, glbs[0], perf)
        print(f"{gif}: {n} frames")


if __name__ == "__main__":
    main()
