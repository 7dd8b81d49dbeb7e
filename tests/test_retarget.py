"""Live Link Face CSV -> animated GLB + GIF, and clear errors on malformed performances."""
import json
import warnings

import numpy as np
import pytest

from framework import arkit
from framework.errors import InputError
from framework.io import read_gltf, write_character_glb
from framework.retarget import LIVE_LINK_EXTRA, main, read_performance


def write_live_link_csv(path, n=12, fps=60, start="14:23:15:50.000", values=None, drop=()):
    """A file in Live Link Face's own layout: Timecode, BlendShapeCount, 52 PascalCase names, 9 rotations."""
    names = [n_[0].upper() + n_[1:] for n_ in arkit.ARKIT_NAMES if n_ not in drop]
    header = ["Timecode", "BlendShapeCount"] + names + list(LIVE_LINK_EXTRA)
    h, m, s, f = (int(x) for x in start.split(".")[0].split(":"))
    rng = np.random.default_rng(0)
    W = rng.random((n, len(names))) if values is None else values
    lines = [",".join(header)]
    for k in range(n):
        total = f + k
        ss, ff = s + total // fps, total % fps
        tc = f"{h:02d}:{m:02d}:{ss:02d}:{ff:02d}.{(k * 37) % 1000:03d}"
        lines.append(",".join([tc, str(len(names))] + [f"{w:.6f}" for w in W[k]] + ["0.01"] * 9))
    path.write_text("\n".join(lines) + "\n")
    return names, W


def test_live_link_csv_layout_and_timing(tmp_path):
    p = tmp_path / "take.csv"
    names, W = write_live_link_csv(p, n=20, fps=60)
    assert len(names) + len(LIVE_LINK_EXTRA) == 61  # the 61 columns after Timecode, BlendShapeCount
    perf = read_performance(p)
    assert perf.fps == 60 and perf.names == list(arkit.ARKIT_NAMES)
    np.testing.assert_allclose(perf.weights, W, atol=1e-6)
    np.testing.assert_allclose(np.diff(perf.times), 1 / 60, atol=0.02)  # .fff sub-frames move keys a little
    assert perf.times[0] == 0


def test_malformed_performances(tmp_path):
    p = tmp_path / "bad.csv"
    write_live_link_csv(p, n=3)
    text = p.read_text().splitlines()
    bad_tc = text[:2] + ["14:23:xx:01.000" + text[2][text[2].index(","):]]
    p.write_text("\n".join(bad_tc))
    with pytest.raises(InputError, match="row 3: timecode '14:23:xx:01.000' is not HH:MM:SS:FF.fff"):
        read_performance(p)
    back = text[:1] + [text[2], text[1]]
    p.write_text("\n".join(back))
    with pytest.raises(InputError, match="goes back in time"):
        read_performance(p)
    write_live_link_csv(p, n=3, values=np.full((3, 52), 1.5))
    with pytest.warns(UserWarning, match="outside 0..1"):
        assert read_performance(p).weights.max() == 1.0
    write_live_link_csv(p, n=3, drop=("jawOpen", "tongueOut"))
    with pytest.warns(UserWarning, match="2 ARKit blendshapes have no column"):
        perf = read_performance(p)
    assert "jawOpen" not in perf.names
    p.write_text("Timecode,Foo,Bar\n00:00:00:00.000,1,2\n")
    with pytest.raises(InputError, match="no column is an ARKit blendshape"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            read_performance(p)
    p.write_text("jawOpen,eyeBlinkLeft\n0.5,abc\n")
    with pytest.raises(InputError, match="row 2: column 'eyeBlinkLeft' holds 'abc'"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            read_performance(p)


def test_plain_csv_and_json(tmp_path):
    p = tmp_path / "w.csv"
    p.write_text("time,jawOpen,eye_blink_left\n0,0.1,0.2\n0.04,0.3,0.4\n0.08,0.5,0.6\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        perf = read_performance(p)
    assert perf.names == ["jawOpen", "eyeBlinkLeft"] and abs(perf.fps - 25) < 1e-6
    j = tmp_path / "w.json"
    j.write_text(json.dumps({"fps": 24, "frames": [{"jawOpen": 0.2}, {"jawOpen": 0.9, "mouthSmileLeft": 0.1}]}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        perf = read_performance(j)
    assert perf.fps == 24
    np.testing.assert_allclose(perf.for_shapes(["mouthSmileLeft", "jawOpen"]), [[0.0, 0.2], [0.1, 0.9]], atol=1e-6)


def test_retarget_writes_an_animated_glb_and_gif(tmp_path, demo):
    s, t, gt = demo
    run = tmp_path / "run"
    run.mkdir()
    write_character_glb(run / "stylized_demo.glb", t, gt)
    csvp = tmp_path / "take.csv"
    write_live_link_csv(csvp, n=30, fps=30)
    main([str(run), str(csvp), "--out", str(tmp_path / "anim.glb")])
    g = read_gltf(tmp_path / "anim.glb")
    perf = read_performance(csvp)
    assert g.weights.shape == (30, len(gt))
    np.testing.assert_allclose(g.weights, perf.for_shapes(g.target_names), atol=1e-6)
    np.testing.assert_allclose(g.weights_times, perf.times, atol=1e-6)
    from PIL import Image

    gif = Image.open(tmp_path / "anim.gif")
    assert gif.n_frames == 15 and gif.size == (192, 192)
