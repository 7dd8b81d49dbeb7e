"""The six basic emotions made on the demo source and transferred to the demo target, as a picture.

    python examples/emotions.py [--backend rig_dictionary] [--out examples/images/emotions.png]

Same as ``python run.py backend=... expressions=emotions``; the emotions are mixes of the
source's own ARKit shapes (framework/dataset.py EMOTIONS).
"""
import argparse
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from hydra import compose, initialize_config_dir  # noqa: E402

from framework.pipeline import run  # noqa: E402
from framework.registry import load_plugins  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", default="rig_dictionary")
    ap.add_argument("--out", default=str(REPO / "examples" / "images" / "emotions.png"))
    a = ap.parse_args()
    load_plugins()
    with tempfile.TemporaryDirectory() as tmp:
        with initialize_config_dir(config_dir=str(REPO / "configs"), version_base="1.3"):
            cfg = compose("config", overrides=[f"backend={a.backend}", "expressions=emotions",
                                               "tracking=none", f"output_dir={tmp}/run"])
        run(cfg)
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(Path(tmp) / "run" / "expressions.png", a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
