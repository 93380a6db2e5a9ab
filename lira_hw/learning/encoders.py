"""Per-sensor autoencoders (torch): the latent code of a view is the input of that sensor's GP.

Both are small MLPs on the flattened view (64-32 hidden units for the 130-beam scan, 256-64 for the
32x32 image): on a CPU they train on a few thousand views in seconds, where a convolutional one took
20 s and more. The latent layer ends in tanh, so GP inputs stay in [-1, 1] whatever the sensor
(``learning.latent_squash``; an encoder file says whether it does).
Training is seeded and single-threaded, so the same data and seed give the same weights.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from lira_hw.errors import PolicyError

SENSORS = ("lidar", "camera")
FORMAT = 1


class _Autoencoder(nn.Module):
    """Encoder and decoder for one sensor's view, on inputs standardised by the training data.

    Without the standardisation the image AE sat at the mean image for tens of epochs.
    """

    HIDDEN: ClassVar[dict[str, tuple[int, ...]]] = {"lidar": (64, 32), "camera": (256, 64)}

    def __init__(self, sensor: str, input_shape: tuple[int, ...], latent: int, squash: bool = True) -> None:
        super().__init__()
        if sensor not in self.HIDDEN:
            raise ValueError(f"unknown sensor {sensor!r}; known: {', '.join(SENSORS)}")
        self.input_shape = input_shape
        size = math.prod(input_shape)
        down = (size, *self.HIDDEN[sensor], latent)
        self.register_buffer("offset", torch.zeros(size))
        self.register_buffer("scale", torch.ones(size))
        self.encoder = nn.Sequential(*_layers(down), *([nn.Tanh()] if squash else []))
        self.decoder = nn.Sequential(*_layers(down[::-1]))

    def standardise_by(self, views: torch.Tensor) -> None:
        """Centre and scale inputs by the mean and spread of ``views``."""
        flat = views.flatten(1)
        self.offset.copy_(flat.mean(0))
        self.scale.copy_(flat.std(0) + 1e-3)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder((x.flatten(1) - self.offset) / self.scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (self.decoder(self.encode(x)) * self.scale + self.offset).unflatten(1, self.input_shape)


def _layers(sizes: tuple[int, ...]) -> list[nn.Module]:
    """Linear layers through ``sizes`` with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers += [nn.Linear(a, b)] + ([nn.ReLU()] if i < len(sizes) - 2 else [])
    return layers


@dataclass
class TrainReport:
    """How a training run went: epochs, final training MSE, wall time [s]."""

    epochs: int
    loss: float
    seconds: float


class Encoder:
    """A trained autoencoder for one sensor: ``encode`` maps a batch of views to latent codes."""

    def __init__(self, sensor: str, input_shape: tuple[int, ...], latent: int, squash: bool = True) -> None:
        self.sensor = sensor
        self.input_shape = tuple(int(v) for v in input_shape)
        self.latent = int(latent)
        self.squash = bool(squash)
        self.net = _Autoencoder(sensor, self.input_shape, self.latent, self.squash).eval()
        self.report: TrainReport | None = None

    def encode(self, views: np.ndarray) -> np.ndarray:
        """Latent codes (N x latent, float64) of a batch of views (N x input_shape)."""
        with torch.inference_mode():
            return self.net.encode(self._tensor(views)).numpy().astype(np.float64)

    def reconstruct(self, views: np.ndarray) -> np.ndarray:
        """The decoded views (N x input_shape), to judge the code."""
        with torch.inference_mode():
            return self.net(self._tensor(views)).numpy().astype(np.float64)

    def reconstruction_error(self, views: np.ndarray) -> float:
        """Mean squared reconstruction error over a batch of views."""
        return float(np.mean((self.reconstruct(views) - np.asarray(views)) ** 2))

    def save(self, path: str | Path) -> None:
        """Weights and shape metadata in one torch file."""
        meta = {"format": FORMAT, "sensor": self.sensor, "input_shape": list(self.input_shape)}
        meta |= {"latent": self.latent, "squash": self.squash}
        torch.save({**meta, "state_dict": self.net.state_dict()}, Path(path))

    @classmethod
    def load(cls, path: str | Path) -> Encoder:
        """Read a file written by ``save``; a missing, foreign or broken file raises ``PolicyError``."""
        try:
            data = torch.load(Path(path), weights_only=True)
        except FileNotFoundError:
            raise PolicyError(f"encoder file {path} is missing") from None
        except Exception as exc:
            raise PolicyError(f"encoder file {path} is not readable: {exc}") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise PolicyError(f"encoder file {path}: format {got!r}, this version reads {FORMAT}")
        try:
            shape, squash = tuple(data["input_shape"]), bool(data.get("squash", True))  # older files: tanh
            encoder = cls(data["sensor"], shape, int(data["latent"]), squash)
            encoder.net.load_state_dict(data["state_dict"])
        except (KeyError, ValueError, RuntimeError) as exc:
            raise PolicyError(f"encoder file {path} does not match its metadata: {exc}") from None
        return encoder

    def _tensor(self, views: np.ndarray) -> torch.Tensor:
        array = np.asarray(views, dtype=np.float32)
        if array.shape[1:] != self.input_shape:
            raise ValueError(f"{self.sensor} views must be N x {self.input_shape}, got {array.shape}")
        return torch.from_numpy(array)


def train_encoder(
    sensor: str,
    views: np.ndarray,
    latent: int,
    *,
    seed: int = 0,
    epochs: int = 20,
    batch_size: int = 64,
    lr: float = 1e-3,
    squash: bool = True,
) -> Encoder:
    """Train a ``sensor`` autoencoder on ``views`` (N x shape, in [0, 1]) with MSE and Adam.

    Seeded and single-threaded: the same views and seed give the same weights.
    """
    views = np.asarray(views, dtype=np.float32)
    if views.ndim < 2 or len(views) < 2:
        raise ValueError(f"need a batch of at least 2 views, got shape {views.shape}")
    start = time.perf_counter()
    with _deterministic(seed):
        encoder = Encoder(sensor, views.shape[1:], latent, squash)
        net = encoder.net.train()
        data = torch.from_numpy(views)
        net.standardise_by(data)
        optimiser = torch.optim.Adam(net.parameters(), lr=lr)
        generator = torch.Generator().manual_seed(seed)
        loss = torch.tensor(0.0)
        for _ in range(epochs):
            for rows in torch.randperm(len(data), generator=generator).split(batch_size):
                batch = data[rows]
                optimiser.zero_grad()
                loss = nn.functional.mse_loss(net(batch), batch)
                loss.backward()
                optimiser.step()
        net.eval()
    encoder.report = TrainReport(epochs, encoder.reconstruction_error(views), time.perf_counter() - start)
    return encoder


def single_threaded() -> None:
    """Run forward passes on one thread: for a few small layers at 5 Hz that is fastest, and an idle
    intra-op pool only spins between ticks (it took half the teach node's CPU)."""
    torch.set_num_threads(1)


@contextlib.contextmanager
def _deterministic(seed: int) -> Iterator[None]:
    """Seed torch and use one thread for the block; restore the thread count after."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
