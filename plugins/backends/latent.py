"""Backend ``latent``: the seed's learned pipeline (Wang et al. 2023), built from four plugins.

frames of each character (its animation, else sampled from its rig / blendshapes) -> features
(``features``: DR or offsets) -> one ``extractor`` per character (VAE or PCA latent space) ->
``miner`` pairs matching frames -> ``converter`` maps source codes to target codes -> each source
blendshape is encoded, converted and decoded into the target.
"""
from __future__ import annotations

import copy
import time

import numpy as np

from framework.dataset import character_frames
from framework.interfaces import Backend, FrameSet
from framework.registry import create, load_plugins, register


@register("backend", "latent")
class LatentBackend(Backend):
    """The seed's method: per-character latent spaces and a converter trained on mined pairs.

    Components (config groups ``features``, ``extractor``, ``converter``, ``miner``) are chosen
    on the command line: ``python run.py extractor=pca converter=rbf miner=landmark``.

    Args:
        n_frames: frames per character sampled from its rig or blendshapes (4,800 in the seed);
            a character with its own animation uses that instead.
        emotion_fraction: share of sampled frames made from the six emotion templates.
        neutral_correction: subtract the decoded neutral's error from every generated shape, so
            the target's neutral maps to itself exactly.
        seed: seed of the frame sampling.
    """

    components = {"features": "dr", "extractor": "vae", "converter": "mlp", "miner": "landmark"}
    needs_landmarks = True

    def __init__(self, n_frames: int = 4800, emotion_fraction: float = 0.1,
                 neutral_correction: bool = True, seed: int = 0):
        self.n_frames = n_frames
        self.emotion_fraction = emotion_fraction
        self.neutral_correction = neutral_correction
        self.seed = seed

    def _part(self, kind):
        part = getattr(self, kind, None)
        if part is None:
            load_plugins()
            part = create(kind, self.components[kind])
            setattr(self, kind, part)
        return part

    def frames(self, ch, use_blendshapes: bool) -> np.ndarray:
        return character_frames(ch, self.n_frames, self.seed,
                                shapes="blendshapes" if use_blendshapes else "auto",
                                emotion_fraction=self.emotion_fraction)

    def _extractor(self, ch, frames):
        ext = copy.deepcopy(self._part("extractor"))
        ext.features = copy.deepcopy(self._part("features"))
        ext.log = self.log
        return ext.fit(frames, ch)

    def _transfer(self, source, target):
        t0 = time.perf_counter()
        fs = self.frames(source, use_blendshapes=True)
        ft = self.frames(target, use_blendshapes=False)
        t1 = time.perf_counter()
        ext_s = self._extractor(source, fs)
        ext_t = self._extractor(target, ft)
        t2 = time.perf_counter()
        pairs = self._part("miner").mine(FrameSet(source, fs), FrameSet(target, ft))
        t3 = time.perf_counter()
        conv = copy.deepcopy(self._part("converter"))
        conv.log = self.log
        conv.fit(ext_s.codes_[pairs.source], ext_t.codes_[pairs.target])
        t4 = time.perf_counter()
        self.fitted_ = (ext_s, ext_t, conv, source.neutral, target.neutral)
        self.fitted_for_ = (id(source), id(target))
        names = list(source.blendshapes)
        S = np.stack([source.neutral] + [source.blendshapes[n] for n in names])
        z = ext_s.encode(S)
        X = self.generate(S[1:])
        t5 = time.perf_counter()
        # stage diagnostics: how well each latent space holds what passes through it
        S_back = ext_s.decode(z)
        D = S[1:] - source.neutral
        src_rec = np.linalg.norm(S_back[1:] - S[1:], axis=(1, 2)) / np.maximum(np.linalg.norm(D, axis=(1, 2)), 1e-12)
        ft_sub = ft[:: max(1, len(ft) // 200)]
        tgt_rec = np.linalg.norm(ext_t.decode(ext_t.encode(ft_sub)) - ft_sub, axis=(1, 2)) / np.maximum(
            np.linalg.norm(ft_sub - target.neutral, axis=(1, 2)), 1e-12)
        self.report_.update({f"miner/{k}": v for k, v in pairs.report.items()})  # lists: histograms
        self.report_.update({
            "frames/source": int(len(fs)), "frames/target": int(len(ft)),
            "extractor/source_shape_reconstruction_rel": float(np.median(src_rec)),
            "extractor/target_frame_reconstruction_rel": float(np.median(tgt_rec[np.isfinite(tgt_rec)])),
            "time/frames": t1 - t0, "time/extractors": t2 - t1, "time/mining": t3 - t2,
            "time/converter": t4 - t3, "time/generate": t5 - t4})
        self.pairs_ = pairs
        return {n: X[k] for k, n in enumerate(names)}

    def generate(self, poses: np.ndarray) -> np.ndarray:
        """Source poses (K, V_s, 3) -> target poses (K, V_t, 3) through the fitted latent spaces."""
        ext_s, ext_t, conv, neutral_s, neutral_t = self.fitted_
        S = np.concatenate([neutral_s[None], np.asarray(poses, np.float32)])
        X = ext_t.decode(conv.predict(ext_s.encode(S)))
        if self.neutral_correction:  # the source's neutral lands on the target's exactly
            return X[1:] - X[0][None] + neutral_t[None]
        return X[1:]

    def _transfer_expressions(self, source, target, expressions):
        if getattr(self, "fitted_for_", None) != (id(source), id(target)):
            self._transfer(source, target)
        names = list(expressions)
        X = self.generate(np.stack([expressions[n] for n in names]))
        return {n: X[k] for k, n in enumerate(names)}
