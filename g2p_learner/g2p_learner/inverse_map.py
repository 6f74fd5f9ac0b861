"""The inverse maps: one small MLP per leg from kinematics (q, q', q'') to its three activations.

Each leg has its own network: 6 inputs -> one hidden layer -> 3 outputs, with its own
weights and its own input scaler. The four networks are stored as stacked tensors
(leg x ...) and trained in one batched pass (``torch.baddbmm``): the loss is the sum of the
legs' mean squared errors and Adam works element-wise, so each leg's weights follow exactly
the updates they would get if trained alone, at a quarter of the Python overhead.

Inputs are scaled by their spread during babbling (centre and standard deviation of each
input, fixed once, from the babbling data); outputs are activations in 0..1. Training is
Adam on the (optionally weighted) mean squared error; a retrain after a trial warm-starts
from the current weights. At run time :meth:`InverseMaps.predict` evaluates the networks in
numpy, which for one tick is far cheaper than a call into torch.
"""
from __future__ import annotations

import os
import pickle
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from g2p_common import arrays
from g2p_common.arrays import clip
from g2p_learner.dataset import N_INPUTS, N_LEGS, N_OUTPUTS

HIDDEN_ACTIVATIONS = ("tanh", "sigmoid", "relu", "linear")
OUTPUT_ACTIVATIONS = ("linear", "sigmoid")
_BLOCK = 2048  # samples per block of predict_batch


