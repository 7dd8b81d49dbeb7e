"""A content-addressed cache of arrays (renders, model outputs), so a second run does not redo them.

Entries are ``.npz`` files named by a hash of everything that determines them
(:func:`content_key`). The folder is ``$BLENDFORGE_CACHE`` or ``~/.cache/blendforge``; the config
key ``cache_dir`` sets it for a run (``cache_dir=null`` keeps the default, ``cache_dir=off`` turns
caching off).
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np


def default_dir() -> Path:
    return Path(os.environ.get("BLENDFORGE_CACHE") or Path.home() / ".cache" / "blendforge")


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


class Cache:
    """Arrays stored under a key.

    Args:
        folder: the cache folder (default :func:`default_dir`); "off" or False: keep nothing.
    """

    def __init__(self, folder: str | Path | bool | None = None):
        self.enabled = folder not in ("off", False, "none")
        self.folder = Path(folder) if self.enabled and folder not in (None, True) else default_dir()
        self.hits = 0
        self.misses = 0

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def get(self, key: str) -> dict[str, np.ndarray] | None:
        """The arrays stored under ``key``, or None."""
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
        return out

    def put(self, key: str, **arrays: np.ndarray) -> None:
        """Store arrays under ``key`` (atomically: a reader never sees half a file)."""
        if not self.enabled:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.folder, suffix=".tmp")
        os.close(fd)
        try:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
            os.replace(tmp, self.path(key))
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
