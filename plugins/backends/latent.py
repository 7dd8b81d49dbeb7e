"""Backend ``latent``: the seed's learned pipeline (Wang et al. 2023), built from four plugins.

frames of each character (its animation, else sampled from its rig / blendshapes) -> features
(``features``: DR or offsets) -> one ``extractor`` per character (VAE or PCA latent space) ->
``miner`` pairs matching frames (or makes the target's side: ``transfer``) -> ``converter`` maps
source codes to target codes -> each source blendshape is encoded, converted and decoded into the
target -> with ``geometric`` set (the fast budget), each shape leans on that backend's transfer
where the target's latent space does not hold it.
"""
from __future__ import annotations

import copy

import numpy as np

from framework.dataset import character_frames
from framework.interfaces import Backend, FrameSet
from framework.registry import check_name, create, load_plugins, register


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
        geometric: a geometric backend (``deformation_transfer``) that each generated shape
            leans on where the target's latent space does not hold it; null = the plain decode
            (the seed's). Per shape, the share of that backend's transfer which the target's own
            extractor reconstructs (encode, decode), between ``explained[0]`` and ``[1]``, says
            how much of the learned shape is used (smoothly, 0 below, 1 above): a viseme rig's
            latent space cannot make eyeLookIn, so that shape stays the geometric one.
        explained: that share's two ends.
        complete_at: when every shape keeps at least this share, the target's space holds every
            ARKit motion (a full rig or an ARKit-like performance): every shape is the learned
            one, since what it drops of the transfer is then the transfer's error (on the
            benchmark the least-held shape keeps 0.45-0.90 on full rigs, 0.00-0.14 on viseme and
            VRoid rigs).
        collapse: stop with an error when the target's extractor reconstructs its own frames no
            better than this relative error (a latent space collapsed to the neutral gives every
            shape nearly no motion; 1 = the neutral itself; null = no check).
        seed: seed of the frame sampling.
    """

    components = {"features": "dr", "extractor": "vae", "converter": "mlp", "miner": "landmark"}
    needs_landmarks = True

    def __init__(self, n_frames: int = 4800, emotion_fraction: float = 0.1,
                 neutral_correction: bool = True, max_memory_gb: float | None = None,
                 geometric: str | None = None, explained: list[float] = (0.8, 0.97),
                 complete_at: float = 0.3, collapse: float | None = 0.9, seed: int = 0):
        self.n_frames = n_frames
        self.geometric = geometric if geometric is None else check_name("backend.geometric", "backend", geometric)
        self.explained = explained
        self.complete_at = complete_at
        self.collapse = collapse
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

    def _extractor(self, ch, frames, side: str):
        ext = copy.deepcopy(self._part("extractor"))
        ext.features = copy.deepcopy(self._part("features"))
        ext.log = self.log
        ext.fit(frames, ch)
        cached = bool(getattr(ext, "from_cache_", False))
        self.report_[f"extractor/{side}_from_cache"] = cached
        if cached:
            print(f"blendforge: the {side}'s latent space ({type(ext).__name__}, {len(frames)} frames of "
                  f"{ch.name}) is the cached fit of the same frames and settings (cache_dir=off trains it anew)",
                  flush=True)
        return ext

    def _transfer(self, source, target):
        from framework.processes import Timer, release_memory

        self._preflight(source, target)
        timer = Timer()  # seconds and peak resident memory per stage, for the report
        with timer("frames"):
            fs = self.frames(source, use_blendshapes=True)
            ft = self.frames(target, use_blendshapes=False)
        release_memory()
        with timer("extractor_source"):
            ext_s = self._extractor(source, fs, "source")
        release_memory()  # the source's training memory, before the target's
        with timer("extractor_target"):
            ext_t = self._extractor(target, ft, "target")
            tgt_rec = _reconstruction(ext_t, ft[:: max(1, len(ft) // 200)], target.neutral)
        release_memory()
        self._check_collapse(target, ext_t, tgt_rec)
        with timer("mining"):
            miner = self._part("miner")
            pairs = miner.mine(FrameSet(source, fs), FrameSet(target, ft))
        with timer("converter"):
            conv = copy.deepcopy(self._part("converter"))
            conv.log = self.log
            if pairs.target_frames is None:
                zt = ext_t.codes_[pairs.target]
            else:  # poses the miner made: their codes on the target's own latent manifold
                zt = ext_t.encode(pairs.target_frames)[pairs.target]
            conv.fit(ext_s.codes_[pairs.source], zt)
        cached = [what for what, part in ((f"pairs ({type(miner).__name__}, {len(pairs)})", miner),
                                          (f"converter ({type(conv).__name__})", conv))
                  if getattr(part, "from_cache_", False)]
        self.report_.update({"miner/from_cache": bool(getattr(miner, "from_cache_", False)),
                             "converter/from_cache": bool(getattr(conv, "from_cache_", False))})
        if cached:
            both = len(cached) > 1
            print(f"blendforge: the {' and the '.join(cached)} {'are' if both else 'is'} the cached "
                  f"{'ones' if both else 'one'} of the same frames, codes and settings (cache_dir=off makes "
                  f"{'them' if both else 'it'} anew)", flush=True)
        self.fitted_ = (ext_s, ext_t, conv, source.neutral, target.neutral)
        self.fitted_for_ = (id(source), id(target))
        names = list(source.blendshapes)
        S = np.stack([source.neutral] + [source.blendshapes[n] for n in names])
        with timer("generate"):
            X = self.generate(S[1:])
        with timer("geometric"):
            X, share = self._lean_on_geometry(source, target, names, S[1:], X)
        with timer("diagnostics"):  # how well each latent space holds what passes through it
            src_rec = _reconstruction(ext_s, S[1:], source.neutral)
        self.report_.update({f"miner/{k}": v for k, v in pairs.report.items()})  # lists: histograms
        self.report_.update({
            "frames/source": int(len(fs)), "frames/target": int(len(ft)),
            "extractor/source_shape_reconstruction_rel": _median(src_rec)})  # the target's: _check_collapse
        for side, ext in (("source", ext_s), ("target", ext_t)):
            if getattr(ext, "best_epoch_", None) is not None:  # keep_best: 0 = training did not improve on the start
                self.report_[f"extractor/{side}_best_epoch"] = int(ext.best_epoch_)
            if getattr(ext, "losses_", None) is not None:       # fewer than epochs: stopped (extractor.patience)
                self.report_[f"extractor/{side}_epochs_run"] = len(ext.losses_)
        if share is not None:
            self.report_["geometric/backend"] = self.geometric
            self.report_["geometric/learned_share_mean"] = float(np.mean(list(share.values())))
            self.report_.update({f"learned_share/{n}": v for n, v in share.items()})
        self.report_.update(timer.as_report())
        self.pairs_ = pairs
        return {n: X[k] for k, n in enumerate(names)}

    def _check_collapse(self, target, ext_t, rec):
        from framework.errors import TrainingError

        med = _median(rec)
        self.report_["extractor/target_frame_reconstruction_rel"] = med
        if self.collapse is not None and med >= self.collapse:
            raise TrainingError(
                f"backend=latent: the target's {type(ext_t).__name__} collapsed to the neutral: it "
                f"reconstructs {target.name}'s own frames at {med:.2f} relative error (1 = the neutral; "
                f"backend.collapse={self.collapse}), so every generated shape would barely move. Train it "
                f"longer or at another rate (extractor.epochs=..., extractor.lr=...), use extractor=pca, "
                f"or a geometric backend (backend=rig_regions)")

    def _lean_on_geometry(self, source, target, names, poses, X, complete: bool | None = None):
        """Blend each learned pose towards the geometric backend's transfer by how much of that
        transfer the target's latent space holds (``geometric``, ``complete_at``); the poses are
        judged together: ``complete`` None decides it from these poses (the ARKit shapes),
        expressions take the ARKit shapes' verdict."""
        if not self.geometric:
            return X, None
        load_plugins()
        geo = create("backend", self.geometric)
        out = geo.transfer_expressions(source, target, {n: poses[k] for k, n in enumerate(names)})
        D = np.stack([out[n] for n in names])
        ext_t = self.fitted_[1]
        held = _reconstruction(ext_t, D, target.neutral)           # relative error of encode-decode
        explained = 1.0 - np.minimum(np.nan_to_num(held, nan=0.0), 1.0) ** 2  # a still shape: nothing to lose
        if complete is None:
            complete = bool(explained.min() >= self.complete_at)
            self.complete_ = complete
        if complete:
            w = np.ones(len(names))
        else:
            lo, hi = float(self.explained[0]), float(self.explained[1])
            w = np.clip((explained - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
            w = w * w * (3 - 2 * w)
        self.report_.update({f"explained/{n}": float(explained[k]) for k, n in enumerate(names)})
        self.report_.update({"geometric/least_explained": float(explained.min()), "geometric/space_complete": complete})
        Xb = D + w[:, None, None] * (X - D)
        return Xb.astype(np.float32), {n: float(w[k]) for k, n in enumerate(names)}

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
        poses = np.stack([expressions[n] for n in names])
        X, _ = self._lean_on_geometry(source, target, names, poses, self.generate(poses),
                                      complete=getattr(self, "complete_", None))
        return {n: X[k] for k, n in enumerate(names)}


def _reconstruction(ext, frames, neutral) -> np.ndarray:
    """Relative error |decode(encode(x)) - x| / |x - neutral| per frame (32 at a time), the
    neutral's own round trip subtracted as ``generate`` does; NaN for a frame that does not move."""
    out = []
    drift = ext.decode(ext.encode(neutral[None]))[0] - neutral   # as generate's neutral correction
    for c in np.array_split(frames, max(1, len(frames) // 32)):
        back = ext.decode(ext.encode(c)) - drift[None]
        motion = np.linalg.norm(c - neutral, axis=(1, 2))
        err = np.linalg.norm(back - c, axis=(1, 2))
        out.append(np.where(motion > 0, err / np.maximum(motion, 1e-30), np.nan))
    return np.concatenate(out) if out else np.full(1, np.nan)


def _median(r: np.ndarray) -> float:
    r = r[np.isfinite(r)]
    return float(np.median(r)) if len(r) else float("nan")
