"""Extractor ``vae``: the seed's mesh VAE (Wang et al. 2023, Table 1).

Input 9|V| (DR features); per-vertex graph convolutions with 128, 64, 64, 64, 1 channels over
the mesh's one-ring; reshape to |V|; FC 300; a 25-d latent with mean / log-variance and a
sample; FC 300; output 9|V|. Loss: L1 reconstruction + KL.
"""
from __future__ import annotations

import copy

import numpy as np
import scipy.sparse as sp

from framework.dataset import animation_frame_ids
from framework.geometry.operators import vertex_adjacency
from framework.interfaces import Extractor
from framework.registry import register



def _torch():
    try:
        import torch
    except ImportError:
        raise ImportError("VAEExtractor needs torch: pip install torch==2.13.0") from None
    return torch


#: frames per encoding pass: each graph convolution holds frames x vertices x channels floats
#: (256 frames of a 16k-vertex head at 64 channels: 1 GB per layer; 32: 0.13)
_ENCODE_FRAMES = 32


def one_ring_operator(triangles: np.ndarray, n: int):
    """Row-normalised one-ring adjacency (V, V) as a torch sparse tensor."""
    torch = _torch()
    A = vertex_adjacency(triangles, n)
    deg = np.asarray(A.sum(1)).ravel()
    A = sp.diags(1.0 / np.maximum(deg, 1)) @ A
    A = A.tocsr()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sparse CSR support is in beta": the product we use is stable
        return torch.sparse_csr_tensor(torch.from_numpy(A.indptr.astype(np.int64)), torch.from_numpy(A.indices.astype(np.int64)),
                                       torch.from_numpy(A.data.astype(np.float32)), (n, n))


def principal_path(store, latent: int, max_frames: int = 1000):
    """Whitened principal components of a feature store's normalised frames: (encoder (d, V*C),
    decoder (d, V*C)) with codes of unit variance; from at most ``max_frames`` evenly spaced
    frames (an initialisation: the layers it starts train with the rest)."""
    N = len(store)
    ids = animation_frame_ids(N, max_frames)
    X = np.stack([store.normalized(i).ravel() for i in ids]).astype(np.float32)
    G = (X @ X.T).astype(np.float64)                    # frames x frames: cheap where V*C is large
    w, U = np.linalg.eigh(G)
    order = np.argsort(w)[::-1][:latent]
    w, U = np.maximum(w[order], 1e-12), U[:, order]
    S = np.sqrt(w)
    comps = (U.T @ X) / S[:, None].astype(np.float32)  # (d, V*C) orthonormal rows
    sd = (S / np.sqrt(len(ids))).astype(np.float32)     # each code's standard deviation
    if len(order) < latent:                              # fewer frames than codes: pad with nothing
        pad = latent - len(order)
        comps = np.concatenate([comps, np.zeros((pad, comps.shape[1]), np.float32)])
        sd = np.concatenate([sd, np.ones(pad, np.float32)])
    return comps / sd[:, None], comps * sd[:, None]


