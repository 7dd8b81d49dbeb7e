"""Mirror-consistent shapes for mirror-symmetric heads (framework.symmetry)."""
import json

import numpy as np
import pytest
import trimesh

from conftest import MPFB
from framework import symmetry as S
from framework.io import load_character, save_character_folder, write_obj
from test_pipeline import run_cli


def _ball():
    m = trimesh.creation.icosphere(subdivisions=3)        # its vertices are closed under x -> -x
    return (m.vertices + [0.3, 1.0, -2.0]).astype(np.float32)


def test_a_symmetric_mesh_finds_its_mirror_and_an_asymmetric_one_does_not(demo):
    V = _ball()
    m = S.find_mirror(V)
    assert m.share == 1.0 and m.x0 == pytest.approx(0.3)
    assert np.array_equal(m.partner[m.partner], np.arange(len(V)))           # an involution
    np.testing.assert_allclose(V[m.partner][:, 0], 0.6 - V[:, 0], atol=1e-6)
    bent = V.copy()
    bent[V[:, 0] > 0.5, 2] += 0.05                                            # one side pushed back
    assert S.find_mirror(bent).share < S.MIN_SHARE
    _, t, _ = demo                                                            # an ICT-made stylized head
    assert S.find_mirror(t.neutral).share < 0.5


def test_pairs_become_each_others_mirror_image_and_the_artists_shapes_stay():
    """Left = mean of Left and Right's image, Right = its image (exactly on every vertex with a
    mirror image); a middle shape the mean of itself and its image; a shape the target has stays
    and its partner becomes its image (both sides the target's: both stay); a pair already
    mirror images is unchanged."""
    V = _ball()
    m = S.find_mirror(V)
    rng = np.random.default_rng(0)
    d = {n: rng.normal(size=V.shape) * 0.01 for n in ("eyeBlinkLeft", "eyeBlinkRight", "jawOpen",
                                                       "mouthSmileLeft", "mouthSmileRight")}
    shapes = {n: (V + x).astype(np.float32) for n, x in d.items()}
    out, rep = S.symmetrize(shapes, V, m, keep={"mouthSmileRight"})
    got = {n: out[n].astype(np.float64) - V for n in out}
    np.testing.assert_allclose(got["eyeBlinkLeft"], 0.5 * (d["eyeBlinkLeft"] + m.image(d["eyeBlinkRight"])), atol=1e-6)
    np.testing.assert_allclose(got["eyeBlinkRight"], m.image(got["eyeBlinkLeft"]), atol=1e-6)
    np.testing.assert_allclose(got["jawOpen"], m.image(got["jawOpen"]), atol=1e-6)
    np.testing.assert_allclose(got["jawOpen"], 0.5 * (d["jawOpen"] + m.image(d["jawOpen"])), atol=1e-6)
    assert out["mouthSmileRight"] is shapes["mouthSmileRight"]                 # the artist's smile stays
    np.testing.assert_allclose(got["mouthSmileLeft"], m.image(d["mouthSmileRight"]), atol=1e-6)  # its partner: its image
    assert sorted(rep["changed"]) == ["eyeBlinkLeft", "eyeBlinkRight", "jawOpen", "mouthSmileLeft"] and rep["share"] == 1.0
    assert rep["from_target"] == {"mouthSmileLeft": "mouthSmileRight"}
    said = S.annotate({n: "made" for n in shapes}, {"symmetric": True, **rep})
    assert said["eyeBlinkLeft"] == "made; then mirror-consistent with eyeBlinkRight"
    assert said["jawOpen"] == "made; then mirror-consistent with its own mirror image" and said["mouthSmileRight"] == "made"
    assert said["mouthSmileLeft"] == "the mirror image of the target's own mouthSmileRight"
    again, _ = S.symmetrize(out, V, m, keep={"mouthSmileRight"})
    for n in ("eyeBlinkLeft", "eyeBlinkRight", "jawOpen", "mouthSmileLeft"):
        np.testing.assert_allclose(again[n], out[n], atol=1e-6)
    both, rep2 = S.symmetrize(shapes, V, m, keep={"mouthSmileLeft", "mouthSmileRight"})   # both sides the artist's
    assert both["mouthSmileLeft"] is shapes["mouthSmileLeft"] and rep2["from_target"] == {}
    # vertices without a mirror image keep their own offsets
    m.exact[:10] = False
    part, _ = S.symmetrize(shapes, V, m)
    np.testing.assert_array_equal(part["eyeBlinkLeft"][:10], shapes["eyeBlinkLeft"][:10])


def test_a_bad_symmetry_setting_is_one_line_before_the_work():
    from framework.errors import InputError

    with pytest.raises(InputError, match="symmetry: must be 'auto' or 'off'"):
        S.for_run({"symmetry": "maybe"}, None, {})
    assert S.mode({}) == "auto" and S.mode({"symmetry": "OFF"}) == "off"
    # at the command line: one line, before any work (tests/test_cli_errors.py checks the line)
    p = run_cli("symmetry=maybe", "output_dir=/nonexistent_dir/out", "tracking=none", check=False)
    assert p.returncode == 2 and "blendforge: blend:" not in p.stdout and "VAE" not in p.stderr


