"""A content-addressed cache of arrays (renders, model outputs), so a second run does not redo them.

Entries are ``.npz`` files named by a hash of everything that determines them
(:func:`content_key`). The folder is ``$BLENDFORGE_CACHE`` or ``~/.cache/blendforge``; the config
key ``cache_dir`` sets it for a run (``cache_dir=null`` keeps the default, ``cache_dir=off`` turns
caching off): the pipeline passes it to every plugin that takes ``cache_dir`` and, through
:func:`for_run`, to every ``Cache()`` made during the run without a folder of its own (a pair's
registration, the backends that other plugins create inside).
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np


def default_dir() -> Path:
    return Path(os.environ.get("BLENDFORGE_CACHE") or Path.home() / ".cache" / "blendforge")


#: the ``cache_dir`` of the runs in progress (innermost last): what ``Cache()`` with no folder uses
_RUN_FOLDERS: list = []


@contextmanager
def for_run(folder):
    """Within the block, ``Cache()`` without a folder keeps its entries where ``folder`` says (a
    run's ``cache_dir``: None the default folder, "off" nowhere)."""
    _RUN_FOLDERS.append(folder)
    try:
        yield
    finally:
        _RUN_FOLDERS.pop()


def content_key(*parts) -> str:
    """A hex digest of arrays (dtype, shape and bytes) and plain values, in order."""
    h = hashlib.blake2b(digest_size=16)
    for p in parts:
        if isinstance(p, np.ndarray):
            a = np.ascontiguousarray(p)
            h.update(f"array{a.dtype.str}{a.shape}".encode())
            h.update(a.data)
        else:
            h.update(f"{type(p).__name__}:{p!r}".encode())
        h.update(b"|")
    return h.hexdigest()


def json_array(obj) -> np.ndarray:
    """A report (a dict of numbers, strings, lists; numpy values too) as an array an entry can
    hold; :func:`from_json_array` gives it back."""
    import json

    return np.array(json.dumps(obj, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def from_json_array(a: np.ndarray):
    import json

    return json.loads(str(a))


class Cache:
    """Arrays stored under a key.

    Args:
        folder: the cache folder (None: the run's ``cache_dir``, see :func:`for_run`, else
            :func:`default_dir`); "off" or False: keep nothing.
    """

    def __init__(self, folder: str | Path | bool | None = None):
        if folder is None and _RUN_FOLDERS:
            folder = _RUN_FOLDERS[-1]
        self.enabled = folder not in ("off", False, "none")
        self.folder = Path(folder) if self.enabled and folder not in (None, True) else default_dir()
        self.hits = 0
        self.misses = 0

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def get(self, key: str) -> dict[str, np.ndarray] | None:
        """The arrays stored under ``key``, or None; a hit marks the entry as just used (what
        :meth:`trim` keeps longest)."""
        if not self.enabled or not self.path(key).exists():
            self.misses += 1
            return None
        try:
            with np.load(self.path(key)) as z:
                out = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError):  # a damaged entry is a miss, and is rewritten
            self.misses += 1
            return None
        self.hits += 1
        self.touch(key)
        return out

    def put(self, key: str, compress: bool = True, max_bytes: int | None = None, **arrays: np.ndarray) -> None:
        """Store arrays under ``key`` (atomically: a reader never sees half a file); ``compress``
        False for arrays that do not compress (a network's weights: zlib saves a tenth, in seconds).
        ``max_bytes``: then the entries of the key's kind (its name up to the first ``-``:
        ``extractor-...``) are trimmed to that many bytes, this one kept (:meth:`trim`)."""
        if not self.enabled:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.folder, suffix=".tmp")
        os.close(fd)
        try:
            with open(tmp, "wb") as f:
                (np.savez_compressed if compress else np.savez)(f, **arrays)
            os.replace(tmp, self.path(key))
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        if max_bytes is not None:
            self.trim(key.split("-", 1)[0] + "-", max_bytes, keep=key)

    def touch(self, key: str) -> None:
        """Mark ``key`` as just used (what :meth:`trim` keeps longest)."""
        if self.enabled and self.path(key).exists():
            os.utime(self.path(key))

    def trim(self, prefix: str, max_bytes: int, keep: str | None = None) -> list[str]:
        """Delete the least recently used entries whose key starts with ``prefix`` until those left
        take at most ``max_bytes`` (``keep``, the entry just stored, counts first and stays);
        returns the keys deleted."""
        if not self.enabled or not self.folder.is_dir():
            return []
        entries = []
        for p in self.folder.glob(f"{prefix}*.npz"):
            try:
                st = p.stat()
            except OSError:                  # deleted meanwhile by another run
                continue
            entries.append((st.st_mtime, st.st_size, p))
        entries.sort(key=lambda e: (e[2].stem == keep, e[0]), reverse=True)   # newest first
        total, gone = 0, []
        for _, size, p in entries:
            total += size
            if total > max_bytes and p.stem != keep:
                try:
                    p.unlink()
                    gone.append(p.stem)
                except OSError:
                    pass
        return gone


#: what each kind of entry is, by the first word of its name (``extractor-<key>.npz``);
#: ``blender/`` holds the GLBs that FBX and .blend files were read as
KINDS = {
    "extractor": "fitted latent spaces (the VAE's weights and codes)",
    "miner": "pairs the transfer miner made (each source frame's deformation transfer)",
    "converter": "fitted converters (the MLP's weights)",
    "registration": "pairs' registrations and their slides by a rig",
    "render": "frames rendered for the face models",
    "emotion": "the emotion model's outputs on renders",
    "blendshapes": "MediaPipe's blendshape scores on renders",
    "blender": "FBX and .blend files as Blender read them (GLB)",
}


def entries(folder: Path) -> dict[str, list[Path]]:
    """The cache folder's files by kind (see :data:`KINDS`)."""
    out: dict[str, list[Path]] = {}
    if not folder.is_dir():
        return out
    for p in folder.glob("*.npz"):
        out.setdefault(p.stem.split("-", 1)[0], []).append(p)
    if (folder / "blender").is_dir():
        files = [p for p in (folder / "blender").rglob("*") if p.is_file()]
        if files:
            out["blender"] = files
    return out


def _size(paths) -> int:
    total = 0
    for p in paths:
        try:
            total += p.stat().st_size
        except OSError:        # deleted meanwhile by another run
            pass
    return total


def main(argv=None) -> int:
    """``blendforge cache [--dir DIR] [--clear [KIND ...]]``: what the cache folder keeps, by kind,
    and its size; ``--clear`` deletes the entries of the kinds named (all of them when none is)."""
    import argparse

    from .errors import InputError

    ap = argparse.ArgumentParser(prog="blendforge cache", description=main.__doc__.split("\n")[0].strip("`: "))
    ap.add_argument("--dir", default=None, help="the cache folder (default $BLENDFORGE_CACHE or ~/.cache/blendforge)")
    ap.add_argument("--clear", nargs="*", metavar="KIND", default=None,
                    help=f"delete the entries of these kinds ({', '.join(KINDS)}); all of them when none is named")
    a = ap.parse_args(argv)
    folder = Path(a.dir).expanduser() if a.dir else default_dir()
    found = entries(folder)
    if a.clear is not None:
        bad = [k for k in a.clear if k not in KINDS and k not in found]
        if bad:
            raise InputError(f"cache --clear {bad[0]}", f"no such kind of entry; choose among {', '.join(KINDS)}")
        gone, freed = 0, 0
        for kind in a.clear or list(found):
            for p in found.get(kind, []):
                try:
                    size = p.stat().st_size
                    p.unlink()
                except OSError:
                    continue
                gone, freed = gone + 1, freed + size
        print(f"{folder}: deleted {gone} entries ({freed / 2**20:.1f} MB)")
        found = entries(folder)
    print(f"{folder}:" + ("" if found else " empty"))
    if found:
        print("| kind | entries | MB | what |\n|---|---|---|---|")
        for kind in sorted(found, key=lambda k: -_size(found[k])):
            print(f"| {kind} | {len(found[kind])} | {_size(found[kind]) / 2**20:.1f} | {KINDS.get(kind, '?')} |")
        n = sum(len(v) for v in found.values())
        print(f"| all | {n} | {sum(_size(v) for v in found.values()) / 2**20:.1f} | |")
    return 0