def _build(n_vertices: int, channels: int, conv: tuple[int, ...], hidden: int, latent: int, principal=None):
    torch = _torch()
    nn = torch.nn

    class GraphConv(nn.Module):
        def __init__(self, cin, cout):
            super().__init__()
            self.neighbours = nn.Linear(cin, cout)
            self.self_ = nn.Linear(cin, cout, bias=False)

        def forward(self, x, A):
            # A (x W) == (A x) W: aggregate over the one-ring on the narrower side
            def ring(h):
                B, V, C = h.shape
                return torch.sparse.mm(A, h.transpose(0, 1).reshape(V, B * C)).reshape(V, B, C).transpose(0, 1)

            if self.neighbours.in_features <= self.neighbours.out_features:
                nb = self.neighbours(ring(x))
            else:
                nb = ring(self.neighbours(x))
            return nb + self.self_(x)

    class MeshVAE(nn.Module):
        def __init__(self):
            super().__init__()
            chans = (channels,) + tuple(conv)
            self.convs = nn.ModuleList(GraphConv(a, b) for a, b in zip(chans[:-1], chans[1:]))
            self.enc = nn.Linear(n_vertices * chans[-1], hidden)
            self.mu = nn.Linear(hidden, latent)
            self.logvar = nn.Linear(hidden, latent)
            self.dec1 = nn.Linear(latent, hidden)
            self.dec2 = nn.Linear(hidden, n_vertices * channels)
            self.act = nn.Tanh()
            self.lin_enc = self.lin_dec = None
            if principal is not None:  # linear path: starts as whitened PCA, the rest adds to it
                enc, dec = (torch.from_numpy(np.ascontiguousarray(a)) for a in principal)
                self.lin_enc = nn.Linear(n_vertices * channels, latent, bias=False)
                self.lin_dec = nn.Linear(latent, n_vertices * channels, bias=False)
                with torch.no_grad():
                    self.lin_enc.weight.copy_(enc)
                    self.lin_dec.weight.copy_(dec.T)
                    for layer in (self.mu, self.dec2, self.logvar):
                        layer.weight.zero_()
                        layer.bias.zero_()
                    self.logvar.bias.fill_(-6.0)  # samples 0.05 code deviations apart: a code's spread is 1
                # fixed: Adam moves every weight by about the rate per step, which on 30k+ small
                # PCA weights is noise (one epoch at 1e-4 took an 11k-vertex head from 0.00 to
                # 0.30 relative error); the graph branch learns what the path leaves
                self.lin_enc.weight.requires_grad_(False)
                self.lin_dec.weight.requires_grad_(False)

        def encode(self, x, A):
            x0 = x
            for k, c in enumerate(self.convs):
                x = c(x, A)
                if k < len(self.convs) - 1:
                    x = self.act(x)
            h = self.act(self.enc(x.reshape(x.shape[0], -1)))
            mu = self.mu(h)
            if self.lin_enc is not None:
                mu = mu + self.lin_enc(x0.reshape(x0.shape[0], -1))
            return mu, self.logvar(h)

        def decode(self, z):
            out = self.dec2(self.act(self.dec1(z)))
            if self.lin_dec is not None:
                out = out + self.lin_dec(z)
            return out.reshape(z.shape[0], n_vertices, channels)

    return MeshVAE()