@pytest.mark.skipif(not MPFB.exists(), reason=f"needs the MakeHuman head in {MPFB}")
def test_the_symmetric_artist_head_gets_mirror_image_pairs_from_the_command_line(tmp_path):
    """MPFB hm08 (a mirror-symmetric mesh, its artist's shapes mirror images to 1%) as a bare
    target, its shapes as the truth, deformation transfer from the demo source: with
    ``symmetry=auto`` (default) the run says so, every written pair is the other's mirror image,
    and the per-shape mean is lower than with ``symmetry=off`` (on the benchmark's four MPFB
    realistic cases deformation transfer 0.942 -> 0.933, rig_regions 0.803 -> 0.785 on
    mpfb_hm08_vroid)."""
    ch = load_character(MPFB)
    save_character_folder(ch.replace(blendshapes={}, rig={}, animation=None), tmp_path / "target")
    (tmp_path / "truth").mkdir()
    for n, x in ch.blendshapes.items():
        write_obj(tmp_path / "truth" / f"{n}.obj", x, ch.polygons)
    runs = {}
    for mode in ("auto", "off"):
        out = tmp_path / mode
        p = run_cli(f"target.path={tmp_path / 'target'}", f"target.groundtruth={tmp_path / 'truth'}",
                    f"output_dir={out}", "backend=deformation_transfer", "tracking=none", f"symmetry={mode}")
        runs[mode] = (p.stdout, json.loads((out / "metrics.json").read_text()), load_character(out / "target.glb"))
    (log, on, glb), (log_off, off, _) = runs["auto"], runs["off"]
    assert "the target is mirror-symmetric (100.0% of its vertices" in log and "mirror-symmetric" not in log_off
    assert on["symmetry"]["symmetric"] and "symmetry" not in off
    m = S.find_mirror(glb.neutral)
    N = glb.neutral.astype(np.float64)
    scale = max(float(np.abs(x - N).max()) for x in glb.blendshapes.values())
    for a, b in (("eyeBlinkLeft", "eyeBlinkRight"), ("mouthSmileLeft", "mouthSmileRight"), ("jawOpen", "jawOpen")):
        np.testing.assert_allclose(glb.blendshapes[b] - N, m.image(glb.blendshapes[a] - N), atol=1e-5 * scale)
    assert on["summary"]["all"]["rel_mean"] < off["summary"]["all"]["rel_mean"]
    assert on["summary"]["all"]["cos_mean"] > off["summary"]["all"]["cos_mean"]


@pytest.mark.skipif(not MPFB.exists(), reason=f"needs the MakeHuman head in {MPFB}")
def test_the_artists_one_side_gives_the_other_side_its_mirror_image(tmp_path):
    """MPFB hm08 with only its artist's 20 *Left shapes: rig_regions keeps them, and the stage
    makes each missing *Right their mirror image (they were the transfer's, 0.98 mean error with
    symmetry=off), written as such and said so per shape; the artist's own pairs are mirror
    images to 1% on average (5% at most), so the made Right ones score so."""
    ch = load_character(MPFB)
    left = {n: x for n, x in ch.blendshapes.items() if n.endswith("Left")}
    assert len(left) == 20
    save_character_folder(ch.replace(blendshapes=left, rig={}, animation=None), tmp_path / "target")
    (tmp_path / "truth").mkdir()
    for n, x in ch.blendshapes.items():
        write_obj(tmp_path / "truth" / f"{n}.obj", x, ch.polygons)
    out = tmp_path / "out"
    p = run_cli(f"target.path={tmp_path / 'target'}", f"target.groundtruth={tmp_path / 'truth'}",
                f"output_dir={out}", "backend=rig_regions", "tracking=none")
    assert "20 the mirror images of its own shapes (browDownRight from browDownLeft" in p.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    per = metrics["per_shape"]
    right = [n[:-4] + "Right" for n in left]
    assert all(per[n]["rel"] == 0.0 for n in left)                                  # the artist's, as made
    assert np.mean([per[n]["rel"] for n in right]) < 0.02 and max(per[n]["rel"] for n in right) < 0.1
    assert metrics["symmetry"]["from_target"]["eyeBlinkRight"] == "eyeBlinkLeft"
    sources = json.loads((out / "shape_sources.json").read_text())
    assert sources["mouthSmileRight"] == "the mirror image of the target's own mouthSmileLeft"
    glb = load_character(out / "target.glb")
    m = S.find_mirror(glb.neutral)
    N = glb.neutral.astype(np.float64)
    for n in ("eyeBlinkLeft", "mouthSmileLeft", "jawLeft"):
        mirrored = m.image(np.asarray(left[n], np.float64) - N)
        np.testing.assert_allclose(glb.blendshapes[n[:-4] + "Right"] - N, mirrored, atol=1e-5 * np.abs(mirrored).max())
