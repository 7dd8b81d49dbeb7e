"""The CLI exactly as users run it, on folders, with scoring, tracking, sweeps and failures."""
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO
from framework.io import atomic_folder, load_character, read_obj, save_character_folder, write_obj


def run_cli(*args, cwd=REPO, check=True):
    p = subprocess.run([sys.executable, str(REPO / "run.py"), *args], cwd=cwd, capture_output=True,
                       text=True, timeout=900)
    if check and p.returncode != 0:
        raise AssertionError(f"run.py {' '.join(args)} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return p


@pytest.fixture(scope="module")
def pair_folders(tmp_path_factory, demo):
    s, t, gt = demo
    root = tmp_path_factory.mktemp("pair")
    save_character_folder(s, root / "source")
    save_character_folder(t, root / "target")
    (root / "truth").mkdir()
    for n, x in gt.items():
        write_obj(root / "truth" / f"{n}.obj", x, t.polygons)
    return root


@pytest.mark.slow
def test_generate_from_python_is_the_command_lines_run(pair_folders, tmp_path):
    """framework.pipeline.generate: the run.py job from Python, folder for folder the same files
    (a path with a space in it included), the metrics returned; an input error raised, not printed,
    and no run folder; a setting it refuses, the same error as at the command line."""
    import filecmp
    import shutil

    from framework.errors import InputError
    from framework.pipeline import generate

    spaced = tmp_path / "my heads"
    shutil.copytree(pair_folders, spaced)
    m = generate("seed=0", source=spaced / "source",
                 target=spaced / "target", groundtruth=spaced / "truth", output_dir=tmp_path / "py",
                 backend="deformation_transfer")
    run_cli(f"source.path={pair_folders / 'source'}", f"target.path={pair_folders / 'target'}",
            f"target.groundtruth={pair_folders / 'truth'}", f"output_dir={tmp_path / 'cli'}",
            "backend=deformation_transfer", "tracking=none", "seed=0")
    objs = sorted((tmp_path / "cli" / "blendshapes").glob("*.obj"))
    assert len(objs) == 51 and set(m["shapes"]) == {o.stem for o in objs}
    for o in objs:
        assert filecmp.cmp(o, tmp_path / "py" / "blendshapes" / o.name, shallow=False), o.name
    cli = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    assert m["summary"]["all"]["rel_mean"] == pytest.approx(cli["summary"]["all"]["rel_mean"], abs=1e-12)
    assert m["output_dir"] == str(tmp_path / "py") and m["backend"] == "deformation_transfer"
    with pytest.raises(InputError, match="nowhere"):
        generate(target=tmp_path / "nowhere", output_dir=tmp_path / "bad", backend="wrap")
    with pytest.raises(InputError, match="must be 'auto' or 'off'"):
        generate("symmetry=yes", output_dir=tmp_path / "bad", backend="wrap")
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_cli_on_folders_writes_the_run_folder(pair_folders, tmp_path):
    out = tmp_path / "out"
    p = run_cli(f"source.path={pair_folders / 'source'}", f"target.path={pair_folders / 'target'}",
                f"target.groundtruth={pair_folders / 'truth'}", f"output_dir={out}",
                "backend=deformation_transfer", "tracking=none")
    assert "rel_mean" in p.stdout
    t = load_character(pair_folders / "target")
    mapping = json.loads((out / "arkit_mapping.json").read_text())
    names = [e["arkit"] for e in mapping["shapes"]]
    assert len(names) == 51 and mapping["missing"] == ["tongueOut"]
    assert mapping["shapes"][names.index("eyeBlinkLeft")]["live_link_column"] == "EyeBlinkLeft"
    assert mapping["shapes"][names.index("eyeBlinkLeft")]["mirror"] == "eyeBlinkRight"
    assert sorted(f.stem for f in (out / "blendshapes").glob("*.obj")) == sorted(names)
    obj = read_obj(out / "blendshapes" / "jawOpen.obj")
    np.testing.assert_array_equal(obj.polygons, t.polygons)      # target topology and order
    assert np.abs(obj.vertices - t.neutral).max() > 1e-3 * t.diagonal
    glb = load_character(out / "target.glb")
    np.testing.assert_array_equal(glb.neutral, t.neutral)
    assert sorted(glb.blendshapes) == sorted(names)
    np.testing.assert_allclose(glb.blendshapes["jawOpen"], obj.vertices, atol=1e-5)
    assert [n for n in glb.blendshapes] == sorted(names, key=names.index)
    from framework.io.usd import read_usd_blendshapes

    V, offsets = read_usd_blendshapes(out / "target.usdc")
    np.testing.assert_array_equal(V, t.neutral)
    assert list(offsets) == names
    np.testing.assert_allclose(V + offsets["jawOpen"], obj.vertices, atol=1e-5)
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["per_shape"]) == set(names)
    assert 0 < m["summary"]["all"]["rel_mean"] < 1
    for f in ("grid.png", "report.html", "config.yaml"):
        assert (out / f).stat().st_size > 0