@dataclass(frozen=True)
class MapConfig:
    """Architecture and training settings of the inverse maps.

    Attributes:
        hidden: neurons of the hidden layer (of each network, with an ensemble).
        ensemble: networks per leg, each with its own initial weights and mini-batch order,
            trained on the same data; the leg's map answers with their mean. Where the data
            are thin (short babbling, poses near the stops) single networks disagree, and
            their mean is steadier than any one of them.
        hidden_activation: ``tanh``, ``sigmoid``, ``relu`` or ``linear`` (the seed paper's: the
            network is then an affine map of its inputs).
        output_activation: ``linear`` (clipped to 0..1 at use) or ``sigmoid``.
        learning_rate: Adam's step size.
        batch_size: samples per mini-batch.
        epochs_babble: passes over the data when training from scratch after babbling.
        epochs_refine: passes over the data when retraining (warm-started) after a trial.
        max_steps_refine: cap on the mini-batch steps of one retrain (0 = no cap), so that
            retraining time stays bounded as data accumulate.
        weight_decay: L2 penalty on the weights (Adam's weight_decay).
        threads: torch intra-op threads for training (the machine is shared).
        clip_inputs: at run time, clip each input to the range it had in the babbling data
            (a network extrapolates badly; a large feedback term would otherwise leave the
            region the map was trained on).
        clip_quantile: the babbling range runs from this quantile to 1 - this quantile of the
            babbling inputs (0 = from the smallest to the largest), so that the maps are not
            asked where their data thin out.
    """

    hidden: int = 32
    ensemble: int = 1
    hidden_activation: str = "tanh"
    output_activation: str = "linear"
    learning_rate: float = 3e-3
    batch_size: int = 256
    epochs_babble: int = 30
    epochs_refine: int = 5
    max_steps_refine: int = 2000
    weight_decay: float = 0.0
    threads: int = 1
    clip_inputs: bool = True
    clip_quantile: float = 0.0

    def validate(self) -> None:
        """Raise ValueError with the reason for a setting that cannot work."""
        if not 1 <= self.hidden <= 4096:
            raise ValueError(f"hidden must be in 1..4096, got {self.hidden}")
        if not 1 <= self.ensemble <= 16:
            raise ValueError(f"ensemble must be in 1..16, got {self.ensemble}")
        if self.hidden_activation not in HIDDEN_ACTIVATIONS:
            raise ValueError(f"hidden_activation must be one of {HIDDEN_ACTIVATIONS}, got {self.hidden_activation!r}")
        if self.output_activation not in OUTPUT_ACTIVATIONS:
            raise ValueError(f"output_activation must be one of {OUTPUT_ACTIVATIONS}, got {self.output_activation!r}")
        if not 0 < self.learning_rate < 1:
            raise ValueError(f"learning_rate must be in (0, 1), got {self.learning_rate}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.epochs_babble < 1 or self.epochs_refine < 0:
            raise ValueError(f"epochs_babble must be >= 1 and epochs_refine >= 0, got "
                             f"{self.epochs_babble}, {self.epochs_refine}")
        if not 0 <= self.clip_quantile < 0.5:
            raise ValueError(f"clip_quantile must be in [0, 0.5), got {self.clip_quantile}")
        if self.max_steps_refine < 0 or self.weight_decay < 0 or self.threads < 1:
            raise ValueError("max_steps_refine and weight_decay must be >= 0 and threads >= 1")


def _output_layer(h: torch.Tensor, w2: torch.Tensor, b2: torch.Tensor) -> torch.Tensor:
    """``b2 + h @ w2`` for h (rows, b, hidden) and w2 (rows, hidden, 3), returned as its transpose
    (rows, 3, b): a product with 3 rows (and the small factor copied contiguous) runs 3-4x faster
    than one with 3 columns here."""
    return torch.baddbmm(b2.transpose(1, 2), w2.transpose(1, 2).contiguous(), h.transpose(1, 2))


def _np_act(name: str, x: np.ndarray) -> np.ndarray:
    if name == "tanh":
        return np.tanh(x)
    if name == "sigmoid":
        return 0.5 * (1.0 + np.tanh(0.5 * x))
    if name == "linear":
        return x
    return np.maximum(x, 0.0)


def _torch_act(name: str, x: torch.Tensor) -> torch.Tensor:
    if name == "tanh":
        # tanh(x) = 2 sigmoid(2x) - 1: the same function (to float32 rounding), and 4x faster
        # than torch.tanh on this CPU build (0.13 against 0.57 ms for 4 x 512 x 64 values).
        s = torch.sigmoid(x * 2.0)
        return s * 2.0 - 1.0 if torch.is_grad_enabled() else s.mul_(2.0).sub_(1.0)  # in place without autograd
    if name == "sigmoid":
        return torch.sigmoid(x)
    if name == "linear":
        return x
    return torch.relu(x)


class InverseMaps:
    """Four per-leg MLPs (or ensembles of them) with their input scalers.

    The networks are stacked along the first axis of each weight tensor, member by member:
    row ``k * 4 + leg`` is member ``k`` of ``leg``; every row is trained on its own leg's data
    and reaches only its own weights.

    Args:
        config: architecture and training settings.
        seed: seed of the initial weights and of the mini-batch order.

    Raises:
        ValueError: for an invalid configuration.
    """

    def __init__(self, config: MapConfig, seed: int = 0) -> None:
        config.validate()
        self.config = config
        self.seed = int(seed)
        self._gen = torch.Generator().manual_seed(self.seed)
        h = config.hidden
        self._members = config.ensemble
        rows = N_LEGS * self._members
        # PyTorch's default Linear init: U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
        b_in, b_hid = 1.0 / np.sqrt(N_INPUTS), 1.0 / np.sqrt(h)
        self.params = {
            "w1": self._uniform((rows, N_INPUTS, h), b_in),
            "b1": self._uniform((rows, 1, h), b_in),
            "w2": self._uniform((rows, h, N_OUTPUTS), b_hid),
            "b2": self._uniform((rows, 1, N_OUTPUTS), b_hid),
        }
        self.x_mean = np.zeros((N_LEGS, N_INPUTS))
        self.x_std = np.ones((N_LEGS, N_INPUTS))
        self.x_lo = np.full((N_LEGS, N_INPUTS), -np.inf)
        self.x_hi = np.full((N_LEGS, N_INPUTS), np.inf)
        self.fitted_scaler = False
        self.trained = False
        self._opt: torch.optim.Adam | None = None
        self._np: dict[str, np.ndarray] = {}
        self._refresh_numpy()

    def _uniform(self, shape: tuple[int, ...], bound: float) -> torch.Tensor:
        t = (torch.rand(shape, generator=self._gen, dtype=torch.float32) * 2.0 - 1.0) * bound
        return t.requires_grad_(True)

    # ------------------------------------------------------------------ scaling
    def fit_scaler(self, X: np.ndarray, weights: np.ndarray | None = None) -> None:
        """Fix the input scaler from data (the babbling set): centre and spread of each input.

        Args:
            X: (4, n, 6) inputs.
            weights: (4, n) or (n,) sample weights; samples of weight 0 do not count.

        Raises:
            ValueError: if X has the wrong shape or fewer than two samples.
        """
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[0] != N_LEGS or X.shape[2] != N_INPUTS or X.shape[1] < 2:
            raise ValueError(f"scaler needs inputs of shape ({N_LEGS}, n>=2, {N_INPUTS}), got {X.shape}")
        w = np.ones(X.shape[:2]) if weights is None else np.broadcast_to(np.asarray(weights, float), X.shape[:2])
        w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
        self.x_mean = np.einsum("ln,lni->li", w, X)
        std = np.sqrt(np.einsum("ln,lni->li", w, (X - self.x_mean[:, None, :]) ** 2))
        self.x_std = np.where(std > 1e-9, std, 1.0)
        for li in range(N_LEGS):
            used = X[li][w[li] > 0] if np.any(w[li] > 0) else X[li]
            qt = self.config.clip_quantile
            self.x_lo[li], self.x_hi[li] = np.quantile(used, qt, axis=0), np.quantile(used, 1.0 - qt, axis=0)
        self.fitted_scaler = True
        self._refresh_numpy()

    # ------------------------------------------------------------------ training
    def fit(self, X: np.ndarray, Y: np.ndarray, weights: np.ndarray | None = None, *,
            warm_start: bool = True, epochs: int | None = None, max_steps: int = 0,
            min_steps: int = 0, step_size: float = 0.0, threads: int = 0,
            weight_decay: float | None = None, decoupled_decay: float = 0.0) -> tuple[float, float]:
        """Train on (X, Y); return (final weighted MSE over all data, seconds taken).

        Args:
            X: (4, n, 6) inputs (unscaled).
            Y: (4, n, 3) target activations.
            weights: (n,) per-sample weights shared by the legs, or (4, n) per leg (None = all 1).
            warm_start: keep the current weights and Adam state; False re-initialises both.
            epochs: passes over the data (default: config.epochs_babble for a cold start,
                config.epochs_refine for a warm one).
            max_steps: cap on mini-batch steps (0 = none).
            min_steps: at least this many mini-batch steps, rounded up to whole epochs (0 = none);
                ``max_steps`` still caps them.
            step_size: Adam's step size for this training (0 = ``config.learning_rate``).
            threads: torch threads for this training (0 = ``config.threads``).
            weight_decay: Adam's weight decay for this training (None = ``config.weight_decay``).
                It is added to the gradient, so Adam scales it with the gradient's running size.
            decoupled_decay: a decay applied apart from the gradient, as AdamW does, for this
                training only: before every step each weight is scaled by
                ``1 - step size x decoupled_decay`` (0 = none).

        Raises:
            ValueError: on mismatched shapes, a step size or decay out of range or when the
                scaler was never fitted.
        """
        if threads < 0:
            raise ValueError(f"threads must be >= 0, got {threads}")
        torch.set_num_threads(threads or self.config.threads)
        try:
            return self._fit(X, Y, weights, warm_start, epochs, max_steps, min_steps, step_size, weight_decay,
                             decoupled_decay)
        finally:
            if threads:
                torch.set_num_threads(self.config.threads)

    def _fit(self, X, Y, weights, warm_start, epochs, max_steps, min_steps, step_size,
             weight_decay, decoupled_decay) -> tuple[float, float]:
        t0 = time.perf_counter()
        X = np.asarray(X, dtype=np.float64)
        Y = np.asarray(Y, dtype=np.float64)
        n = X.shape[1] if X.ndim == 3 else -1
        if X.shape != (N_LEGS, n, N_INPUTS) or Y.shape != (N_LEGS, n, N_OUTPUTS) or n < 1:
            raise ValueError(f"expected X ({N_LEGS}, n, {N_INPUTS}) and Y ({N_LEGS}, n, {N_OUTPUTS}) with n >= 1, "
                             f"got {X.shape} and {Y.shape}")
        if not self.fitted_scaler:
            raise ValueError("fit_scaler(babbling inputs) must be called before the first fit")
        if not 0 <= step_size < 1:
            raise ValueError(f"step_size must be in [0, 1), got {step_size}")
        if weight_decay is None:
            weight_decay = self.config.weight_decay
        if not (np.isfinite(weight_decay) and 0 <= weight_decay < 1):
            raise ValueError(f"weight_decay must be in [0, 1), got {weight_decay}")
        lr = step_size if step_size > 0 else self.config.learning_rate
        if not (np.isfinite(decoupled_decay) and decoupled_decay >= 0 and lr * decoupled_decay < 1):
            raise ValueError(f"decoupled_decay must be >= 0 with step size x decoupled_decay < 1, "
                             f"got {decoupled_decay} (step size {lr})")
        shrink = 1.0 - lr * decoupled_decay
        w = np.ones((N_LEGS, n)) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.ndim == 1 and w.size == n:
            w = np.broadcast_to(w, (N_LEGS, n))
        if w.shape != (N_LEGS, n) or np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ValueError(f"weights must be ({n},) or ({N_LEGS}, {n}) finite values >= 0, got shape {w.shape}")
        if np.any(w.sum(axis=1) <= 0):
            raise ValueError("every leg needs some samples with weight > 0")
        if not warm_start:
            self.reset_weights()
        if epochs is None:
            epochs = self.config.epochs_refine if self.trained else self.config.epochs_babble
        xs = torch.as_tensor((X - self.x_mean[:, None, :]) / self.x_std[:, None, :], dtype=torch.float32)
        ys = torch.as_tensor(Y, dtype=torch.float32)
        ws = torch.as_tensor(np.ascontiguousarray(w), dtype=torch.float32)
        if self._opt is None:
            self._opt = self._adam()
        for group in self._opt.param_groups:  # the Adam state (moments) carries over; step and decay may change
            group["lr"] = lr
            group["weight_decay"] = float(weight_decay)
        bs = min(self.config.batch_size, n)
        steps_per_epoch = max(1, n // bs)
        total = epochs * steps_per_epoch
        if min_steps > 0:
            total = max(total, -(-min_steps // steps_per_epoch) * steps_per_epoch)  # in whole epochs
        if max_steps > 0:
            total = min(total, max_steps)
        step, m = 0, self._members
        params = list(self.params.values())
        # Inputs, targets and weights side by side, one row per (leg, sample): a mini-batch of
        # every network is then one gather. Row leg * n + i is sample i of that leg.
        table = torch.cat([xs, ys, ws.unsqueeze(2)], dim=2).reshape(N_LEGS * n, N_INPUTS + N_OUTPUTS + 1)
        leg_rows = torch.arange(N_LEGS).mul_(n).repeat(m).unsqueeze(1)  # (rows, 1), network by network
        while step < total:
            # One order of the samples per member (ensemble members differ in it too).
            perms = [torch.randperm(n, generator=self._gen) for _ in range(m)]
            for k in range(steps_per_epoch):
                if step >= total:
                    break
                idx = torch.cat([perm[k * bs:(k + 1) * bs] for perm in perms])
                rows = (leg_rows + idx.view(m, 1, -1).expand(m, N_LEGS, -1).reshape(m * N_LEGS, -1)).view(-1)
                batch = table.index_select(0, rows).view(m * N_LEGS, -1, N_INPUTS + N_OUTPUTS + 1)
                self._set_gradients(batch[..., :N_INPUTS], batch[..., N_INPUTS:-1], batch[..., -1])
                if shrink != 1.0:  # AdamW's order: the decay, then the step from the gradient
                    with torch.no_grad():
                        for p in params:
                            p.mul_(shrink)
                self._opt.step()
                step += 1
        self.trained = True
        self._refresh_numpy()
        return self._training_loss(xs, ys, ws), time.perf_counter() - t0

    def set_config(self, config: MapConfig) -> None:
        """Take new training and run-time settings; the architecture must stay the same.

        Raises:
            ValueError: if hidden size or activations differ from the maps' own.
        """
        config.validate()
        arch = ("hidden", "ensemble", "hidden_activation", "output_activation")
        if any(getattr(config, a) != getattr(self.config, a) for a in arch):
            raise ValueError(f"these maps have {', '.join(f'{a}={getattr(self.config, a)!r}' for a in arch)}; "
                             f"settings with another architecture need new maps (babble again)")
        if self._opt is not None and (config.learning_rate != self.config.learning_rate
                                      or config.weight_decay != self.config.weight_decay):
            for group in self._opt.param_groups:
                group["lr"], group["weight_decay"] = config.learning_rate, config.weight_decay
        self.config = config
        self._refresh_numpy()

    def reset_weights(self) -> None:
        """Re-initialise the weights and the optimiser from the seed (the scaler is kept)."""
        mean, std, fitted = self.x_mean, self.x_std, self.fitted_scaler
        self.__init__(self.config, self.seed)
        self.x_mean, self.x_std, self.fitted_scaler = mean, std, fitted
        self._refresh_numpy()

    def _batch_loss(self, xs: torch.Tensor, ys: torch.Tensor, ws: torch.Tensor) -> torch.Tensor:
        """The training objective on a mini-batch of every network (rows as the weights'): per
        network the weighted mean over samples of the mean squared error over the 3 outputs,
        summed over the networks (each network's weights only reach its own term)."""
        err = ((self._forward(xs) - ys) ** 2).mean(dim=2)  # (rows, b)
        return ((err * ws).sum(dim=1) / ws.sum(dim=1).clamp_min(1e-12)).sum()

    def _training_loss(self, xs: torch.Tensor, ys: torch.Tensor, ws: torch.Tensor) -> float:
        """:meth:`loss` on the tensors the fit already built, in float32 and in blocks: cheaper
        than the float64 pass of :meth:`loss`, and equal to it to about 1e-6 relative."""
        num = torch.zeros(N_LEGS, dtype=torch.float64)
        m = self._members
        with torch.no_grad():
            for a in range(0, xs.shape[1], 8192):
                block = slice(a, a + 8192)
                out = self._forward(xs[:, block].repeat(m, 1, 1) if m > 1 else xs[:, block])
                if m > 1:
                    out = out.view(m, N_LEGS, *out.shape[1:]).mean(dim=0)  # the maps' answer
                err = ((out - ys[:, block]) ** 2).mean(dim=2)
                num += (err * ws[:, block]).sum(dim=1, dtype=torch.float64)
        return float((num / ws.sum(dim=1, dtype=torch.float64).clamp_min(1e-12)).mean())

    def _set_gradients(self, xs: torch.Tensor, ys: torch.Tensor, ws: torch.Tensor) -> None:
        """The gradient of :meth:`_batch_loss` into each parameter's ``.grad``, written out by hand.

        Two layers need a dozen tensor operations; autograd's graph, built and walked at every
        step, cost as much as the arithmetic at this size (600 steps of 512 samples: 2.1-2.6 s
        with it, 1.3-1.5 s without, with the fused Adam, on the 2-core machine). The test suite
        checks these against autograd for every activation.
        """
        p, cfg = self.params, self.config
        with torch.no_grad():
            z = torch.baddbmm(p["b1"], xs, p["w1"])  # (rows, b, h)
            h = _torch_act(cfg.hidden_activation, z)
            out_t = _output_layer(h, p["w2"], p["b2"])  # (rows, 3, b): the outputs, transposed
            if cfg.output_activation == "sigmoid":
                out_t = torch.sigmoid(out_t)
            # d loss / d out = 2 (out - y) / 3 * w / sum(w), per network.
            scale = ws * (2.0 / N_OUTPUTS) / ws.sum(dim=1, keepdim=True).clamp_min(1e-12)
            d_out_t = (out_t - ys.transpose(1, 2)).mul_(scale.unsqueeze(1))
            if cfg.output_activation == "sigmoid":
                d_out_t.mul_(out_t * (1.0 - out_t))
            p["w2"].grad = torch.bmm(d_out_t, h).transpose(1, 2).contiguous()
            p["b2"].grad = d_out_t.sum(dim=2).unsqueeze(1)
            d_z = torch.bmm(d_out_t.transpose(1, 2), p["w2"].transpose(1, 2))  # d loss / d h
            if cfg.hidden_activation == "tanh":
                d_z.mul_(1.0 - h * h)
            elif cfg.hidden_activation == "sigmoid":
                d_z.mul_(h * (1.0 - h))
            elif cfg.hidden_activation != "linear":
                d_z.mul_(z > 0)
            p["w1"].grad = torch.bmm(xs.transpose(1, 2), d_z)
            p["b1"].grad = d_z.sum(dim=1, keepdim=True)

    def _adam(self) -> torch.optim.Adam:
        # fused: one kernel per parameter instead of a dozen, the same update (element-wise).
        return torch.optim.Adam(list(self.params.values()), lr=self.config.learning_rate,
                                weight_decay=self.config.weight_decay, fused=True)

    def _forward(self, xs: torch.Tensor) -> torch.Tensor:
        p = self.params
        hid = _torch_act(self.config.hidden_activation, torch.baddbmm(p["b1"], xs, p["w1"]))
        out = _output_layer(hid, p["w2"], p["b2"]).transpose(1, 2)
        return torch.sigmoid(out) if self.config.output_activation == "sigmoid" else out

    def loss(self, X: np.ndarray, Y: np.ndarray, weights: np.ndarray | None = None) -> float:
        """Weighted mean squared error of the maps on (X, Y), averaged over legs and outputs."""
        pred = self.predict_batch(X, clip=False)
        err = ((pred - np.asarray(Y)) ** 2).mean(axis=2)  # (4, n)
        if weights is None:
            return float(err.mean())
        w = np.broadcast_to(np.asarray(weights, dtype=np.float64), err.shape)
        return float(np.mean((err * w).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-12)))

    # ------------------------------------------------------------------ prediction
    def _refresh_numpy(self) -> None:
        with torch.no_grad():
            self._np = {k: v.detach().numpy().astype(np.float64) for k, v in self.params.items()}
        self._np["inv_std"] = 1.0 / self.x_std
        self._np["mean"] = self.x_mean.copy()
        self._np["lo"] = self.x_lo.copy()
        self._np["hi"] = self.x_hi.copy()

    def predict_batch(self, X: np.ndarray, clip: bool = True, clip_inputs: bool = False) -> np.ndarray:
        """Activations for many inputs: X (4, n, 6) -> (4, n, 3), clipped to 0..1 if ``clip``.

        With ``clip_inputs`` (and ``config.clip_inputs``) the inputs are first clipped to their
        babbling range, as :meth:`predict` does.

        Evaluated in blocks of ``_BLOCK`` samples, so that the hidden layer's values stay in the
        cache instead of filling (and first page-faulting) a (4, n, hidden) array: 5-10x faster
        for the fit's final loss over a whole data set. Each sample goes through the same
        operations; the BLAS library may pick another kernel for another number of rows, which
        can change the last bit of a value (as the size of an unblocked batch also can).
        """
        p, m = self._np, self._members
        X = np.asarray(X, dtype=np.float64)
        if clip_inputs and self.config.clip_inputs:
            X = arrays.clip(X, p["lo"][:, None, :], p["hi"][:, None, :])  # (the argument clip hides the function)
        out = np.empty((*X.shape[:2], N_OUTPUTS))
        for a in range(0, X.shape[1], _BLOCK):
            xs = (X[:, a:a + _BLOCK] - p["mean"][:, None, :]) * p["inv_std"][:, None, :]
            if m > 1:
                xs = np.tile(xs, (m, 1, 1))
            hid = _np_act(self.config.hidden_activation, xs @ p["w1"] + p["b1"])
            o = hid @ p["w2"] + p["b2"]
            if self.config.output_activation == "sigmoid":
                o = _np_act("sigmoid", o)
            out[:, a:a + _BLOCK] = o.reshape(m, N_LEGS, *o.shape[1:]).mean(axis=0) if m > 1 else o
        return np.clip(out, 0.0, 1.0) if clip else out

    def _one_tick(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hidden layer and answer (before its clip to 0..1) of every network for one tick's
        inputs x (4, 6), first clipped to their babbling range if ``config.clip_inputs``.
        Rows are member-major: (members x 4, hidden) and (members x 4, 3)."""
        p, m = self._np, self._members
        if self.config.clip_inputs:
            x = clip(x, p["lo"], p["hi"])
        xs = (x - p["mean"]) * p["inv_std"]
        if m > 1:
            xs = np.tile(xs, (m, 1))
        hid = _np_act(self.config.hidden_activation, np.einsum("li,lih->lh", xs, p["w1"]) + p["b1"][:, 0])
        out = np.einsum("lh,lho->lo", hid, p["w2"]) + p["b2"][:, 0]
        if self.config.output_activation == "sigmoid":
            out = _np_act("sigmoid", out)
        return hid, out

    def predict_slopes(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The maps' answer for one tick before its clip to 0..1, and its slopes.

        Args:
            x: (4, 6) per-leg inputs, clipped to their babbling range as :meth:`predict` does.

        Returns:
            (answer (4, 3), slopes (4, 3, 6)): d answer / d input of the networks at the
            (clipped) input, in the inputs' own units; for an ensemble, of the mean.
        """
        p, m = self._np, self._members
        hid, out = self._one_tick(x)
        name = self.config.hidden_activation
        rate = (1.0 - hid * hid if name == "tanh" else hid * (1.0 - hid) if name == "sigmoid"
                else np.ones_like(hid) if name == "linear" else (hid > 0.0) * 1.0)
        inv_std = np.tile(p["inv_std"], (m, 1)) if m > 1 else p["inv_std"]
        slopes = np.matmul(p["w1"] * rate[:, None, :], p["w2"]).transpose(0, 2, 1) * inv_std[:, None, :]
        if self.config.output_activation == "sigmoid":
            slopes *= (out * (1.0 - out))[:, :, None]
        if m > 1:
            out = out.reshape(m, N_LEGS, N_OUTPUTS).mean(axis=0)
            slopes = slopes.reshape(m, N_LEGS, N_OUTPUTS, N_INPUTS).mean(axis=0)
        return out, slopes

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Activations for one tick: x (4, 6) per-leg kinematics -> (4, 3), clipped to 0..1.

        Inputs are first clipped to their babbling range if ``config.clip_inputs``.
        """
        _, out = self._one_tick(x)
        if self._members > 1:
            out = out.reshape(self._members, N_LEGS, N_OUTPUTS).mean(axis=0)
        return clip(out, 0.0, 1.0)

    # ------------------------------------------------------------------ persistence
    def state(self) -> dict:
        """Everything needed to rebuild the maps (weights, scaler, optimiser state, settings)."""
        return {
            "config": asdict(self.config),
            "seed": self.seed,
            "params": {k: v.detach().clone() for k, v in self.params.items()},
            "x_mean": torch.as_tensor(self.x_mean),
            "x_std": torch.as_tensor(self.x_std),
            "x_lo": torch.as_tensor(self.x_lo),
            "x_hi": torch.as_tensor(self.x_hi),
            "fitted_scaler": self.fitted_scaler,
            "trained": self.trained,
            "optimizer": None if self._opt is None else self._opt.state_dict(),
            "generator": self._gen.get_state(),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the maps to ``path`` (atomically: a temporary file, then rename)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(self.state(), tmp)
        os.replace(tmp, path)

    @classmethod
    def from_state(cls, state: dict) -> InverseMaps:
        """Rebuild maps from :meth:`state`'s output."""
        # Settings since removed (clip_margin, always 0 when it was there) are left out.
        known = {f.name for f in fields(MapConfig)}
        maps = cls(MapConfig(**{k: v for k, v in state["config"].items() if k in known}), int(state["seed"]))
        with torch.no_grad():
            for k, v in state["params"].items():
                maps.params[k].copy_(v)
        maps.x_mean = state["x_mean"].numpy().astype(np.float64)
        maps.x_std = state["x_std"].numpy().astype(np.float64)
        maps.x_lo = state["x_lo"].numpy().astype(np.float64)
        maps.x_hi = state["x_hi"].numpy().astype(np.float64)
        maps.fitted_scaler = bool(state["fitted_scaler"])
        maps.trained = bool(state["trained"])
        if state.get("optimizer") is not None:
            maps._opt = maps._adam()
            maps._opt.load_state_dict(state["optimizer"])
            for group in maps._opt.param_groups:  # maps saved before the fused update take it too
                group["fused"] = True
        if state.get("generator") is not None:
            maps._gen.set_state(state["generator"])
        maps._refresh_numpy()
        return maps

    @classmethod
    def load(cls, path: str | os.PathLike) -> InverseMaps:
        """Read maps written by :meth:`save`.

        Raises:
            FileNotFoundError: if the file is missing.
            ValueError: if it does not hold inverse maps.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no inverse maps at {path}")
        try:
            state = torch.load(path, weights_only=True)
            return cls.from_state(state)
        except (KeyError, TypeError, RuntimeError, EOFError, pickle.UnpicklingError) as exc:
            raise ValueError(f"{path} does not hold inverse maps ({exc})") from exc
