"""The networks: the paper's validity MLP and our residual predictor, with input normalisation."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from learn.compiled_features import CompiledFastFeatures
from learn.fast_distances import FastDistances
from learn.features import (
    CONTACT_FEATURES,
    DISTANCE_SCALES_M,
    contact_features,
    distance_feature_count,
    distance_features,
    fast_feature_count,
    fast_features,
)
from toolkit.geometry.torch_distances import TorchDistances
from toolkit.geometry.torch_kinematics import TorchKinematics

RESIDUAL_TARGETS: tuple[str, ...] = (
    "log10_residual_pos_m",
    "log10_residual_rot_rad",
    "min_distance_m",
    "rom_margin_rad",
)


FEATURES: tuple[str, ...] = ("capsule", "contact", "distance", "fast", "joints")
DISTANCE_KINDS: tuple[str, ...] = ("capsule", "distance", "fast")  # features with pair distances
INFERENCE_BATCH = 8192  # states per batch of `CheckerNet.probability` / `predict`


@dataclass(frozen=True)
class NetConfig:
    """Architecture.

    Attributes:
        hidden: Hidden layer sizes (the paper: 128, 128, 64).
        dropout: Dropout after each hidden layer (the paper: 0.05).
        features: ``joints``: the 10 normalised joint angles (the paper); ``contact``: those plus
            forward-kinematics features of the scene (joint origins, grasp-frame errors; see
            `learn.features.contact_features`); ``distance``: those plus the signed distances of
            every collision pair at three scales (see `learn.features.distance_features`);
            ``capsule``: those plus the same scales of the batched validity test's conservative
            distances of the pairs most often near contact (`learn.features.capsule_distances`:
            cheaper, and never above coal's); ``fast``: the joint angles, their sines and
            cosines, the contact features, the world positions of the capsule model's segment
            ends and the scales of cheap pair distances (`learn.fast_distances`: capsules, and
            exact tables of the robot's self-pairs), all in float32 (`learn.features.
            fast_features`). All but ``joints`` are single-scene checkers.
    """

    hidden: tuple[int, ...] = (128, 128, 64)
    dropout: float = 0.05
    features: str = "joints"

    def __post_init__(self) -> None:
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout must lie in [0, 1), got {self.dropout}")
        if self.features not in FEATURES:
            raise ValueError(f"features must be one of {FEATURES}, got {self.features!r}")


class Dropout(nn.Dropout):
    """`nn.Dropout` drawing its masks from ``generator`` (the default generator if ``None``)."""

    def __init__(self, p: float, generator: torch.Generator | None = None) -> None:
        super().__init__(p)
        self.generator = generator

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # the arithmetic of F.dropout on CPU
        if not self.training or self.p == 0:
            return x
        keep = torch.empty_like(x).bernoulli_(1 - self.p, generator=self.generator)
        return x * keep.div_(1 - self.p)


def mlp(
    n_in: int, n_out: int, config: NetConfig, generator: torch.Generator | None
) -> nn.Sequential:
    """ReLU MLP with dropout after every hidden layer; its initialisation (`nn.Linear`'s
    default) and dropout masks are drawn from ``generator``."""
    widths = (n_in, *config.hidden, n_out)
    layers: list[nn.Module] = []
    for w_in, w_out in itertools.pairwise(widths):
        layer = nn.utils.skip_init(nn.Linear, w_in, w_out)
        nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=generator)
        bound = 1 / math.sqrt(w_in)
        nn.init.uniform_(layer.bias, -bound, bound, generator=generator)
        layers += [layer, nn.ReLU(), Dropout(config.dropout, generator)]
    return nn.Sequential(*layers[:-2])


class Normalizer(nn.Module):
    """Maps states from their joint bounds to [-1, 1] (and back)."""

    def __init__(self, x_lower: np.ndarray, x_upper: np.ndarray) -> None:
        super().__init__()
        lo = torch.as_tensor(np.asarray(x_lower), dtype=torch.float32)
        hi = torch.as_tensor(np.asarray(x_upper), dtype=torch.float32)
        if lo.shape != (10,) or hi.shape != (10,) or not torch.all(hi > lo):
            raise ValueError("joint bounds must be (10,) with upper > lower")
        self.register_buffer("centre", 0.5 * (hi + lo))
        self.register_buffer("half_range", 0.5 * (hi - lo))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.centre) / self.half_range

    def inverse(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.half_range + self.centre


class CheckerNet(nn.Module):
    """Validity logit (the paper's MLP) and standardised residual predictions (a second MLP)."""

    def __init__(
        self,
        x_lower: np.ndarray,
        x_upper: np.ndarray,
        config: NetConfig,
        kinematics: TorchKinematics | None = None,
        distances: TorchDistances | FastDistances | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        if (config.features != "joints") != (kinematics is not None):
            raise ValueError("contact and distance features need the scene's kinematics")
        if (config.features in DISTANCE_KINDS) != (distances is not None):
            raise ValueError(
                "distance and capsule features need the scene's collision geometry, others none"
            )
        self.config = config
        self.normalizer = Normalizer(x_lower, x_upper)
        self.kinematics = kinematics
        self.distances = distances
        if (config.features == "fast") != isinstance(distances, FastDistances):
            raise ValueError("fast features need FastDistances, others TorchDistances")
        n_in = 10 + (CONTACT_FEATURES if kinematics is not None else 0)
        n_in += distance_feature_count(distances.pairs) if distances is not None else 0
        if isinstance(distances, FastDistances):
            n_in = 10 + fast_feature_count(distances)
        # `inference_inputs`' kernel, and the identity and version of the buffers it copied
        self._compiled: tuple[tuple, CompiledFastFeatures] | None = None
        self.classifier = mlp(n_in, 1, config, generator)
        self.regressor = mlp(n_in, len(RESIDUAL_TARGETS), config, generator)
        self.register_buffer("target_mean", torch.zeros(len(RESIDUAL_TARGETS)))
        self.register_buffer("target_std", torch.ones(len(RESIDUAL_TARGETS)))

    def inputs(self, x: torch.Tensor) -> torch.Tensor:
        """The network input of states ``x`` (N, 10) [rad] (a function of ``x`` alone)."""
        dtype = self.classifier[0].weight.dtype
        z = self.normalizer(x).to(dtype)
        if self.kinematics is None:
            return z
        if isinstance(self.distances, FastDistances):
            return fast_features(self.kinematics, self.distances, x, z).to(dtype)
        x64 = x.to(torch.float64)
        poses = self.kinematics.poses(x64)
        parts = [z, contact_features(self.kinematics, x64, poses).to(dtype)]
        if self.distances is not None:
            distances = self.distances(poses)
            parts.append(distance_features(distances).to(dtype))
        return torch.cat(parts, dim=1)

    def heads(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Validity logit (N,) and standardised residuals (N, 4) from network inputs ``z``."""
        return self.classifier(z).squeeze(-1), self.regressor(z)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.heads(self.inputs(x))

    def unstandardise(self, standard: torch.Tensor) -> torch.Tensor:
        """Residual predictions in their units (see `RESIDUAL_TARGETS`) from standardised ones."""
        return standard * self.target_std + self.target_mean

    def residuals(self, x: torch.Tensor) -> torch.Tensor:
        """Predicted residuals in their units (see `RESIDUAL_TARGETS`), differentiable."""
        return self.unstandardise(self.regressor(self.inputs(x)))

    def inference_inputs(self, x: np.ndarray, compiled: bool = True) -> torch.Tensor:
        """`inputs` of states ``x`` (N, 10) [rad] (NumPy) without gradients: for ``fast``
        features from the compiled kernel (`learn.compiled_features`, built on first use and
        again whenever a buffer of the geometry changed) unless ``compiled`` is false, for the
        others (and then) from `inputs`."""
        if not (compiled and isinstance(self.distances, FastDistances)):
            return self.inputs(torch.as_tensor(x, dtype=torch.float64))
        assert self.kinematics is not None
        fd = self.distances
        # (the modules' buffer dicts, not `buffers()`: that walk costs more than the kernel on
        # one state)
        geometry = [*self.normalizer._buffers.values(), *self.kinematics._buffers.values()]
        geometry += [*fd._buffers.values(), fd._sb_points, fd._sb_frame, fd._sb_half, fd._sb_radius]
        version = tuple((t.data_ptr(), t._version) for t in geometry)
        if self._compiled is None or self._compiled[0] != version:  # built, or rebuilt
            kernel = CompiledFastFeatures(
                self.kinematics,
                fd,
                self.normalizer.centre.numpy(),
                self.normalizer.half_range.numpy(),
                DISTANCE_SCALES_M,
            )
            self._compiled = (version, kernel)
        return torch.from_numpy(self._compiled[1](x)).to(self.classifier[0].weight.dtype)

    def probability(
        self, x: np.ndarray, batch: int = INFERENCE_BATCH, compiled: bool = True
    ) -> np.ndarray:
        """Validity probabilities (N,) of states ``x`` (N, 10) [rad], the classifier alone (the
        residual head is not evaluated), in evaluation mode, in batches of ``batch`` states,
        on `inference_inputs` (``compiled``: see there)."""
        if self.training:  # eval() walks every module: skip it on the per-state path
            self.eval()
        if len(x) == 0:
            return np.zeros(0)
        probs = []
        with torch.inference_mode():
            for i in range(0, len(x), batch):
                z = self.inference_inputs(x[i : i + batch], compiled)
                probs.append(torch.sigmoid(self._evaluate(self.classifier, z)[:, 0]).numpy())
        return np.concatenate(probs).astype(float)

    @staticmethod
    def _evaluate(layers: nn.Sequential, z: torch.Tensor) -> torch.Tensor:
        """``layers(z)`` in evaluation mode, layer by layer without the modules' call machinery
        (dropout is the identity there): on one state that machinery costs more than the
        arithmetic."""
        for layer in layers:
            if isinstance(layer, nn.Linear):
                z = torch.addmm(layer.bias, z, layer.weight.T)
            elif isinstance(layer, nn.ReLU):
                z = torch.relu(z)
            elif not isinstance(layer, nn.Dropout):  # any other layer, as it is
                z = layer(z)
        return z

    def predict(self, x: np.ndarray, batch: int = INFERENCE_BATCH) -> tuple[np.ndarray, np.ndarray]:
        """Validity probabilities (N,) and residuals (N, 4) of states ``x`` (N, 10) [rad], in
        evaluation mode and batches of ``batch`` states, on `inference_inputs`."""
        if self.training:
            self.eval()
        if len(x) == 0:
            return np.zeros(0), np.zeros((0, len(RESIDUAL_TARGETS)))
        probs, res = [], []
        with torch.inference_mode():
            for i in range(0, len(x), batch):
                logit, standard = self.heads(self.inference_inputs(x[i : i + batch]))
                probs.append(torch.sigmoid(logit).numpy())
                res.append(self.unstandardise(standard).numpy())
        return np.concatenate(probs).astype(float), np.concatenate(res).astype(float)
