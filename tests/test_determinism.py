"""The same inputs, config and seed give the same files on every backend; another seed says what it
changed (``metrics.json``: ``seed`` and ``seeded``, the plugins the seed reached)."""
from __future__ import annotations

import filecmp
import json
import shutil

import pytest

from conftest import REPO

#: written anew by every run: seconds and memory, and the page that shows them
TIMED = {"timings.json", "memory.json", "report.html"}
BACKENDS = {"wrap": [], "deformation_transfer": [], "rig_dictionary": [], "rig_regions": [],
            "latent": ["experiment=smoke", "cache_dir=off"]}   # off: training itself is what is compared


def _run(backend, out, *extra):
    from hydra import compose, initialize_config_dir

    from framework.pipeline import run
    from framework.registry import load_plugins

    load_plugins()  # registers every plugin's config before Hydra composes
    with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
        cfg = compose("config", overrides=[f"backend={backend}", "tracking=none", f"output_dir={out}",
                                           *BACKENDS[backend], *extra])
    run(cfg)
    return {str(p.relative_to(out)): p for p in sorted(out.rglob("*")) if p.is_file()}


@pytest.mark.slow
@pytest.mark.parametrize("backend", list(BACKENDS))
def test_same_seed_same_files_another_seed_says_what_changed(backend, tmp_path):
    out = tmp_path / "out"
    first = {n: shutil.copy(p, tmp_path / n.replace("/", "__")) for n, p in _run(backend, out).items()}
    second = _run(backend, out)
    assert set(first) == set(second)
    assert {n for n in first if n.endswith(".obj")} and {n for n in first if n.endswith(".glb")}
    differ = [n for n in second if n not in TIMED and not filecmp.cmp(first[n], second[n], shallow=False)]
    assert differ == []
    other = _run(backend, tmp_path / "seed1", "seed=1")
    m0 = json.loads((out / "metrics.json").read_text())
    m1 = json.loads((tmp_path / "seed1" / "metrics.json").read_text())
    assert m0["seed"] is None and m1["seed"] == 1
    changed = [n for n in second if n.startswith("blendshapes/")
               and not filecmp.cmp(second[n], other[n], shallow=False)]
    if backend in ("wrap", "deformation_transfer"):  # nothing random in them: the seed reaches nothing
        assert m1["seeded"] == [] and changed == []
    else:  # frames sampled (and, for latent, weights initialised) from the seed
        assert "backend.seed" in m1["seeded"] and changed
    if backend == "latent":
        assert {"extractor.seed", "converter.seed"} <= set(m1["seeded"])


@pytest.mark.slow
def test_a_rerun_takes_the_cached_latent_spaces_and_writes_the_same_files(tmp_path, capsys):
    """The learned pipeline's second run on the same pair fits neither latent space again (the
    extractor's cached fit, ``cache_dir``), nor transfers the pairs' 600 frames, nor trains the
    converter: the same shapes, bit for bit, and it says so."""
    cache = f"cache_dir={tmp_path / 'cache'}"
    first = _run("latent", tmp_path / "a", cache)
    assert "cached fit" not in capsys.readouterr().out
    second = _run("latent", tmp_path / "b", cache)
    said = capsys.readouterr().out
    assert "the source's latent space (VAEExtractor" in said and "the target's latent space (VAEExtractor" in said
    shapes = [n for n in first if n.startswith("blendshapes/")]
    assert shapes and all(filecmp.cmp(first[n], second[n], shallow=False) for n in shapes)
    rep = [json.loads((tmp_path / d / "metrics.json").read_text())["report"] for d in "ab"]
    assert [(r["extractor/source_from_cache"], r["extractor/target_from_cache"]) for r in rep] == [(False, False), (True, True)]
    # the smoke budget's landmark miner searches (cheap) and keeps nothing; the converter is kept
    assert [(r["miner/from_cache"], r["converter/from_cache"]) for r in rep] == [(False, False), (False, True)]
    assert "the converter (MLPConverter) is the cached one of the same frames, codes and settings" in said
    assert [len(list((tmp_path / "cache").glob(f"{k}-*.npz"))) for k in ("extractor", "miner", "converter")] == [2, 0, 1]
