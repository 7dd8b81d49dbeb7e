"""Backend ``latent``: the seed's learned pipeline (Wang et al. 2023), built from four plugins.

frames of each character (its animation, else sampled from its rig / blendshapes) -> features
(``features``: DR or offsets) -> one ``extractor`` per character (VAE or PCA latent space) ->
``miner`` pairs matching frames -> ``converter`` maps source codes to target codes -> each source
blendshape is encoded, converted and decoded into the target.
"""
from __future__ import annotations

import copy

import numpy as np

from framework.dataset import character_frames
from framework.interfaces import Backend, FrameSet
from framework.registry import create, load_plugins, register


def _size(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.1f} GB" if n_bytes >= 2**30 else f"{n_bytes / 2**20:.0f} MB"


@register("backend", "latent")
class LatentBackend(Backend):
    """The seed's method: per-character latent spaces and a converter trained on mined pairs.

    Components (config groups ``features``, ``extractor``, ``converter``, ``miner``) are chosen
    on the command line: ``python run.py extractor=pca converter=rbf miner=landmark``.

    Args:
        n_frames: frames per character (4,800 in the seed): sampled from its rig or blendshapes,
            or, for a character with its own animation, that many evenly spaced frames of it
            (all of it when shorter).
        emotion_fraction: share of sampled frames made from the six emotion templates.
        neutral_correction: subtract the decoded neutral's error from every generated shape, so
            the target's neutral maps to itself exactly.
        max_memory_gb: the memory the run may take; null = what this machine has available.
            Before any frame is sampled or feature computed, the run estimates its peak (frames,
            features, the extractor's training) and stops with what to change if it is above.
        seed: seed of the frame sampling.
    """

    components = {"features": "dr", "extractor": "vae", "converter": "mlp", "miner": "landmark"}
    needs_landmarks = True

    def __init__(self, n_frames: int = 4800, emotion_fraction: float = 0.1,
                 neutral_correction: bool = True, max_memory_gb: float | None = None, seed: int = 0):
        self.n_frames = n_frames
        self.emotion_fraction = emotion_fraction
        self.neutral_correction = neutral_correction
        self.max_memory_gb = max_memory_gb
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
                                emotion_fraction=self.emotion_fraction, cap_animation=True)

    def memory_estimate(self, source, target) -> dict:
        """Bytes the run will take at its peak beyond what is loaded: sampled frames of both
        characters (an animation is loaded already; a capped one is a copy of its frames) and
        the larger of the two extractors' fits, whose features are freed after each fit."""
        ext, channels = self._part("extractor"), self._part("features").channels
        out = {"frames": 0, "extractor": 0}
        for ch in (source, target):
            has_animation = ch.animation is not None and len(ch.animation) > 0
            n = min(self.n_frames, len(ch.animation)) if has_animation else self.n_frames
            if not has_animation or len(ch.animation) > self.n_frames:
                out["frames"] += 4 * 3 * n * ch.n_vertices
            out["extractor"] = max(out["extractor"], ext.memory_estimate(n, ch.n_vertices, channels))
        out["total"] = out["frames"] + out["extractor"]
        return out

    def _preflight(self, source, target):
        from framework.errors import ResourceError
        from framework.processes import available_memory

        need = self.memory_estimate(source, target)
        room = available_memory() if self.max_memory_gb is None else int(self.max_memory_gb * 2**30)
        self.report_["preflight/memory_estimate_gb"] = round(need["total"] / 2**30, 2)
        if room is None or need["total"] <= 0.9 * room:
            return
        n = max(ch.n_vertices for ch in (source, target))
        raise ResourceError(
            f"backend=latent would take about {_size(need['total'])} (frames {_size(need['frames'])}, "
            f"{type(self._part('extractor')).__name__} {_size(need['extractor'])}) for {self.n_frames} "
            f"frames of up to {n} vertices; "
            f"{'backend.max_memory_gb allows' if self.max_memory_gb is not None else 'this machine has'} "
            f"{_size(room)}. Use fewer frames (backend.n_frames=...), a smaller batch "
            f"(extractor.batch_size=...), or a geometric backend (backend=rig_regions)")

    def _extractor(self, ch, frames):
        ext = copy.deepcopy(self._part("extractor"))
        ext.features = copy.deepcopy(self._part("features"))
        ext.log = self.log
        return ext.fit(frames, ch)

    def _transfer(self, source, target):
        from framework.processes import Timer, release_memory

        self._preflight(source, target)
        timer = Timer()  # seconds and peak resident memory per stage, for the report
        with timer("frames"):
            fs = self.frames(source, use_blendshapes=True)
            ft = self.frames(target, use_blendshapes=False)
        release_memory()
        with timer("extractor_source"):
            ext_s = self._extractor(source, fs)
        release_memory()  # the source's training memory, before the target's
        with timer("extractor_target"):
            ext_t = self._extractor(target, ft)
        release_memory()
        with timer("mining"):
            pairs = self._part("miner").mine(FrameSet(source, fs), FrameSet(target, ft))
        with timer("converter"):
            conv = copy.deepcopy(self._part("converter"))
            conv.log = self.log
            conv.fit(ext_s.codes_[pairs.source], ext_t.codes_[pairs.target])
        self.fitted_ = (ext_s, ext_t, conv, source.neutral, target.neutral)
        self.fitted_for_ = (id(source), id(target))
        names = list(source.blendshapes)
        S = np.stack([source.neutral] + [source.blendshapes[n] for n in names])
        with timer("generate"):
            z = ext_s.encode(S)
            X = self.generate(S[1:])
        with timer("diagnostics"):  # how well each latent space holds what passes through it
            S_back = ext_s.decode(z)
            D = S[1:] - source.neutral
            src_rec = np.linalg.norm(S_back[1:] - S[1:], axis=(1, 2)) / np.maximum(np.linalg.norm(D, axis=(1, 2)), 1e-12)
            ft_sub = ft[:: max(1, len(ft) // 200)]
            tgt_rec = np.concatenate([
                np.linalg.norm(ext_t.decode(ext_t.encode(c)) - c, axis=(1, 2)) /
                np.maximum(np.linalg.norm(c - target.neutral, axis=(1, 2)), 1e-12)
                for c in np.array_split(ft_sub, max(1, len(ft_sub) // 32))])
        self.report_.update({f"miner/{k}": v for k, v in pairs.report.items()})  # lists: histograms
        self.report_.update({
            "frames/source": int(len(fs)), "frames/target": int(len(ft)),
            "extractor/source_shape_reconstruction_rel": float(np.median(src_rec)),
            "extractor/target_frame_reconstruction_rel": float(np.median(tgt_rec[np.isfinite(tgt_rec)]))})
        self.report_.update({f"time/{k}": v for k, v in timer.seconds.items()})
        self.report_.update({f"memory/{k}_mb": v for k, v in timer.peak_mb.items()})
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
