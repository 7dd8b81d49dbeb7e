"""The preview page in headless Chromium: moving a slider changes the rendered target."""
import shutil
from pathlib import Path

import numpy as np
import pytest

from framework.viewer import THREE

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = [
    pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (bash .ci/setup installs it)"),
    pytest.mark.skipif(not (THREE / "build" / "three.module.js").exists(),
                       reason="needs three.js from npm (bash .ci/setup runs npm install)"),
]
ARGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--no-first-run", "--disable-quic"]
ARTIFACTS = Path(__file__).resolve().parent.parent / "outputs" / "test_artifacts"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, demo):
    from framework.run_folder import write_outputs

    s, t, gt = demo
    d = tmp_path_factory.mktemp("run")
    write_outputs(d, t, {n: gt[n] for n in ["jawOpen", "eyeBlinkLeft", "eyeBlinkRight", "mouthSmileLeft"]})
    (d / "metrics.json").write_text('{"backend": "test", "source": "s", "target": "t", '
                                    '"per_shape": {"jawOpen": {"rel": 0.25}}}')
    return d


def _image(page):
    from io import BytesIO

    from PIL import Image

    return np.asarray(Image.open(BytesIO(page.screenshot())).convert("L"), np.float32)


def test_slider_changes_the_rendered_target(run_dir):
    from playwright.sync_api import sync_playwright

    from framework.viewer import ViewerServer

    with ViewerServer(run_dir) as srv, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1100, "height": 640})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(srv.url)
        page.wait_for_function("window.blendforgeReady === true", timeout=60000)
        assert not errors, errors
        assert page.locator("input[type=range]").count() == 4
        assert "0.25" in page.locator(".row", has_text="jawOpen").inner_text()
        before = _image(page)
        page.locator("#w-jawOpen").focus()
        page.keyboard.press("End")                       # the user drags the slider to 1
        assert page.locator("#w-jawOpen").input_value() == "1"
        after = _image(page)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "viewer_jawOpen.png"))
        view = slice(None), slice(340, None)           # the 3D view, right of the slider panel
        changed = np.abs(after[view] - before[view]) > 10
        assert changed.mean() > 0.002, f"only {changed.mean():.4%} of the view changed"
        # mirror: moving eyeBlinkLeft moves eyeBlinkRight's slider too
        page.locator("#mirror").check()
        page.locator("#w-eyeBlinkLeft").focus()
        page.keyboard.press("End")
        assert page.locator("#w-eyeBlinkRight").input_value() == "1"
        browser.close()