@register("extractor", "vae")
class VAEExtractor(Extractor):
    """The seed's graph-convolutional mesh VAE over a character's DR features.

    Args:
        latent_dim: size of a code (25 in the seed).
        conv_channels: per-vertex graph convolution widths (128, 64, 64, 64, 1 in the seed).
        hidden: width of the fully connected layers (300).
        epochs: training epochs (80 in the seed).
        lr: Adam learning rate (1e-4), multiplied by ``lr_gamma`` every ``lr_step`` epochs (0.5, 10).
        batch_size: frames per step (30).
        kl_weight: weight of the KL term against the reconstruction.
        loss: reconstruction loss, "l1" (the seed's) or "mse". On mostly still vertices L1's
            optimum per value is its median, the rest pose: the fast budget's L1 VAE collapsed to
            the neutral (0.97 relative error on its own frames); MSE did not.
        pca_path: a linear path beside the graph-convolutional one (encoder and decoder layers
            started at the training frames' whitened principal components; the other branch's
            output layers start at zero and learn what it leaves): the VAE starts at PCA's
            reconstruction and trains from there (the path itself stays fixed).
        keep_best: after each epoch, reconstruct a fixed subset of the frames (codes = means) and
            keep the weights that did best, the untrained start included: training that only
            adds noise (the graph branch on a linear rig at a CPU budget) is not used.
        patience: with ``keep_best``, stop after this many epochs in a row whose check is no
            better than the best so far (None: every epoch). The weights kept are the same as
            with every epoch wherever no later epoch would have done better; at the fast budget
            (1) the first epoch's check ends a fit that only adds noise: on every fit of the
            benchmark's four sets (258) no epoch beat the untrained start.
        device: "cpu" or "cuda".
        seed: torch seed (same seed, same model).
        cache_dir: where fits are kept (:meth:`framework.interfaces.Extractor.fit`): a second fit
            of the same frames, character and settings takes the first one's weights instead of
            training (a run's source, the same for every target, trains once). None: the default
            cache (``$BLENDFORGE_CACHE`` or ``~/.cache/blendforge``; the run's ``cache_dir=``
            sets it); "off": always train.
    """

    def __init__(self, latent_dim: int = 25, conv_channels: list[int] = (128, 64, 64, 64, 1),
                 hidden: int = 300, epochs: int = 80, lr: float = 1e-4, lr_step: int = 10,
                 lr_gamma: float = 0.5, batch_size: int = 30, kl_weight: float = 1e-4,
                 loss: str = "l1", pca_path: bool = False, keep_best: bool = False,
                 device: str = "cpu", seed: int = 0, cache_dir: str | None = None,
                 patience: int | None = None):
        if patience is not None and (int(patience) < 1 or not keep_best):
            raise ValueError(f"extractor.patience must be None or at least 1, with extractor.keep_best=true; "
                             f"got patience={patience}, keep_best={keep_best}")
        self.latent_dim = latent_dim
        self.conv_channels = conv_channels
        self.hidden = hidden
        self.epochs = epochs
        self.lr = lr
        self.lr_step = lr_step
        self.lr_gamma = lr_gamma
        self.batch_size = batch_size
        self.kl_weight = kl_weight
        self.loss = loss
        self.pca_path = pca_path
        self.keep_best = keep_best
        self.device = device
        self.seed = seed
        self.cache_dir = cache_dir
        self.patience = None if patience is None else int(patience)

    def memory_estimate(self, n_frames, n_vertices, channels):
        """Bytes of the feature store, the model with its gradients and Adam's two moments, and
        a batch's activations with their gradients (measured at 26,719 vertices: 2.3 GB for
        the model and batch at the fast budget's widths, this says 2.4)."""
        from framework.interfaces import FeatureStore

        values = n_frames * n_vertices * channels
        store = values * FeatureStore.storage_dtype(values, self.half_precision_bytes).itemsize
        conv = [int(c) for c in self.conv_channels]
        params = n_vertices * conv[-1] * self.hidden + self.hidden * n_vertices * channels
        params += sum(a * b * 2 for a, b in zip([channels] + conv[:-1], conv))
        activations = 2 * 4 * self.batch_size * n_vertices * (2 * channels + sum(conv))
        principal = 0
        if self.pca_path:  # the linear path's two layers, and the frames its start is computed from
            params += 2 * n_vertices * channels * int(self.latent_dim)
            principal = 4 * min(n_frames, 1000) * n_vertices * channels
        return int(store + 16 * params + activations + principal)

    def _fit_store(self, store, character):
        torch = _torch()
        from tqdm.auto import tqdm

        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise RuntimeError("device=cuda but torch sees no GPU; use device=cpu")
        torch.manual_seed(self.seed)
        rng = np.random.default_rng(self.seed)
        self.mean_, self.scale_ = store.mean, store.scale
        N, V, C = store.data.shape
        self.A_ = one_ring_operator(character.triangles, V).to(self.device)
        principal = principal_path(store, self.latent_dim) if self.pca_path else None
        self.net_ = _build(V, C, tuple(self.conv_channels), self.hidden, self.latent_dim, principal).to(self.device)
        opt = torch.optim.Adam([p for p in self.net_.parameters() if p.requires_grad], lr=self.lr)
        sched = torch.optim.lr_scheduler.StepLR(opt, step_size=max(1, self.lr_step), gamma=self.lr_gamma)

        def batch(index):  # normalised on the fly: no normalised copy of the whole store
            return torch.from_numpy(store.normalized(index)).to(self.device)

        held_out = animation_frame_ids(N, 96)

        def reconstruction(err):  # the training loss's reconstruction term
            return err.abs().mean() if self.loss == "l1" else (err ** 2).mean()

        def check():  # deterministic reconstruction (codes = means) of a fixed subset of frames
            self.net_.eval()
            with torch.no_grad():
                tot = 0.0
                for s in range(0, len(held_out), _ENCODE_FRAMES):
                    xb = batch(held_out[s:s + _ENCODE_FRAMES])
                    err = self.net_.decode(self.net_.encode(xb, self.A_)[0]) - xb
                    tot += float(reconstruction(err).item()) * len(xb)
            return tot / len(held_out)

        self.losses_, self.checks_ = [], []
        best = None
        if self.keep_best:
            self.checks_.append(check())
            best = (0, copy.deepcopy(self.net_.state_dict()))
        bar = tqdm(total=self.epochs, desc=f"VAE {character.name}", leave=False, unit="epoch")
        for epoch in range(self.epochs):
            perm = rng.permutation(N)
            tot = rec_tot = 0.0
            self.net_.train()
            for s in range(0, N, self.batch_size):
                xb = batch(np.sort(perm[s:s + self.batch_size]))
                mu, logvar = self.net_.encode(xb, self.A_)
                z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
                err = self.net_.decode(z) - xb
                rec = reconstruction(err)
                kl = -0.5 * torch.mean(torch.sum(1 + logvar - mu ** 2 - logvar.exp(), dim=1))
                loss = rec + self.kl_weight * kl
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(xb)
                rec_tot += rec.item() * len(xb)
            sched.step()
            self.losses_.append(tot / N)
            self.log(f"vae/{character.name}/loss", tot / N, epoch)
            self.log(f"vae/{character.name}/l1", rec_tot / N, epoch)
            bar.set_postfix(l1=f"{rec_tot / N:.4f}", refresh=False)
            bar.update(1)
            if self.keep_best:
                self.checks_.append(check())
                if self.checks_[-1] < min(self.checks_[:-1]):
                    best = (epoch + 1, copy.deepcopy(self.net_.state_dict()))
                elif self.patience is not None and epoch + 1 - best[0] >= self.patience:
                    # no better check for `patience` epochs: the rest would add noise; the bar ends
                    # at the epochs run (it showed 1/4 and stopped there)
                    bar.total = epoch + 1
                    break
        bar.close()
        if best is not None:
            self.best_epoch_ = best[0]
            self.net_.load_state_dict(best[1])
            self.log(f"vae/{character.name}/best_epoch", best[0])
        self.net_.eval()
        self.latent_dim_ = self.latent_dim
        with torch.no_grad():
            step = _ENCODE_FRAMES
            return np.concatenate([self.net_.encode(batch(slice(s, s + step)), self.A_)[0].cpu().numpy()
                                   for s in range(0, N, step)] or [np.zeros((0, self.latent_dim), np.float32)])

    def _state(self):
        st = {f"net.{k}": v.detach().cpu().numpy() for k, v in self.net_.state_dict().items()}
        st.update(mean=np.asarray(self.mean_), scale=np.asarray(self.scale_, np.float64),
                  losses=np.asarray(self.losses_, np.float64), checks=np.asarray(self.checks_, np.float64),
                  best_epoch=np.asarray(getattr(self, "best_epoch_", -1), np.int64))
        return st

    def _restore(self, state, character):
        torch = _torch()
        V, C = character.n_vertices, self.features_.channels
        # the linear path's layers are in the state; zeros only give them their shapes
        principal = (np.zeros((self.latent_dim, V * C), np.float32),) * 2 if self.pca_path else None
        net = _build(V, C, tuple(self.conv_channels), self.hidden, self.latent_dim, principal)
        net.load_state_dict({k[4:]: torch.from_numpy(np.ascontiguousarray(v)) for k, v in state.items()
                             if k.startswith("net.")})
        self.net_ = net.to(self.device).eval()
        self.A_ = one_ring_operator(character.triangles, V).to(self.device)
        self.mean_, self.scale_ = state["mean"], float(state["scale"])
        self.losses_, self.checks_ = [float(x) for x in state["losses"]], [float(x) for x in state["checks"]]
        if int(state["best_epoch"]) >= 0:
            self.best_epoch_ = int(state["best_epoch"])
        self.latent_dim_ = self.latent_dim

    def _encode(self, F):
        torch = _torch()
        X = torch.tensor((F - self.mean_) / self.scale_, dtype=torch.float32, device=self.device)
        out = []
        with torch.no_grad():
            for s in range(0, len(X), _ENCODE_FRAMES):
                out.append(self.net_.encode(X[s:s + _ENCODE_FRAMES], self.A_)[0].cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, self.latent_dim), np.float32)

    def _decode(self, z):
        torch = _torch()
        with torch.no_grad():
            X = self.net_.decode(torch.tensor(z, dtype=torch.float32, device=self.device)).cpu().numpy()
        return X * self.scale_ + self.mean_