@pytest.mark.slow
def test_mlflow_run_has_per_blendshape_metrics(tmp_path):
    db = tmp_path / "t.db"
    run_cli("backend=wrap", f"output_dir={tmp_path / 'o'}", f"tracking.uri=sqlite:///{db}",
            f"tracking.artifact_location={tmp_path / 'art'}", "tracking.experiment=test")
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=f"sqlite:///{db}")
    exp = client.get_experiment_by_name("test")
    runs = client.search_runs([exp.experiment_id])
    assert len(runs) == 1
    metrics = runs[0].data.metrics
    assert len([k for k in metrics if k.startswith("bs_err/")]) == 51
    assert 0 < metrics["bs_err/jawOpen"] < 2 and "all/rel_mean" in metrics and "time/transfer" in metrics
    assert runs[0].data.params["backend._name_"] == "wrap"
    arts = {a.path for a in client.list_artifacts(runs[0].info.run_id)}
    assert {"grid.png", "stylized_demo.glb", "metrics.json"} <= arts


@pytest.mark.slow
def test_bad_input_fails_clearly_and_writes_nothing(pair_folders, tmp_path):
    bad = tmp_path / "bad"
    import shutil

    shutil.copytree(pair_folders / "target", bad)
    t = load_character(bad)
    (bad / "blendshapes").mkdir(exist_ok=True)
    write_obj(bad / "blendshapes" / "jawOpen.obj", t.neutral[:-3], t.polygons[:10])
    out = tmp_path / "out"
    p = run_cli(f"target.path={bad}", f"output_dir={out}", "tracking=none", check=False)
    assert p.returncode != 0
    assert "jawOpen.obj: has" in p.stderr and "vertices but the neutral has" in p.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.*"))
    # one line naming the file and the problem, exit status 2, no traceback
    assert p.returncode == 2 and "Traceback" not in p.stderr and "HYDRA_FULL_ERROR" not in p.stderr
    assert [l for l in p.stderr.splitlines() if "jawOpen.obj" in l] == [l for l in p.stderr.splitlines()
                                                                        if l.startswith("blendforge: error:")]
    p = run_cli(f"target.path={tmp_path / 'nowhere'}", f"output_dir={out}", "tracking=none", check=False)
    assert p.returncode == 2 and p.stderr.strip().splitlines()[-1] == \
        f"blendforge: error: {tmp_path / 'nowhere'}: no such file or folder"
    assert "Traceback" not in p.stderr and not out.exists()
    p = run_cli(f"target.path={tmp_path / 'nowhere'}", f"output_dir={out}", "tracking=none", "debug=true",
                check=False)
    assert p.returncode != 0 and "Traceback" in p.stderr      # asked for
    p = run_cli("backend=wrp", f"output_dir={out}", "tracking=none", check=False)
    assert p.returncode != 0 and "wrap" in p.stderr


def test_atomic_folder_leaves_nothing_on_failure(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError):
        with atomic_folder(out) as tmp:
            (tmp / "half.obj").write_text("v 0 0 0\n")
            raise RuntimeError("boom")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with atomic_folder(out) as tmp:
        (tmp / "a").write_text("1")
    with pytest.raises(RuntimeError):
        with atomic_folder(out) as tmp:
            raise RuntimeError("second run fails")
    assert (out / "a").read_text() == "1"  # the previous good result survives


@pytest.mark.slow
def test_sweep_prints_a_summary_table(tmp_path):
    p = run_cli("-m", "backend=wrap,deformation_transfer", f"output_dir={tmp_path / 's'}", "tracking=none")
    assert "sweep summary" in p.stdout
    rows = [l for l in p.stdout.splitlines() if l.startswith("| backend=")]
    assert len(rows) == 2
    assert (tmp_path / "s" / "backend=wrap" / "metrics.json").exists()
    assert (tmp_path / "s" / "sweep_summary.md").exists()


