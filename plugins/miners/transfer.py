"""Miner ``transfer``: pairs made instead of found.

Two independently sampled animations rarely hold the same expression, so a miner that searches
the target's frames for each source frame's match mostly finds near misses (on the benchmark a
landmark-mined pair is wrong by a median 0.67 of its expression). This one makes the target side:
each source frame carried onto the target by a geometric backend (deformation transfer by
default). The latent backend then encodes those poses with the target's own extractor, so the
converter learns to land on the target's latent manifold: the pair's target is the geometric
transfer projected onto the expressions the target's own frames span (encode, decode).
"""
from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm

from framework.dataset import animation_frame_ids
from framework.interfaces import Pairs, PairMiner
from framework.registry import check_name, create, load_plugins, register


@register("miner", "transfer")
class TransferPairMiner(PairMiner):
    """Each source frame paired with its geometric transfer onto the target.

    Args:
        backend: the geometric backend that carries a source pose onto the target
            (``deformation_transfer`` or ``wrap``, or any backend that maps poses one by one).
        n_pairs: pair at most this many source frames, evenly spaced (0 = all).
        chunk: source frames per call of the backend.
        cache_dir: where pairs are kept (:meth:`framework.interfaces.PairMiner.mine`): the same
            frames of the same two characters are transferred once (None: the default cache, the
            run's ``cache_dir=``; "off": transfer them every time).
    """

    #: the made poses depend on the two characters' meshes, landmarks and motions and the frames
    cache_pairs = True

    def __init__(self, backend: str = "deformation_transfer", n_pairs: int = 0, chunk: int = 64,
                 cache_dir: str | None = None):
        self.backend = check_name("miner.backend", "backend", backend)
        self.n_pairs = n_pairs
        self.chunk = chunk
        self.cache_dir = cache_dir

    def _mine(self, source, target):
        load_plugins()
        geo = create("backend", self.backend)
        N = len(source.frames)
        ids = animation_frame_ids(N, self.n_pairs or N)
        made = np.empty((len(ids), target.character.n_vertices, 3), np.float32)
        for s in tqdm(range(0, len(ids), self.chunk), desc=f"pairs by {self.backend}", leave=False, unit="chunk"):
            block = ids[s:s + self.chunk]
            out = geo.transfer_expressions(source.character, target.character,
                                           {str(k): source.frames[k] for k in block})
            made[s:s + len(block)] = np.stack([out[str(k)] for k in block])
        motion = np.linalg.norm(made - target.character.neutral[None], axis=2).mean(1)
        report = {"source_frames": int(N), "pairs": int(len(ids)), "made_by": self.backend,
                  "made_motion_median": float(np.median(motion))}
        return Pairs(ids, np.arange(len(ids)), np.zeros(len(ids), np.float32), report, target_frames=made)
