"""The preview page: a run's GLB in three.js with one slider per ARKit shape, served on 127.0.0.1.

    python -m framework.viewer OUT_DIR [--port 8765]        # or: python run.py ... viewer=true

Source and target side by side, a left/right mirror toggle, and the per-shape error when the run
had ground truth. The page's JavaScript (three.js) is installed from the npm registry at build
time (``npm install`` in this folder, done by .ci/setup) and served from here: nothing comes from
a CDN.
"""
from __future__ import annotations

import argparse
import mimetypes
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

HERE = Path(__file__).resolve().parent
THREE = HERE / "node_modules" / "three"


def _source_glb(run_dir: Path) -> bytes | None:
    """The run's source character as a GLB (from its config.yaml; the demo source by default)."""
    from ..io import load_character, write_character_glb
    from ..demo import DEMO_SOURCE

    src = None
    cfg = run_dir / "config.yaml"
    if cfg.exists():
        import yaml

        src = ((yaml.safe_load(cfg.read_text()) or {}).get("source") or {}).get("path")
    try:
        ch = load_character(src or DEMO_SOURCE)
    except Exception:  # the source may have moved since the run: show the target alone
        return None
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        write_character_glb(Path(tmp) / "s.glb", ch)
        return (Path(tmp) / "s.glb").read_bytes()


class ViewerServer:
    """Serves the page for one run folder on 127.0.0.1 (port 0 picks a free port).

    Use as a context manager in tests, or ``serve_forever()`` from the command line.
    """

    def __init__(self, run_dir, port: int = 0):
        self.run_dir = Path(run_dir)
        if not (THREE / "build" / "three.module.js").exists():
            raise FileNotFoundError(f"three.js is not installed: run 'npm install' in {HERE} "
                                    f"(bash .ci/setup does it)")
        glbs = [p for p in self.run_dir.glob("*.glb") if not p.stem.endswith("_performance")]
        if len(glbs) != 1:
            raise FileNotFoundError(f"{self.run_dir}: expected one <target>.glb from python run.py, "
                                    f"found {len(glbs)}")
        self.files = {"/": HERE / "index.html", "/index.html": HERE / "index.html",
                      "/app.js": HERE / "app.js", "/target.glb": glbs[0],
                      "/metrics.json": self.run_dir / "metrics.json",
                      "/mapping.json": self.run_dir / "arkit_mapping.json"}
        self.source = _source_glb(self.run_dir)
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep the console for the user
                pass

            def do_GET(self):
                path = self.path.split("?", 1)[0]
                body, ctype = server.lookup(path)
                if body is None:
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", port), Handler)
        self.port = self.httpd.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}/"

    def lookup(self, path: str) -> tuple[bytes | None, str]:
        if path == "/source.glb":
            return self.source, "model/gltf-binary"
        if path.startswith("/vendor/three/"):
            f = (THREE / path[len("/vendor/three/"):]).resolve()
            if THREE.resolve() not in f.parents or not f.is_file():
                return None, ""
        else:
            f = self.files.get(path)
            if f is None or not f.exists():
                return (b"{}", "application/json") if path.endswith(".json") else (None, "")
        ctype = {".js": "text/javascript", ".glb": "model/gltf-binary", ".json": "application/json",
                 ".html": "text/html"}.get(f.suffix, mimetypes.guess_type(f.name)[0] or "application/octet-stream")
        return f.read_bytes(), ctype

    def __enter__(self):
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()

    def serve_forever(self) -> None:
        print(f"blendforge preview of {self.run_dir}: {self.url}  (Ctrl-C to stop)")
        try:
            self.httpd.serve_forever()
        except KeyboardInterrupt:
            pass
        finally:
            self.httpd.server_close()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir")
    ap.add_argument("--port", type=int, default=8765)
    a = ap.parse_args(argv)
    run = Path(a.run_dir)
    if not run.is_dir() or not any(run.glob("*.glb")):
        from ..errors import InputError

        raise InputError(run, "is not a run folder of python run.py (no <target>.glb in it)")
    ViewerServer(run, a.port).serve_forever()