def test_every_config_option_composes():
    from hydra import compose, initialize_config_dir

    from framework.registry import available, load_plugins

    load_plugins()
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        for name in available("backend"):
            cfg = compose("config", overrides=[f"backend={name}"])
            assert cfg.backend._name_ == name
        for tr in ("mlflow", "none"):
            assert compose("config", overrides=[f"tracking={tr}"]).tracking._name_ == tr
        for kind in ("features", "extractor", "converter", "miner"):
            for name in available(kind):
                for exp in ("fast", "paper", "smoke"):
                    cfg = compose("config", overrides=[f"{kind}={name}", f"experiment={exp}"])
                    assert cfg[kind]._name_ == name


def test_experiments_set_their_budgets_and_the_command_line_wins():
    from hydra import compose, initialize_config_dir

    from framework.registry import load_plugins

    load_plugins()
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        # run.py adds backend=latent to experiment=paper (test_latent_parts_on_the_command_line_...)
        paper = compose("config", overrides=["experiment=paper", "backend=latent"])
        assert (paper.backend.n_frames, paper.extractor.epochs, paper.extractor.lr) == (4800, 80, 1e-4)
        assert (paper.extractor.lr_step, paper.extractor.lr_gamma, paper.extractor.batch_size) == (10, 0.5, 30)
        assert list(paper.extractor.conv_channels) == [128, 64, 64, 64, 1]
        assert (paper.converter.epochs, paper.converter.lr, paper.converter.lr_gamma) == (50, 1e-4, 0.6)
        assert paper.miner.n_pairs == 900
        assert compose("config").backend._name_ == "blend"  # the default: most accurate measured
        fast = compose("config", overrides=["backend=latent"])
        assert fast.backend._name_ == "latent" and fast.extractor._name_ == "vae"
        assert fast.backend.n_frames < 4800 and fast.extractor.epochs < 80
        mine = compose("config", overrides=["extractor.epochs=3", "experiment=paper", "backend=latent"])
        assert mine.extractor.epochs == 3
        pca = compose("config", overrides=["extractor=pca", "converter=rbf"])
        assert "epochs" not in pca.extractor and pca.converter.kernel == "thin_plate_spline"


@pytest.mark.slow
def test_ablation_sweep_runs_the_four_combinations(tmp_path):
    p = run_cli("-m", "extractor=vae,pca", "converter=mlp,rbf", "experiment=smoke",
                f"output_dir={tmp_path / 'abl'}", "tracking=none")
    # run.py adds backend=latent: extractor= and converter= are the latent pipeline's parts
    rows = [l for l in p.stdout.splitlines() if l.startswith("| backend=latent extractor=")]
    assert len(rows) == 4, p.stdout[-2000:]
    header = next(l for l in p.stdout.splitlines() if l.startswith("| run |"))
    col = [c.strip() for c in header.split("|")].index("rel_mean")
    for r in rows:
        rel = float(r.split("|")[col])
        assert 0 < rel < 5 and "| ok |" in r


def test_latent_parts_on_the_command_line_choose_the_latent_pipeline():
    """``python run.py extractor=vae converter=mlp`` (the design card's command) runs the seed's
    pipeline although the default backend is blend; an explicit backend= always wins."""
    from framework.pipeline import latent_parts_mean_latent as f

    assert f([]) == []
    assert "backend=latent" in f(["extractor=vae", "converter=mlp"])
    assert f(["-m", "extractor=vae,pca", "converter=mlp,rbf"]) == ["-m", "backend=latent", "extractor=vae,pca",
                                                                  "converter=mlp,rbf"]
    assert "backend=latent" in f(["experiment=paper", "device=cuda"])
    assert f(["experiment=fast"]) == ["experiment=fast"]
    assert f(["backend=rig_dictionary", "miner=landmark"]) == ["backend=rig_dictionary", "miner=landmark"]
    assert f(["backend.support=0.2"]) == ["backend.support=0.2"]
    for args, want in ((["extractor=pca", "converter=rbf"], "latent"), ([], "blend")):
        p = run_cli(*args, "--cfg", "job")
        cfg = __import__("yaml").safe_load(p.stdout)
        assert cfg["backend"]["_name_"] == want, (args, p.stdout[:300])


