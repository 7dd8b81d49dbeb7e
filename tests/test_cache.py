"""``blendforge cache``: what the cache folder keeps, by kind, and deleting it."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from conftest import REPO
from framework.cache import Cache


def _cache_cli(*args, env_dir=None):
    env = {**os.environ, **({"BLENDFORGE_CACHE": str(env_dir)} if env_dir else {})}
    return subprocess.run([sys.executable, "-m", "framework.cli", "cache", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=300, env=env)


def test_blendforge_cache_lists_entries_by_kind_and_clears_the_kinds_named(tmp_path):
    folder = tmp_path / "c"
    cache = Cache(folder)
    for i in range(3):
        cache.put(f"extractor-{i:032x}", compress=False, w=np.zeros(2**18, np.float32))   # 1 MiB each
    cache.put("registration-" + "a" * 32, x=np.arange(10))
    cache.put("render-" + "b" * 32, images=np.zeros((2, 4, 4), np.uint8))
    (folder / "blender").mkdir()
    (folder / "blender" / "hero.glb").write_bytes(b"0" * 1000)

    p = _cache_cli(env_dir=folder)          # the folder from $BLENDFORGE_CACHE, as a run finds it
    assert p.returncode == 0, p.stderr
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ")[1:3] for line in p.stdout.splitlines()
            if line.startswith("| ") and "---" not in line and not line.startswith("| kind")}
    assert rows["extractor"][0] == "3" and abs(float(rows["extractor"][1]) - 3.0) < 0.01
    assert rows["registration"][0] == rows["render"][0] == rows["blender"][0] == "1" and rows["all"][0] == "6"
    assert p.stdout.splitlines()[3].startswith("| extractor")          # the largest kind first

    p = _cache_cli("--dir", str(folder), "--clear", "extractor", "blender")
    assert p.returncode == 0 and "deleted 4 entries (3.0 MB)" in p.stdout, p.stdout
    assert sorted(q.name.split("-")[0] for q in folder.glob("*.npz")) == ["registration", "render"]
    assert not (folder / "blender" / "hero.glb").exists()

    p = _cache_cli("--dir", str(folder), "--clear", "extractors")
    assert p.returncode == 2 and p.stderr.strip() == (
        "blendforge: error: cache --clear extractors: no such kind of entry; choose among extractor, miner, "
        "converter, registration, render, emotion, blendshapes, blender")
    assert len(list(folder.glob("*.npz"))) == 2                        # nothing deleted by a bad kind

    p = _cache_cli("--dir", str(folder), "--clear")
    assert p.returncode == 0 and "deleted 2 entries" in p.stdout and p.stdout.rstrip().endswith(": empty")
    assert list(folder.glob("*.npz")) == []
    p = _cache_cli("--dir", str(tmp_path / "never"))
    assert p.returncode == 0 and p.stdout.strip() == f"{tmp_path / 'never'}: empty"
