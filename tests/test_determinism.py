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
            "latent": ["experiment=smoke"]}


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
