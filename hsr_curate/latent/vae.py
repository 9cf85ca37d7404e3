"""The VAE core every retrieval encoder shares: fit, transform, persistence (sklearn-shaped).

Behaviour retrieval, Flow Retrieval and STRAP's image features all embed prior frames with a small
VAE trained on the prior; only the network and the input differ. :class:`LatentVAE` holds what is
common — per-dimension normalisation from the prior, the ELBO training loop (reconstruction + β·KL),
the posterior-mean ``transform`` with padded small blocks, ``save``/``load`` and a self-contained
``to_bytes`` blob for remote workers — and subclasses supply ``network(d_in)``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from hsr_curate.console import progress
from hsr_curate.errors import DataError

ENCODE_BATCH = 65536
#: blocks smaller than this are zero-padded: BLAS takes another code path for very few rows (GEMV),
#: whose float results differ in the last bits, and a frame's latent must not depend on its batch
MIN_BLOCK = 64


def vae_module(enc, dec):
    """A torch VAE over ``enc`` (input → 2 × latent numbers) and ``dec`` (latent → input).

    ``encode(x) -> (mu, logvar)``; ``forward(x) -> (reconstruction, mu, logvar)`` with the
    reparameterisation trick (noise from the ``.noise`` generator when set). Submodules are named
    ``enc`` / ``dec`` (the saved weights' keys).
    """
    import torch
    from torch import nn

    class VAE(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.enc, self.dec = enc, dec
            self.noise: torch.Generator | None = None  # the reparameterisation noise's generator

        def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            mu, logvar = self.enc(x).chunk(2, dim=-1)
            return mu, logvar.clamp(-10, 10)

        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            mu, logvar = self.encode(x)
            eps = torch.randn(mu.shape, generator=self.noise, dtype=mu.dtype)
            z = mu + eps * (0.5 * logvar).exp()
            return self.dec(z), mu, logvar

    return VAE()


class LatentVAE:
    """``fit(X)`` on prior features, ``transform(X) -> float32 [n, latent]`` (the posterior mean).

    ``params`` is a dataclass with at least ``latent``, ``kl_weight``, ``epochs``, ``batch_size``,
    ``lr`` and ``seed``; subclasses set ``params_cls`` and implement :meth:`network`.
    """

    params_cls: ClassVar[type]
    label: ClassVar[str] = "VAE"

    def __init__(self, params=None) -> None:
        self.params = params or self.params_cls()
        self.mean_: np.ndarray | None = None
        self.std_: np.ndarray | None = None
        self.model_ = None
        self.history_: list[float] = []

    def network(self, d_in: int):
        """A torch module with ``encode(x) -> (mu, logvar)`` and ``forward(x) -> (recon, mu, logvar)``."""
        raise NotImplementedError

    # -- fit ------------------------------------------------------------------------------------
    def stats(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalisation of the inputs: per dimension (subclasses may pool dimensions)."""
        return x.mean(0), x.std(0)

    def set_stats(self, mean: np.ndarray, std: np.ndarray) -> LatentVAE:
        self.mean_ = np.asarray(mean, np.float32)
        self.std_ = np.maximum(np.asarray(std, np.float32), 1e-6)  # constant dims stay finite
        return self

    def fit(
        self,
        x: np.ndarray,
        stats: tuple[np.ndarray, np.ndarray] | None = None,
        on_epoch: Callable[[int, float], None] | None = None,
    ) -> LatentVAE:
        """Train from scratch on ``x`` (a second ``fit`` forgets the first, as in sklearn).

        ``stats`` is the (mean, std) to normalise with when the caller knows better than ``x``
        (the whole prior, while ``x`` is a subsample). ``on_epoch(epoch, mean_loss)`` after each
        epoch (a progress bar, see :func:`fit_with_progress`). Every random draw comes from
        generators seeded by ``params.seed``, so torch's global RNG is left as it was.
        """
        import torch

        p = self.params
        x = np.asarray(x, np.float32)
        if len(x) == 0:
            raise DataError(f"{self.label}: no frames to train on")
        self.set_stats(*(self.stats(x) if stats is None else stats))
        self.history_ = []
        # init + reparameterisation noise: the same stream torch.manual_seed(seed) once gave them
        noise = torch.Generator().manual_seed(p.seed)
        model = self._init_network(x.shape[1], noise)
        gen = torch.Generator().manual_seed(p.seed)
        opt = torch.optim.Adam(model.parameters(), lr=p.lr)
        data = torch.from_numpy(self._norm(x))
        bs = min(p.batch_size, len(data))
        for epoch in range(p.epochs):
            perm = torch.randperm(len(data), generator=gen)
            total = 0.0
            for i in range(0, len(data) - bs + 1, bs):
                xb = data[perm[i : i + bs]]
                recon, mu, logvar = model(xb)
                rec = ((recon - xb) ** 2).sum(-1).mean()
                kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(-1)).mean()
                loss = rec + p.kl_weight * kl
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(xb)
            self.history_.append(total / max(1, (len(data) // bs) * bs))
            if on_epoch is not None:
                on_epoch(epoch, self.history_[-1])
        model.noise = None  # inference draws nothing; a loaded model has no generator either
        self.model_ = model.eval()
        return self

    def _init_network(self, d_in: int, gen):
        """:meth:`network` with torch's default init drawn from ``gen`` instead of the global RNG.

        Built on the meta device (drawing nothing), then every Linear / Conv is initialised in
        construction order exactly as its ``reset_parameters`` would (kaiming-uniform weight,
        uniform bias in ±1/sqrt(fan_in)), so the weights equal a global-seeded construction's.
        """
        import math

        import torch
        from torch import nn

        with torch.device("meta"):
            model = self.network(d_in)
        model = model.to_empty(device="cpu")
        for m in model.modules():
            if isinstance(m, (nn.Linear, nn.Conv1d, nn.Conv2d, nn.Conv3d)):
                nn.init.kaiming_uniform_(m.weight, a=math.sqrt(5), generator=gen)
                if m.bias is not None:
                    fan_in, _ = nn.init._calculate_fan_in_and_fan_out(m.weight)
                    bound = 1 / math.sqrt(fan_in) if fan_in > 0 else 0
                    nn.init.uniform_(m.bias, -bound, bound, generator=gen)
            elif [*m.parameters(recurse=False), *m.buffers(recurse=False)]:
                raise TypeError(f"{self.label}: no seeded init for {type(m).__name__}")
        model.noise = gen
        return model

    # -- transform ------------------------------------------------------------------------------
    def _norm(self, x: np.ndarray) -> np.ndarray:
        return ((np.asarray(x, np.float32) - self.mean_) / self.std_).astype(np.float32)

    def transform(self, x: np.ndarray) -> np.ndarray:
        import torch

        if self.model_ is None:
            raise RuntimeError(f"{type(self).__name__}.transform before fit/load")
        out = []
        with torch.inference_mode():
            for i in range(0, len(x), ENCODE_BATCH):
                xb = self._norm(x[i : i + ENCODE_BATCH])
                n = len(xb)
                if n < MIN_BLOCK:
                    xb = np.concatenate([xb, np.zeros((MIN_BLOCK - n, xb.shape[1]), np.float32)])
                mu, _ = self.model_.encode(torch.from_numpy(xb))
                out.append(mu.numpy()[:n])
        if not out:
            return np.zeros((0, self.params.latent), np.float32)
        return np.concatenate(out).astype(np.float32)

    # -- persistence ----------------------------------------------------------------------------
    def save(self, directory: Path) -> None:
        from safetensors.torch import save_file

        directory = Path(directory)
        save_file(self.model_.state_dict(), str(directory / "model.safetensors"))
        meta = {**self._meta(), "history": self.history_}
        (directory / "encoder.json").write_text(json.dumps(meta, indent=1))

    def to_bytes(self) -> bytes:
        """The fitted encoder as one self-contained blob (how it travels to remote workers).

        Weights and stats only (no loss history), so the blob — and every shard key derived from
        it — is the same whether the encoder was just trained or loaded from the cache.
        """
        from safetensors.torch import save

        weights = save({k: v.contiguous() for k, v in self.model_.state_dict().items()})
        return json.dumps(self._meta()).encode() + b"\n" + weights

    @classmethod
    def from_bytes(cls, blob: bytes):
        from safetensors.torch import load

        head, weights = blob.split(b"\n", 1)
        return cls._from_parts(json.loads(head), load(weights))

    @classmethod
    def load(cls, directory: Path):
        from safetensors.torch import load_file

        directory = Path(directory)
        meta = json.loads((directory / "encoder.json").read_text())
        enc = cls._from_parts(meta, load_file(str(directory / "model.safetensors")))
        enc.history_ = list(meta.get("history", []))
        return enc

    def _meta(self) -> dict[str, Any]:
        return {
            "params": asdict(self.params),
            "mean": self.mean_.tolist(),
            "std": self.std_.tolist(),
            "d_in": len(self.mean_),
        }

    @classmethod
    def _from_parts(cls, meta: dict, state_dict: dict):
        import torch

        params = cls.params_cls(**meta["params"])
        enc = cls(params).set_stats(np.array(meta["mean"]), np.array(meta["std"]))
        with torch.device("meta"):  # no init drawn from the global RNG: the weights are loaded
            model = enc.network(int(meta["d_in"]))
        model.load_state_dict(state_dict, assign=True)
        enc.model_ = model.eval()
        return enc


def fit_with_progress(enc: LatentVAE, x: np.ndarray, stats=None) -> LatentVAE:
    """``enc.fit`` with a rich bar on stderr (epochs, last loss): what the CLI's stages show."""
    p = enc.params
    with progress() as bar:
        task = bar.add_task(f"train {enc.label}", total=p.epochs, status="")
        return enc.fit(
            x, stats, on_epoch=lambda _, loss: bar.update(task, advance=1, status=f"loss {loss:.3f}")
        )