@pytest.mark.slow
def test_optuna_tunes_a_backend_against_the_truth(tmp_path):
    """``objective=all.rel_mean`` makes each job return that number; Optuna minimises it."""
    import yaml

    out = tmp_path / "tune"
    run_cli("-m", "hydra/sweeper=optuna", "hydra.sweeper.n_trials=2", "hydra.sweeper.direction=minimize",
            "backend=wrap", "backend.max_distance=interval(0.02,0.08)", "objective=all.rel_mean",
            f"output_dir={out}", "tracking=none")
    best = yaml.safe_load((out / "optimization_results.yaml").read_text())
    rows = json.loads((out / "sweep_summary.json").read_text())
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows)
    assert best["best_value"] == pytest.approx(min(r["summary"]["all"]["rel_mean"] for r in rows))
    assert 0.02 <= best["best_params"]["backend.max_distance"] <= 0.08
    p = run_cli("objective=all.nope", "backend=wrap", f"output_dir={tmp_path / 'x'}", "tracking=none", check=False)
    assert p.returncode == 2 and "objective=all.nope: no such summary number" in p.stderr


def test_a_run_that_computes_no_dr_features_does_not_import_torch(pair_folders, tmp_path):
    """torch is the learned pipeline's (DR features, VAE, MLP); a classical or rig backend's run
    starts without it (it costs seconds of every start), and the learned one still gets it."""
    code = ("import sys\nfrom framework.pipeline import generate\n"
            "m = generate(source=sys.argv[1], target=sys.argv[2], output_dir=sys.argv[3], backend=sys.argv[4])\n"
            "print(len(m['shapes']), 'torch' in sys.modules)")
    for backend in ("deformation_transfer", "rig_regions"):
        p = subprocess.run([sys.executable, "-c", code, str(pair_folders / "source"), str(pair_folders / "target"),
                            str(tmp_path / backend), backend], cwd=REPO, capture_output=True, text=True, timeout=900)
        assert p.returncode == 0, p.stderr
        assert p.stdout.split()[-2:] == ["51", "False"], (backend, p.stdout[-300:])
    from framework.geometry import DeformationRepresentation  # named lazily, still there
    assert DeformationRepresentation.__module__ == "framework.geometry.dr"


def test_a_source_whose_arkit_names_carry_a_prefix_gives_the_same_shapes(pair_folders, tmp_path):
    """A source exported as ARKit_eyeBlinkLeft.obj ... (or eyeBlinkL.obj ...) is read as the ARKit
    shapes (the prefix said once), and the run writes, under ARKit's own names, the shapes the plain
    names give."""
    import filecmp
    import shutil

    src = tmp_path / "prefixed"
    shutil.copytree(pair_folders / "source", src)
    for p in sorted((src / "blendshapes").glob("*.obj")):
        p.rename(p.with_name("ARKit_" + p.name))
    short = tmp_path / "short"                     # eyeBlinkL.obj: a capital side closing the name
    shutil.copytree(pair_folders / "source", short)
    for p in sorted((short / "blendshapes").glob("*.obj")):
        p.rename(p.with_name(p.name.replace("Left.obj", "L.obj").replace("Right.obj", "R.obj")))
    assert (short / "blendshapes" / "eyeBlinkL.obj").exists()
    common = [f"target.path={pair_folders / 'target'}", "backend=wrap", "tracking=none"]
    plain = run_cli(f"source.path={pair_folders / 'source'}", f"output_dir={tmp_path / 'plain'}", *common)
    pre = run_cli(f"source.path={src}", f"output_dir={tmp_path / 'pre'}", *common)
    run_cli(f"source.path={short}", f"output_dir={tmp_path / 'short_out'}", *common)
    assert "read as ARKit shapes after a prefix of their own: ARKit_browDownLeft as browDownLeft" in pre.stderr
    assert "not ARKit blendshapes" not in pre.stderr and "after a prefix" not in plain.stderr
    names = sorted(p.name for p in (tmp_path / "plain" / "blendshapes").glob("*.obj"))
    assert len(names) == 51 and names == sorted(p.name for p in (tmp_path / "pre" / "blendshapes").glob("*.obj"))
    for other in ("pre", "short_out"):
        assert names == sorted(p.name for p in (tmp_path / other / "blendshapes").glob("*.obj"))
        assert all(filecmp.cmp(tmp_path / "plain" / "blendshapes" / n, tmp_path / other / "blendshapes" / n,
                               shallow=False) for n in names)
