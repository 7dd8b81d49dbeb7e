"""A separate package registers a backend through the entry point; run.py uses it unchanged."""
import subprocess
import sys

import pytest

from conftest import REPO

PLUGIN = REPO / "examples" / "third_party_plugin"


@pytest.fixture(scope="module")
def installed_plugin(tmp_path_factory):
    """The example plugin pip-installed into a folder of its own, and the environment whose
    PYTHONPATH has it: the suite's virtual environment is not changed (a run beside the suite, in
    the same environment, would meet an entry point it cannot import). It is built from a copy, so
    that the build leaves nothing in the repository."""
    import os

    import shutil

    where, src = tmp_path_factory.mktemp("site"), tmp_path_factory.mktemp("plugin") / "src"
    shutil.copytree(PLUGIN, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    r = subprocess.run(pip + ["install", "--no-deps", "--no-build-isolation", "--target", str(where), str(src)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert list(where.glob("blendforge_nearest-*.dist-info")), "the plugin's entry point was not installed"
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(where), os.environ.get("PYTHONPATH")]))}


@pytest.mark.slow
def test_third_party_backend_runs_from_the_cli(installed_plugin, tmp_path):
    p = subprocess.run([sys.executable, str(REPO / "run.py"), "backend=nearest_vertex", "backend.k=3",
                        f"output_dir={tmp_path / 'o'}", "tracking=none"], cwd=REPO, capture_output=True,
                       text=True, timeout=600, env=installed_plugin)
    assert p.returncode == 0, p.stderr
    assert "nearest_vertex" in p.stdout and (tmp_path / "o" / "metrics.json").exists()


@pytest.mark.slow
def test_third_party_backend_passes_the_shipped_contract(installed_plugin):
    code = ("from framework.registry import load_plugins, create\n"
            "from framework.testing import check_backend, demo_pair\n"
            "load_plugins()\n"
            "check_backend(lambda: create('backend', 'nearest_vertex'), *demo_pair(max_shapes=5))\n"
            "print('contract ok')\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=600,
                       env=installed_plugin)
    assert p.returncode == 0 and "contract ok" in p.stdout, p.stderr
