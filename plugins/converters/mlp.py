"""Converter ``mlp``: the seed's latent-to-latent MLP (Wang et al. 2023, Table 2)."""
from __future__ import annotations

import numpy as np

from framework.interfaces import Converter
from framework.registry import register


@register("converter", "mlp")
class MLPConverter(Converter):
    """d -> hidden x layers -> d2 multilayer perceptron trained with MSE on paired codes.

    Codes are standardised on the way in and out (the two latent spaces have their own scales).

    Args:
        hidden: width of each hidden layer (100 in the seed).
        layers: number of hidden layers (5).
        epochs: training epochs (50).
        lr: Adam learning rate (1e-4), times ``lr_gamma`` every ``lr_step`` epochs (0.6, 10).
        batch_size: pairs per step.
        weight_decay: L2 on the weights.
        linear_path: fit the least-squares linear map first and train the MLP on what it leaves
            (its last layer starts at zero): a code outside the training mixes (one shape at
            weight 1, where the pairs are mixes of many) still maps as the linear part says.
        device: "cpu" or "cuda".
        seed: torch seed.
        cache_dir: where fits are kept (:meth:`framework.interfaces.Converter.fit`): a second fit
            of the same codes and settings takes the stored weights instead of training (None:
            the default cache, the run's ``cache_dir=``; "off": always train).
    """

    def __init__(self, hidden: int = 100, layers: int = 5, epochs: int = 50, lr: float = 1e-4,
                 lr_step: int = 10, lr_gamma: float = 0.6, batch_size: int = 30,
                 weight_decay: float = 0.0, linear_path: bool = False, device: str = "cpu", seed: int = 0,
                 cache_dir: str | None = None):
        self.hidden = hidden
        self.layers = layers
        self.epochs = epochs
        self.lr = lr
        self.lr_step = lr_step
        self.lr_gamma = lr_gamma
        self.batch_size = batch_size
        self.weight_decay = weight_decay
        self.linear_path = linear_path
        self.device = device
        self.seed = seed
        self.cache_dir = cache_dir

    def _net(self, d_in: int, d_out: int):
        import torch

        mods, d = [], d_in
        for _ in range(self.layers):
            mods += [torch.nn.Linear(d, self.hidden), torch.nn.ReLU()]
            d = self.hidden
        mods.append(torch.nn.Linear(d, d_out))
        return torch.nn.Sequential(*mods).to(self.device)

    def _fit(self, zs, zt):
        import torch
        from tqdm.auto import tqdm

        torch.manual_seed(self.seed)
        rng = np.random.default_rng(self.seed)
        self.in_ = (zs.mean(0), zs.std(0) + 1e-6)
        self.out_ = (zt.mean(0), zt.std(0) + 1e-6)
        X = torch.tensor((zs - self.in_[0]) / self.in_[1], dtype=torch.float32, device=self.device)
        Xn, Yn = (zs - self.in_[0]) / self.in_[1], (zt - self.out_[0]) / self.out_[1]
        self.linear_ = None
        if self.linear_path:  # ridge, tiny: codes are standardised
            X1 = np.hstack([Xn, np.ones((len(Xn), 1))]).astype(np.float64)
            self.linear_ = np.linalg.solve(X1.T @ X1 + 1e-6 * len(X1) * np.eye(X1.shape[1]), X1.T @ Yn).astype(np.float32)
            Yn = Yn - self._linear(Xn)
        Y = torch.tensor(Yn, dtype=torch.float32, device=self.device)
        self.net_ = self._net(zs.shape[1], zt.shape[1])
        if self.linear_path:
            with torch.no_grad():
                self.net_[-1].weight.zero_()
                self.net_[-1].bias.zero_()
        opt = torch.optim.Adam(self.net_.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        sched = torch.optim.lr_scheduler.StepLR(opt, step_size=max(1, self.lr_step), gamma=self.lr_gamma)
        self.losses_ = []
        for epoch in tqdm(range(self.epochs), desc="MLP converter", leave=False, unit="epoch"):
            perm = rng.permutation(len(X))
            tot = 0.0
            for s in range(0, len(X), self.batch_size):
                b = perm[s:s + self.batch_size]
                loss = torch.mean((self.net_(X[b]) - Y[b]) ** 2)
                opt.zero_grad()
                loss.backward()
                opt.step()
                tot += loss.item() * len(b)
            sched.step()
            self.losses_.append(tot / len(X))
            self.log("converter/mse", tot / len(X), epoch)
        self.net_.eval()

    def _state(self):
        st = {f"net.{k}": v.detach().cpu().numpy() for k, v in self.net_.state_dict().items()}
        st.update(in_mean=self.in_[0], in_std=self.in_[1], out_mean=self.out_[0], out_std=self.out_[1],
                  losses=np.asarray(self.losses_, np.float64))
        if self.linear_ is not None:
            st["linear"] = self.linear_
        return st

    def _restore(self, state):
        import torch

        self.in_ = (state["in_mean"], state["in_std"])
        self.out_ = (state["out_mean"], state["out_std"])
        self.linear_ = state.get("linear")
        self.net_ = self._net(len(self.in_[0]), len(self.out_[0]))
        self.net_.load_state_dict({k[4:]: torch.from_numpy(np.ascontiguousarray(v)) for k, v in state.items()
                                   if k.startswith("net.")})
        self.net_.eval()
        self.losses_ = [float(x) for x in state["losses"]]

    def _predict(self, zs):
        import torch

        with torch.no_grad():
            x = torch.tensor((zs - self.in_[0]) / self.in_[1], dtype=torch.float32, device=self.device)
            y = self.net_(x).cpu().numpy()
        if self.linear_ is not None:
            y = y + self._linear(x.cpu().numpy())
        return y * self.out_[1] + self.out_[0]

    def _linear(self, x):
        return (x @ self.linear_[:-1] + self.linear_[-1]).astype(np.float32)
