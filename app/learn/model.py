"""The pose-correction network: Johns 2021's layout, 4 conv + 4 fully connected layers.

Baseline ("paper"): 4 x [3x3 conv (32, 64, 128, 256 channels, 'same' padding) -> ReLU -> 2x2 max-pool],
then FC 512 -> 256 -> 128 (each ReLU + dropout) -> 7 outputs: translation (3, normalised by the training
set's statistics) + quaternion (4, normalised on output). The paper gives the layer counts, not the
widths; these widths are the ones measured at 2.5 ms p50 batch-of-one at 64x64 on a 2-core CPU, inside
the controller's budget. The input side must be a multiple of 16 (four 2x poolings); the hidden FC widths
are ``[train] fc_widths``.

Options beyond the paper, named in the arch string ``paper+option+...``:
- ``coordconv``: two extra input channels holding the pixel's x and y in [-1, 1] (Liu et al. 2018), so
  the convolutions can see *where* a feature is, which is what a pose regressor needs.
- ``bn``: batch normalisation after each convolution.
- ``rot6d`` / ``yaw``: rotation head without the quaternion sign ambiguity (see ``rotations.py``);
  ``[train] yaw_symmetry_deg`` turns the yaw head into ``yaw/k`` for an object with a k-fold symmetry.

Measured on the same procedurally drawn data (bench/bench_learn.py, bench/RESULTS.md): ``rot6d`` beat
the paper's quaternion head on every run (2,800 samples, 40 epochs, 2 seeds: translation 1.59 -> 1.37
and 1.60 -> 1.46 mm, accuracy 0.97 -> 0.99; 1,400 samples, 15 epochs: the error halved), so the
[train] default is ``paper+rot6d``. Batch norm sped up early training (7.5 -> 5.2 mm at 15 epochs),
CoordConv barely moved it, and neither helped at convergence (coordconv+bn+rot6d 1.68 mm vs rot6d
1.46 mm); ``yaw`` is as good as ``rot6d`` but only for in-plane rotations.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from torch import nn

from app.errors import ConfigError
from app.learn.rotations import head_size, yaw_representation

ARCH_OPTIONS = ("coordconv", "bn", "rot6d", "yaw")


@dataclass(frozen=True)
class ArchSpec:
    """Everything needed to rebuild the network; stored in the model metadata."""

    input_size_px: int = 64
    conv_channels: tuple[int, ...] = (32, 64, 128, 256)
    kernel_size: int = 3
    fc_widths: tuple[int, ...] = (512, 256, 128)
    dropout: float = 0.1
    coordconv: bool = False
    batch_norm: bool = False
    rotation: str = "quat"
    options: tuple[str, ...] = field(default=())

    @property
    def name(self) -> str:
        return "+".join(("paper", *self.options))

    @property
    def rotation_dim(self) -> int:
        return head_size(self.rotation)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["name"] = self.name
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ArchSpec:
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__}
        for key in ("conv_channels", "fc_widths", "options"):
            if key in known:
                known[key] = tuple(known[key])
        return cls(**known)


def parse_arch(
    arch: str,
    input_size_px: int = 64,
    dropout: float = 0.1,
    fc_widths: tuple[int, ...] = ArchSpec.fc_widths,
    yaw_symmetry_deg: float = 0.0,
) -> ArchSpec:
    """``paper`` or ``paper+coordconv+bn+rot6d`` (any subset of the options) -> ArchSpec; with the yaw
    head, ``yaw_symmetry_deg`` (> 0) makes it the head of an object that repeats every so many degrees
    (the other heads ignore it: a profile states the object's symmetry once, for every family)."""
    tokens = [t.strip() for t in str(arch).split("+") if t.strip()]
    if tokens and tokens[0] == "paper":
        tokens = tokens[1:]
    unknown = [t for t in tokens if t not in ARCH_OPTIONS]
    if unknown:
        raise ConfigError(
            f"arch {arch!r}: unknown option {unknown[0]!r}; use 'paper' optionally followed by "
            f"+option from {', '.join(ARCH_OPTIONS)} (e.g. 'paper+coordconv')"
        )
    if "rot6d" in tokens and "yaw" in tokens:
        raise ConfigError(f"arch {arch!r}: choose one rotation head, rot6d or yaw, not both")
    if input_size_px % 16 or input_size_px < 16:
        raise ConfigError(
            f"input size {input_size_px} px is not a multiple of 16 (four 2x poolings); use 64 or 128"
        )
    options = tuple(o for o in ARCH_OPTIONS if o in tokens)  # canonical order
    rotation = "rot6d" if "rot6d" in options else "yaw" if "yaw" in options else "quat"
    if yaw_symmetry_deg > 0 and rotation == "yaw":  # the object's; the other heads do without it
        try:
            rotation = yaw_representation(yaw_symmetry_deg)
        except ValueError as exc:
            raise ConfigError(
                f"[train] yaw_symmetry_deg: {exc}; use a whole fraction of a turn (90 for a square, "
                "120 for a triangle), or 0 for none"
            ) from None
    return ArchSpec(
        input_size_px=int(input_size_px),
        dropout=float(dropout),
        fc_widths=tuple(int(w) for w in fc_widths),
        coordconv="coordconv" in options,
        batch_norm="bn" in options,
        rotation=rotation,
        options=options,
    )


class PoseNet(nn.Module):
    """Image (B, 3, S, S), normalised -> (translation (B, 3) normalised, rotation head (B, k))."""

    coords: torch.Tensor  # the coordconv buffer (registered only with spec.coordconv)

    def __init__(self, spec: ArchSpec):
        super().__init__()
        self.spec = spec
        size = spec.input_size_px
        layers: list[nn.Module] = []
        in_ch = 3 + (2 if spec.coordconv else 0)
        for out_ch in spec.conv_channels:
            pad = spec.kernel_size // 2
            layers.append(nn.Conv2d(in_ch, out_ch, spec.kernel_size, padding=pad, bias=not spec.batch_norm))
            if spec.batch_norm:
                layers.append(nn.BatchNorm2d(out_ch))
            layers += [nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            in_ch = out_ch
        self.features = nn.Sequential(*layers)
        side = size // 2 ** len(spec.conv_channels)
        fc: list[nn.Module] = [nn.Flatten()]
        width = in_ch * side * side
        for out_w in spec.fc_widths:
            fc += [nn.Linear(width, out_w), nn.ReLU(inplace=True), nn.Dropout(spec.dropout)]
            width = out_w
        fc.append(nn.Linear(width, 3 + spec.rotation_dim))
        self.head = nn.Sequential(*fc)
        if spec.coordconv:
            lin = torch.linspace(-1.0, 1.0, size)
            grid_y, grid_x = torch.meshgrid(lin, lin, indexing="ij")
            # not persistent: rebuilt from the spec, so the weights file holds learned values only
            self.register_buffer("coords", torch.stack([grid_x, grid_y])[None], persistent=False)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(translation, raw rotation head); ``decode_rotation`` normalises the head on output."""
        x = images
        if self.spec.coordconv:
            x = torch.cat([x, self.coords.expand(x.shape[0], -1, -1, -1)], dim=1)
        out = self.head(self.features(x))
        return out[:, :3], out[:, 3:]


def build_model(spec: ArchSpec) -> PoseNet:
    return PoseNet(spec)


def init_output_bias(net: PoseNet, rotation_target_mean: torch.Tensor) -> None:
    """Start the rotation outputs at the training targets' mean (translation targets have mean 0).

    Without it the first batches see a large constant error (a quaternion's w is ~1): its gradients
    fill Adam's second-moment estimate, which then throttles every layer for ~1,000 steps (beta2 =
    0.999) - on small datasets, most of the run.
    """
    last = net.head[-1]
    assert isinstance(last, nn.Linear)  # the head ends in the output layer
    with torch.no_grad():
        last.bias[:3].zero_()
        last.bias[3:] = rotation_target_mean.to(last.bias)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
