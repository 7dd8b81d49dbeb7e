"""What a user meets at the command line when something is wrong: the real command in a subprocess.

- a malformed input: one line naming the file (``blendforge: error: FILE: problem``), exit status 2,
  no traceback, no run folder, no MLflow run left RUNNING -- alone and as a job of a sweep, whose
  other jobs finish and whose summary row says why;
- Ctrl-C or SIGTERM mid-run: exit status 130, no run folder, the MLflow run KILLED, the next run works;
- ``blendforge`` commands: the same one-line errors;
- sweeps over characters: one run folder per character and one row per job, under the basic,
  joblib and ray launchers and ``blendforge batch``.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pygltflib
import pytest

from conftest import REPO
from framework.io import save_character_folder, write_character_glb, write_obj
from test_pipeline import run_cli


@pytest.fixture(scope="module")
def good_target(tmp_path_factory, demo):
    _, t, _ = demo
    return save_character_folder(t, tmp_path_factory.mktemp("good") / "hero")


def _copy(good, root, name):
    d = root / name
    shutil.copytree(good, d)
    return d


def malformed_corpus(good, root, demo_target):
    """name -> (path, the file the message must name): each broken the way exporters break."""
    t = demo_target
    cases = {}
    d = _copy(good, root, "face_past_end")
    text = (d / "neutral.obj").read_text().replace("\nf ", f"\nf 1 2 {t.n_vertices + 9}\nf ", 1)
    (d / "neutral.obj").write_text(text)
    cases["face_past_end"] = (d, d / "neutral.obj")
    d = _copy(good, root, "nan_vertex")
    (d / "neutral.obj").write_text((d / "neutral.obj").read_text().replace("\nv ", "\nv nan 0 0\nv ", 1))
    cases["nan_vertex"] = (d, d / "neutral.obj")
    d = _copy(good, root, "empty_neutral")
    (d / "neutral.obj").write_text("")
    cases["empty_neutral"] = (d, d / "neutral.obj")
    d = _copy(good, root, "short_shape")
    (d / "blendshapes").mkdir()
    write_obj(d / "blendshapes" / "jawOpen.obj", t.neutral[:-5], t.polygons[:3])
    cases["short_shape"] = (d, d / "blendshapes" / "jawOpen.obj")
    d = _copy(good, root, "duplicate_names")
    (d / "blendshapes").mkdir()
    for n in ("jawOpen", "JawOpen"):
        write_obj(d / "blendshapes" / f"{n}.obj", t.neutral, t.polygons)
    cases["duplicate_names"] = (d, d / "blendshapes")
    d = _copy(good, root, "animation_inf")
    a = np.repeat(t.neutral[None], 3, 0)
    a[1, 4, 2] = np.inf
    np.savez(d / "animation.npz", frames=a)
    cases["animation_inf"] = (d, d)
    d = _copy(good, root, "animation_not_npz")
    (d / "animation.npz").write_bytes(b"PK\x03\x04 not really")
    cases["animation_not_npz"] = (d, d / "animation.npz")
    d = _copy(good, root, "landmarks_not_json")
    (d / "landmarks.json").write_text("{vertices: [1, 2")
    cases["landmarks_not_json"] = (d, d / "landmarks.json")
    d = _copy(good, root, "landmark_out_of_range")
    (d / "landmarks.json").write_text(json.dumps(list(range(t.n_vertices, t.n_vertices + 68))))
    cases["landmark_out_of_range"] = (d, d / "landmarks.json")
    d = _copy(good, root, "no_faces")
    (d / "neutral.obj").write_text("".join(l for l in (d / "neutral.obj").read_text().splitlines(True)
                                           if not l.startswith("f ")))
    cases["no_faces"] = (d, d / "neutral.obj")
    cases["missing"] = (root / "nowhere", root / "nowhere")
    glb = root / "glb"
    glb.mkdir()
    write_character_glb(glb / "whole.glb", t, {})
    b = (glb / "whole.glb").read_bytes()
    (glb / "truncated.glb").write_bytes(b[: len(b) // 3])
    cases["truncated_glb"] = (glb / "truncated.glb", glb / "truncated.glb")
    g = pygltflib.GLTF2.load_binary(str(glb / "whole.glb"))
    g.extensionsUsed = g.extensionsRequired = ["KHR_draco_mesh_compression"]
    g.meshes[0].primitives[0].extensions = {"KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": 0}}}
    g.save_binary(str(glb / "draco.glb"))                      # its "Draco stream" is the plain positions
    cases["draco_glb"] = (glb / "draco.glb", glb / "draco.glb")
    g = pygltflib.GLTF2.load_binary(str(glb / "whole.glb"))
    g.accessors[g.meshes[0].primitives[0].attributes.POSITION].bufferView = None  # read as zeros
    g.save_binary(str(glb / "no_positions.glb"))
    cases["positions_at_one_point"] = (glb / "no_positions.glb", glb / "no_positions.glb")
    (glb / "garbage.npz").write_bytes(b"\x00\x01 not an archive")
    cases["garbage_npz"] = (glb / "garbage.npz", glb / "garbage.npz")
    return cases


@pytest.mark.slow
def test_malformed_inputs_end_in_one_line_each_and_the_sweep_goes_on(good_target, demo, tmp_path):
    cases = malformed_corpus(good_target, tmp_path / "in", demo[1])
    out, db = tmp_path / "out", tmp_path / "mlruns.db"
    targets = [good_target] + [p for p, _ in cases.values()]
    p = run_cli("-m", "target.path=" + ",".join(str(t) for t in targets), f"output_dir={out}", "backend=wrap",
                "tracking=mlflow", f"tracking.uri=sqlite:///{db}", f"tracking.artifact_location={tmp_path / 'art'}",
                check=False)
    assert p.returncode == 2, p.stderr[-3000:]
    assert "Traceback" not in p.stderr and "HYDRA_FULL_ERROR" not in p.stderr
    errors = [l for l in p.stderr.splitlines() if l.startswith("blendforge: error:")]
    assert len(errors) == len(cases)
    for name, (path, named) in cases.items():
        assert [e for e in errors if str(named) in e], (name, errors)
    # the good character ran; no run folder for any broken one
    assert sorted(d.name for d in out.iterdir() if d.is_dir()) == ["hero"]
    assert (out / "hero" / "hero.glb").exists()
    rows = json.loads((out / "sweep_summary.json").read_text())
    assert len(rows) == len(targets) and sum(r["status"] == "ok" for r in rows) == 1
    assert all(r["status"] == "input" and r["error"] for r in rows if r["target"] != str(good_target))
    md = (out / "sweep_summary.md").read_text()
    assert md.count("| failed: ") == len(cases) and "no such file or folder" in md
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=f"sqlite:///{db}")
    runs = client.search_runs([e.experiment_id for e in client.search_experiments()])
    assert [r.info.status for r in runs] == ["FINISHED"]  # the good one; the others never started one


@pytest.mark.slow
def test_a_single_run_with_a_bad_input_prints_one_line(good_target, demo, tmp_path):
    cases = malformed_corpus(good_target, tmp_path / "in", demo[1])
    chosen = ["truncated_glb", "garbage_npz", "landmarks_not_json", "duplicate_names"]
    procs = {n: subprocess.Popen([sys.executable, str(REPO / "run.py"), f"target.path={cases[n][0]}",
                                  f"output_dir={tmp_path / n}", "tracking=none"], cwd=REPO, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE) for n in chosen}
    for n, pr in procs.items():
        _, err = pr.communicate(timeout=600)
        assert pr.returncode == 2, (n, err[-2000:])
        last = err.strip().splitlines()[-1]
        assert last.startswith(f"blendforge: error: {cases[n][1]}") and "Traceback" not in err, (n, err[-2000:])
        assert not (tmp_path / n).exists()


def test_ground_truth_in_other_units_is_one_line_not_a_score_of_one(good_target, demo, tmp_path):
    """A truth folder written in centimetres for a target in metres (or another mesh's vertex order)
    would score every shape at about 1 and say nothing: the run stops before any work, naming the
    folder and how far off its shapes lie, and a truth on the neutral still scores."""
    _, t, gt = demo
    truth = tmp_path / "truth_cm"
    truth.mkdir()
    for n, x in list(gt.items())[:5]:
        write_obj(truth / f"{n}.obj", 100.0 * x, t.polygons)
    p = subprocess.run([sys.executable, str(REPO / "run.py"), f"target.path={good_target}",
                        f"target.groundtruth={truth}", f"output_dir={tmp_path / 'out'}", "backend=wrap",
                        "tracking=none"], cwd=REPO, text=True, capture_output=True, timeout=600)
    assert p.returncode == 2, p.stderr[-2000:]
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith(f"blendforge: error: {truth}: these shapes do not sit on the target's neutral")
    assert "(other units?)" in last and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()
    from framework.io import load_shapes

    ok = tmp_path / "truth_m"
    ok.mkdir()
    for n, x in list(gt.items())[:5]:
        write_obj(ok / f"{n}.obj", x, t.polygons)
    assert len(load_shapes(ok, t)) == 5


@pytest.mark.parametrize("setting, named, says", [
    ("backend=hybrid backend.shares=[0.5,2]", "backend=hybrid", "shares must be values in [0, 1]"),
    ("backend=blend backend.latent_weight=2", "backend=blend", "latent_weight must lie in [0, 1]"),
    ("backend.latent_min_scale=1.5", "backend=blend", "latent_min_scale must lie in [0, 1]"),
    ("+backend.rig.calibrat=0.9", "backend=blend",
     "backend.rig holds the rig_regions member's settings: backend 'rig_regions' does not take calibrat"),
    ("backend=rig_regions backend.init=wrp", "backend=rig_regions",
     "backend.init: unknown backend 'wrp'; known: blend, deformation_transfer"),
    ("backend=latent miner=transfer miner.backend=wrp", "miner=transfer", "miner.backend: unknown backend 'wrp'"),
    ("landmarks=maybe", "landmarks", "must be one of 'auto', 'fill', 'off', got 'maybe'"),
    ("parts=none", "parts", "must be 'auto' or 'off', got 'none'"),
    ("symmetry=yes", "symmetry", "must be 'auto' or 'off', got 'yes'"),
    ("head_motion=stabilize", "head_motion", "must be 'auto' or 'keep', got 'stabilize'"),
    ("glitches=skip", "glitches", "must be 'drop' or 'keep', got 'skip'"),
    # overrides Hydra cannot apply: checked before Hydra runs the job, the only line on stderr
    ("backend=rig_region", "backend=rig_region", "no such backend (did you mean rig_regions?); choose one of blend, "),
    ("backend=rig_regions backend.calibrat=0.9", "backend.calibrat=0.9",
     "no such setting (did you mean calibrate?); backend=rig_regions takes "),
    ("extractor=vea", "extractor=vea", "no such extractor (did you mean vae?); choose one of pca, vae")])
def test_a_setting_a_backend_or_hydra_refuses_is_one_line_not_a_traceback(tmp_path, setting, named, says):
    p = run_cli(*setting.split(), f"output_dir={tmp_path / 'out'}", "tracking=none", check=False)
    assert p.returncode == 2, p.stderr[-2000:]
    lines = p.stderr.strip().splitlines()
    assert lines[-1].startswith(f"blendforge: error: {named}:") and says in lines[-1], p.stderr[-2000:]
    assert "Traceback" not in p.stderr and not (tmp_path / "out").exists()
    if says.startswith(("no such", "Value", "a comma")):  # said before the job: nothing else on stderr
        assert [ln for ln in lines if not ln.startswith("blendforge: extractor/")] == lines[-1:], p.stderr


@pytest.mark.parametrize("setting, says", [
    ("backend.calibrate=0.9", "backend.calibrate=0.9: no such setting; backend=blend takes latent_weight"),
    ("backend.rig.size_trust=false", "backend.rig.size_trust=false: no such setting; backend.rig is empty until the "
                                     "run (a member's settings, each added with +)"),
    ("backend=rig_regions backend.calibrate=abc",
     "backend.calibrate=abc: Value 'abc' of type 'str' could not be converted to Float"),
    ("backend=wrap,rig_regions", "backend=wrap,rig_regions: a comma makes it a sweep: add --multirun"),
    ("output_dir", "command line: Error parsing override 'output_dir'; missing EQUAL")])
def test_run_pys_check_of_the_overrides_says_each_in_one_line(capsys, setting, says):
    """The check run.py makes before Hydra runs the job (the command line's cases are above)."""
    from framework.pipeline import check_overrides

    with pytest.raises(SystemExit) as e:
        check_overrides(setting.split())
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith(f"blendforge: error: {says}") and err.count("\n") == 1, err
    check_overrides(["+backend.rig.size_trust=false", "hydra/launcher=joblib", "hydra.run.dir=x"])  # these apply


def test_hydra_flags_and_full_errors_still_reach_hydra(tmp_path):
    p = run_cli("backend=rig_regions", "--cfg", "job", check=False)  # Hydra prints the composed job config
    assert p.returncode == 0 and "_name_: rig_regions" in p.stdout, p.stderr[-2000:]
    p = subprocess.run([sys.executable, str(REPO / "run.py"), "backend=rig_region", f"output_dir={tmp_path}"],
                       cwd=REPO, capture_output=True, text=True, timeout=300, env={**os.environ, "HYDRA_FULL_ERROR": "1"})
    assert p.returncode == 1 and "Traceback" in p.stderr and "MissingConfigException" in p.stderr


def test_generate_raises_an_input_error_for_an_override_hydra_cannot_apply(tmp_path):
    from framework.errors import InputError
    from framework.pipeline import generate

    with pytest.raises(InputError, match=r"^backend\.calibrat=0\.9: no such setting \(did you mean calibrate\?\)"):
        generate("backend.calibrat=0.9", output_dir=tmp_path / "out", backend="rig_regions")
    assert not (tmp_path / "out").exists()


def test_blendforge_commands_end_input_errors_in_one_line(tmp_path):
    chars = tmp_path / "chars" / "hero"
    chars.mkdir(parents=True)
    (chars / "neutral.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    for args, named in ((["retarget", str(tmp_path / "nowhere"), "take.csv"], tmp_path / "nowhere"),
                        (["view", str(tmp_path)], tmp_path),
                        (["batch", str(tmp_path), "--output", str(tmp_path / "o")], tmp_path),
                        (["batch", str(chars.parent), "--output", str(tmp_path / "o"), "backend=rig_region"],
                         "backend=rig_region: no such backend (did you mean rig_regions?)")):
        p = subprocess.run([sys.executable, "-m", "framework.cli", *args], cwd=REPO, capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == 2 and p.stderr.strip().splitlines() == [p.stderr.strip()], p.stderr
        assert p.stderr.startswith(f"blendforge: error: {named}") and "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "framework.cli", "view", str(tmp_path), "--debug"], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode != 0 and "Traceback" in p.stderr


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_run_leaves_nothing_and_a_killed_mlflow_run(tmp_path, sig):
    out, db = tmp_path / "out", tmp_path / "mlruns.db"
    args = [f"output_dir={out}", "tracking=mlflow", f"tracking.uri=sqlite:///{db}",
            f"tracking.artifact_location={tmp_path / 'art'}"]
    # a shell's background job (CI started with `&`) ignores SIGINT, and a child inherits that:
    # the run gets SIGINT's default disposition back, as in a terminal
    pr = subprocess.Popen([sys.executable, str(REPO / "run.py"), "backend=rig_regions", *args], cwd=REPO,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    for line in pr.stdout:  # wait until the transfer has started (the tracked run is open)
        if line.startswith("blendforge: rig_regions:"):
            break
    time.sleep(1.0)
    pr.send_signal(sig)
    _, err = pr.communicate(timeout=300)
    assert pr.returncode == 130, err[-2000:]
    assert "interrupted: nothing written" in err and not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=f"sqlite:///{db}")
    exps = [e.experiment_id for e in client.search_experiments()]
    assert [r.info.status for r in client.search_runs(exps)] == ["KILLED"]
    p = run_cli("backend=wrap", *args)  # the next run works
    assert (out / "metrics.json").exists() and p.returncode == 0
    assert sorted(r.info.status for r in client.search_runs(exps)) == ["FINISHED", "KILLED"]


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_runs_orphaned_by_sigkill_are_cleaned_up_by_the_next_run(tmp_path):
    """SIGKILL cannot be caught: the next run marks the dead process's RUNNING MLflow run KILLED and
    removes its temporary run folder; a live process's are left alone."""
    import socket

    import mlflow

    from framework.io import atomic_folder
    from framework.tracking import MLflowTracker

    uri = f"sqlite:///{tmp_path / 'mlruns.db'}"
    tr = MLflowTracker(uri=uri, experiment="e", artifact_location=str(tmp_path / "art"))
    with tr.start("first", {}):
        pass
    client = mlflow.tracking.MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name("e").experiment_id
    dead, alive = _dead_pid(), os.getpid()
    orphans = {pid: client.create_run(exp, tags={"blendforge.host": socket.gethostname(),
                                                 "blendforge.pid": str(pid)}).info.run_id for pid in (dead, alive)}
    with tr.start("next", {}):
        pass
    assert client.get_run(orphans[dead]).info.status == "KILLED"
    assert client.get_run(orphans[alive]).info.status == "RUNNING"
    stale, live = tmp_path / f".out.{dead}.abc", tmp_path / f".out.{alive}.abc"
    stale.mkdir()
    live.mkdir()
    with atomic_folder(tmp_path / "out") as tmp:
        (tmp / "a").write_text("1")
    assert not stale.exists() and live.exists() and (tmp_path / "out" / "a").exists()
    # a failed block removes the folders it made for the run folder, and only those
    with pytest.raises(RuntimeError):
        with atomic_folder(tmp_path / "new" / "deeper" / "out"):
            raise RuntimeError("boom")
    assert not (tmp_path / "new").exists()


@pytest.mark.slow
def test_batch_writes_one_run_folder_per_character(good_target, demo, tmp_path):
    chars = tmp_path / "characters"
    chars.mkdir()
    shutil.copytree(good_target, chars / "hero, v2")           # a comma and a space in the name
    write_character_glb(chars / "villain.glb", demo[1], {})
    (chars / "broken").mkdir()
    (chars / "broken" / "neutral.obj").write_text("v 0 0 0\n")  # vertices, no faces
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "framework.cli", "batch", str(chars), "--output", str(out),
                        "backend=wrap", "tracking=none", "hydra/launcher=joblib"], cwd=REPO,
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 2, p.stderr[-3000:]
    assert "3 characters" in p.stdout
    assert sorted(d.name for d in out.iterdir() if d.is_dir()) == ["hero,_v2", "villain"]
    assert (out / "villain" / "villain.glb").exists() and (out / "hero,_v2" / "metrics.json").exists()
    rows = json.loads((out / "sweep_summary.json").read_text())
    assert sorted((r["target"].split("/")[-1], r["status"]) for r in rows) == [
        ("broken", "input"), ("hero, v2", "ok"), ("villain.glb", "ok")]
    assert "the file has vertices but no faces" in (out / "sweep_summary.md").read_text()


@pytest.mark.slow
def test_a_ray_sweep_over_characters(good_target, demo, tmp_path):
    """``hydra/launcher=ray`` on a local Ray instance: three run folders, a three-row summary; two
    characters both called 'target' get their parent folder's name in front."""
    a, b = tmp_path / "a" / "target", tmp_path / "b" / "target"
    shutil.copytree(good_target, a)
    shutil.copytree(good_target, b)
    c = tmp_path / "villain.glb"
    write_character_glb(c, demo[1], {})
    out = tmp_path / "out"
    p = run_cli("-m", f"target.path={a},{b},{c}", "hydra/launcher=ray", f"output_dir={out}", "backend=wrap",
                "tracking=none")
    assert sorted(d.name for d in out.iterdir() if d.is_dir()) == ["a_target", "b_target", "villain"]
    for d in ("a_target", "b_target", "villain"):
        assert (out / d / "metrics.json").exists()
    rows = [l for l in (out / "sweep_summary.md").read_text().splitlines() if "| wrap | ok |" in l]
    assert len(rows) == 3, p.stdout[-2000:]


def test_character_names_are_unique_and_readable():
    from framework.sweep import character_names

    assert character_names(["/x/hero", "/y/villain.glb"]) == {"/x/hero": "hero", "/y/villain.glb": "villain"}
    assert character_names(["/x/a/target", "/x/b/target"]) == {"/x/a/target": "a_target", "/x/b/target": "b_target"}
    assert character_names(["/p/q r,s"]) == {"/p/q r,s": "q_r,s"}


def test_a_latent_run_that_would_not_fit_memory_says_so_before_training(tmp_path):
    out = tmp_path / "out"
    p = run_cli("backend=latent", "backend.max_memory_gb=0.05", f"output_dir={out}", "tracking=none", check=False)
    assert p.returncode == 2, p.stderr[-2000:]
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("blendforge: error: backend=latent would take about")
    assert "backend.max_memory_gb allows 51 MB" in last and "backend.n_frames=" in last
    assert "Traceback" not in p.stderr and "epoch" not in p.stderr and not out.exists()  # no training began


def test_a_collapsed_latent_space_is_an_error_not_shapes_that_barely_move(tmp_path):
    out = tmp_path / "out"
    p = run_cli("extractor=vae", "converter=mlp", "experiment=smoke", "backend.collapse=0.01",
                f"output_dir={out}", "tracking=none", check=False)
    last = p.stderr.strip().splitlines()[-1]
    assert p.returncode == 2, p.stderr[-2000:]
    assert last.startswith("blendforge: error: backend=latent: the target's VAEExtractor collapsed to the neutral"), last
    assert "Traceback" not in p.stderr and not out.exists()
