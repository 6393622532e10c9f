"""Training-time augmentation on resized [0, 1] image batches (before normalisation): the one path.

:class:`Augmentation` holds every ``[train] augment_*`` setting (``Augmentation.from_config``) and is
what training calls on each batch; evaluation and inference never call it. Each augmentation is off at
0 and draws per image from the ``torch.Generator`` it is given, so a seed gives the same run. Applied
in this order (photometric, then optics, then sensor and codec, then geometry):

* ``colour``: the combined jitter (contrast, per-channel gain, brightness offset), as before;
* ``brightness``: one exposure-like gain per image; ``contrast``: about the image's mean;
* ``gamma``: ``x ** g``, g log-uniform in [1 / (1 + gamma), 1 + gamma];
* ``hue_deg``: a rotation of the chroma plane (I, Q of YIQ) that keeps the luma;
* ``blur_sigma_px``: a Gaussian blur, sigma uniform in [0, this] input pixels (under 0.4 px it barely
  changes an image);
* ``noise_std``: Gaussian pixel noise;
* ``jpeg_quality``: a JPEG-like codec in torch (batched, on any device): YCbCr, the chroma halved
  (4:2:0), 8x8 block DCT, coefficients rounded to the standard quantisation tables at a quality drawn
  in [this, 100] (the entropy coding is lossless: left out). Within about 1 grey level of libjpeg
  (bench/RESULTS.md). The blocks are 8 *input* pixels, so at 32-64 px this is coarser than a camera's
  MJPEG, whose blocks the 10x downscale to the input mostly averages away;
* ``erase_p``: random erasing: with this chance a rectangle of 2-20 % of the image (aspect 0.3-3.3)
  is filled with uniform noise;
* ``shift_px``: an integer shift of up to this many pixels, borders replicated. It moves the image
  without changing its label, so it teaches tolerance to small camera-mount errors at the cost of some
  label noise (a shift looks like a translation): keep it to a pixel or two.

With ``[train] input_norm = "per_image"`` a gain or an offset over the whole image drops out of the
network input again, so ``brightness`` and ``contrast`` (and the global part of ``colour``) then change
almost nothing; gamma, hue, the per-channel gains and the rest still do.

The draws of an augmentation happen only when it is on, and the three older ones (colour, noise,
shift) draw in their old order, so a run with only those reproduces what it did before.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F

if TYPE_CHECKING:
    from app.config.schema import TrainConfig

ERASE_AREA = (0.02, 0.2)  # share of the image one erased rectangle covers
ERASE_ASPECT = (0.3, 3.3)  # its height / width


@dataclass(frozen=True)
class Augmentation:
    """Every augmentation's strength (0 = off); calling it augments a batch. Units as in [train]."""

    colour: float = 0.0
    brightness: float = 0.0
    contrast: float = 0.0
    gamma: float = 0.0
    hue_deg: float = 0.0
    blur_sigma_px: float = 0.0
    noise_std: float = 0.0
    jpeg_quality: int = 0
    erase_p: float = 0.0
    shift_px: int = 0

    @classmethod
    def from_config(cls, cfg: TrainConfig) -> Augmentation:
        """The augmentation a ``[train]`` section asks for: each field from ``augment_<field>``."""
        return cls(**{f.name: getattr(cfg, f"augment_{f.name}") for f in dataclasses.fields(cls)})

    @property
    def active(self) -> bool:
        return any(getattr(self, f.name) > 0 for f in dataclasses.fields(self))

    def __call__(self, images: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """An augmented copy of ``images`` (B, 3, S, S) in [0, 1] (``images`` itself when all are off)."""
        if not self.active:
            return images
        draw = _Draws(generator, images.shape[0], images.device)
        x = images.clone()
        if self.colour > 0:
            x = _colour(x, draw, self.colour)
        if self.brightness > 0:
            x = x * draw.uniform(1, 1, 1, lo=1 - self.brightness, hi=1 + self.brightness)
        if self.contrast > 0:
            mean = x.mean(dim=(1, 2, 3), keepdim=True)
            x = (x - mean) * draw.uniform(1, 1, 1, lo=1 - self.contrast, hi=1 + self.contrast) + mean
        if self.gamma > 0:
            log_g = math.log1p(self.gamma)
            g = draw.uniform(1, 1, 1, lo=-log_g, hi=log_g).exp()
            x = x.clamp(1e-8, 1.0).log_().mul_(g).exp_()  # x ** g, 2.5x faster than pow on the CPU
        if self.hue_deg > 0:
            x = _hue(x, draw.uniform(lo=-math.radians(self.hue_deg), hi=math.radians(self.hue_deg)))
        if self.blur_sigma_px > 0:
            x = _blur(x, draw.uniform(lo=0.0, hi=self.blur_sigma_px), self.blur_sigma_px)
        if self.noise_std > 0:
            x = x + draw.normal(*x.shape[1:]) * self.noise_std
        if self.jpeg_quality > 0:
            x = _jpeg(x, draw.integers(self.jpeg_quality, 100))
        if self.erase_p > 0:
            x = _erase(x, draw, self.erase_p)
        if self.shift_px > 0:
            x = _shift(x, generator, self.shift_px)
        return x.clamp_(0.0, 1.0)


def augment_batch(
    images: torch.Tensor,
    generator: torch.Generator,
    colour: float = 0.0,
    noise_std: float = 0.0,
    shift_px: int = 0,
    **more: Any,
) -> torch.Tensor:
    """``Augmentation(colour=..., noise_std=..., shift_px=..., **more)(images, generator)``."""
    return Augmentation(colour=colour, noise_std=noise_std, shift_px=shift_px, **more)(images, generator)


class _Draws:
    """Per-image random draws from one generator, moved to the batch's device."""

    def __init__(self, generator: torch.Generator, batch: int, device: torch.device):
        self.generator, self.batch, self.device = generator, batch, device

    def uniform(self, *shape: int, lo: float, hi: float) -> torch.Tensor:
        r = torch.rand(self.batch, *shape, generator=self.generator, device=self.generator.device)
        return (lo + (hi - lo) * r).to(self.device)

    def normal(self, *shape: int) -> torch.Tensor:
        shape_all = (self.batch, *shape)
        return torch.randn(shape_all, generator=self.generator, device=self.generator.device).to(self.device)

    def integers(self, lo: int, hi: int) -> torch.Tensor:
        """(B,) integers in [lo, hi]."""
        r = torch.randint(lo, hi + 1, (self.batch,), generator=self.generator, device=self.generator.device)
        return r.to(self.device)


def _colour(x: torch.Tensor, draw: _Draws, colour: float) -> torch.Tensor:
    """The combined jitter: contrast about the image mean, a gain per channel, a brightness offset."""
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    contrast = draw.uniform(1, 1, 1, lo=1 - colour, hi=1 + colour)
    gain = draw.uniform(3, 1, 1, lo=1 - colour, hi=1 + colour)
    brightness = draw.uniform(1, 1, 1, lo=-colour / 2, hi=colour / 2)
    return ((x - mean) * contrast + mean) * gain + brightness


# RGB -> YIQ (NTSC); the hue turns the (I, Q) plane
_RGB_TO_YIQ = torch.tensor(
    [[0.299, 0.587, 0.114], [0.595716, -0.274453, -0.321263], [0.211456, -0.522591, 0.311135]],
    dtype=torch.float64,
)
_YIQ_TO_RGB = torch.linalg.inv(_RGB_TO_YIQ)


def _hue(x: torch.Tensor, angle_rad: torch.Tensor) -> torch.Tensor:
    """Rotate each image's chroma by its angle: one 3x3 colour matrix per image."""
    c, s = angle_rad.double().cos(), angle_rad.double().sin()
    rot = torch.zeros((x.shape[0], 3, 3), dtype=torch.float64, device=x.device)
    rot[:, 0, 0] = 1.0
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = c, -s, s, c
    to_yiq, to_rgb = _RGB_TO_YIQ.to(x.device), _YIQ_TO_RGB.to(x.device)
    matrix = (to_rgb @ rot @ to_yiq).to(x.dtype)
    return _colour_matrix(matrix, x)


def _colour_matrix(matrix: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``matrix`` (3, 3) or (B, 3, 3) applied to every pixel's RGB (a matrix product: einsum and a 1x1
    convolution are several times slower on the CPU)."""
    b, c, h, w = x.shape
    return (matrix @ x.reshape(b, c, h * w)).view(b, -1, h, w)


def _blur(x: torch.Tensor, sigma_px: torch.Tensor, max_sigma_px: float) -> torch.Tensor:
    """Separable Gaussian blur, one sigma per image (a sigma near 0 leaves its image as it is)."""
    b, c, h, w = x.shape
    radius = max(1, min(math.ceil(3.0 * max_sigma_px), min(h, w) - 1))
    d = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    two_var = (2.0 * sigma_px.to(x.dtype) ** 2).clamp_min(1e-6)
    kernel = torch.exp(-(d[None, :] ** 2) / two_var[:, None])
    kernel = (kernel / kernel.sum(dim=1, keepdim=True)).repeat_interleave(c, dim=0)  # (B * C, K)
    y = F.pad(x.reshape(1, b * c, h, w), (radius, radius, radius, radius), mode="replicate")
    y = F.conv2d(y, kernel.view(b * c, 1, 1, -1), groups=b * c)
    y = F.conv2d(y, kernel.view(b * c, 1, -1, 1), groups=b * c)
    return y.view(b, c, h, w)


# The JPEG standard's example quantisation tables (ITU-T T.81, Annex K), luma and chroma
_JPEG_LUMA = torch.tensor(
    [
        [16, 11, 10, 16, 24, 40, 51, 61],
        [12, 12, 14, 19, 26, 58, 60, 55],
        [14, 13, 16, 24, 40, 57, 69, 56],
        [14, 17, 22, 29, 51, 87, 80, 62],
        [18, 22, 37, 56, 68, 109, 103, 77],
        [24, 35, 55, 64, 81, 104, 113, 92],
        [49, 64, 78, 87, 103, 121, 120, 101],
        [72, 92, 95, 98, 112, 100, 103, 99],
    ],
    dtype=torch.float32,
)
_JPEG_CHROMA = torch.full((8, 8), 99.0)
_JPEG_CHROMA[:4, :4] = torch.tensor(
    [[17, 18, 24, 47], [18, 21, 26, 66], [24, 26, 56, 99], [47, 66, 99, 99]], dtype=torch.float32
)
_RGB_TO_YCBCR = torch.tensor(
    [[0.299, 0.587, 0.114], [-0.168736, -0.331264, 0.5], [0.5, -0.418688, -0.081312]], dtype=torch.float64
)
_YCBCR_TO_RGB = torch.linalg.inv(_RGB_TO_YCBCR)


def _dct_matrix(n: int = 8) -> torch.Tensor:
    """The orthonormal DCT-II matrix: coefficients = D @ block @ D.T."""
    k = torch.arange(n, dtype=torch.float64)[:, None]
    i = torch.arange(n, dtype=torch.float64)[None, :]
    d = torch.cos(math.pi * (2 * i + 1) * k / (2 * n)) * math.sqrt(2.0 / n)
    d[0] /= math.sqrt(2.0)
    return d


_DCT8 = _dct_matrix(8)
# the 2-D transform of a flattened 8x8 block (row-major) as one 64x64 matrix: coefficients = block @ this
_DCT8x8 = torch.kron(_DCT8, _DCT8).T.contiguous()


def jpeg_tables(quality: torch.Tensor) -> torch.Tensor:
    """(B,) qualities 1-100 -> (B, 3, 8, 8) quantisation steps for Y, Cb, Cr (the IJG quality scaling)."""
    q = quality.to(torch.float32).clamp(1, 100)
    scale = torch.where(q < 50, 5000.0 / q, 200.0 - 2.0 * q)[:, None, None, None]
    base = torch.stack([_JPEG_LUMA, _JPEG_CHROMA, _JPEG_CHROMA]).to(quality.device)[None]
    return torch.floor((base * scale + 50.0) / 100.0).clamp(1.0, 255.0)


def _jpeg(x: torch.Tensor, quality: torch.Tensor) -> torch.Tensor:
    """Encode-decode each image with its quality: YCbCr, the chroma halved (4:2:0), 8x8 DCT coefficients
    rounded to the quantisation steps, the chroma brought back up (bilinear), 8-bit RGB."""
    h, w = x.shape[-2:]
    ycc = _colour_matrix(_RGB_TO_YCBCR.to(x.device, x.dtype), x * 255.0)
    steps = jpeg_tables(quality).to(x.dtype)
    luma = _quantise_blocks(ycc[:, :1] - 128.0, steps[:, :1]) + 128.0  # level shift; chroma is centred
    down_h, down_w = (_halving(n).to(x.device, x.dtype) for n in (h, w))
    chroma = _quantise_blocks(down_h @ ycc[:, 1:] @ down_w.T, steps[:, 1:])
    up_h, up_w = (_bilinear(n // 2 + n % 2, n).to(x.device, x.dtype) for n in (h, w))
    rgb = _colour_matrix(_YCBCR_TO_RGB.to(x.device, x.dtype), torch.cat([luma, up_h @ chroma @ up_w.T], 1))
    return torch.round(rgb.clamp(0.0, 255.0)) / 255.0  # a decoder hands out 8-bit pixels


@functools.lru_cache(maxsize=32)
def _halving(n: int) -> torch.Tensor:
    """(ceil(n / 2), n): the mean of each pair of samples (the last one repeated when n is odd)."""
    m = torch.zeros(((n + 1) // 2, n), dtype=torch.float64)
    for j in range(m.shape[0]):
        m[j, 2 * j] += 0.5
        m[j, min(2 * j + 1, n - 1)] += 0.5
    return m


@functools.lru_cache(maxsize=32)
def _bilinear(n_in: int, n_out: int) -> torch.Tensor:
    """(n_out, n_in): linear interpolation between sample centres, edges held (F.interpolate's bilinear,
    align_corners=False), as a matrix."""
    m = torch.zeros((n_out, n_in), dtype=torch.float64)
    for i in range(n_out):
        src = min(max((i + 0.5) * n_in / n_out - 0.5, 0.0), n_in - 1.0)
        i0 = math.floor(src)
        i1, frac = min(i0 + 1, n_in - 1), src - i0
        m[i, i0] += 1.0 - frac
        m[i, i1] += frac
    return m


def _quantise_blocks(planes: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) planes, (B, C, 8, 8) steps: each 8x8 block's DCT rounded to the steps, and back."""
    b, c, h, w = planes.shape
    ph, pw = -h % 8, -w % 8
    if ph or pw:  # edge blocks are filled by repeating the edge, as encoders do
        planes = F.pad(planes, (0, pw, 0, ph), mode="replicate")
    hb, wb = planes.shape[2] // 8, planes.shape[3] // 8
    # (B, C, hb * wb, 64): each block flattened, so the transform is one matrix product
    blocks = planes.reshape(b, c, hb, 8, wb, 8).permute(0, 1, 2, 4, 3, 5).reshape(b, c, hb * wb, 64)
    dct = _DCT8x8.to(planes.device, planes.dtype)
    step = steps.reshape(b, c, 1, 64)
    coeffs = torch.round((blocks @ dct) / step) * step
    blocks = (coeffs @ dct.T).reshape(b, c, hb, wb, 8, 8).permute(0, 1, 2, 4, 3, 5)
    return blocks.reshape(b, c, hb * 8, wb * 8)[:, :, :h, :w]


def _erase(x: torch.Tensor, draw: _Draws, p: float) -> torch.Tensor:
    """With probability ``p`` per image, one rectangle filled with uniform noise."""
    _, c, h, w = x.shape
    hit = draw.uniform(lo=0.0, hi=1.0) < p
    area = draw.uniform(lo=ERASE_AREA[0], hi=ERASE_AREA[1]) * (h * w)
    aspect = draw.uniform(lo=math.log(ERASE_ASPECT[0]), hi=math.log(ERASE_ASPECT[1])).exp()
    eh = torch.sqrt(area * aspect).round().clamp(1, h)
    ew = torch.sqrt(area / aspect).round().clamp(1, w)
    y0 = torch.floor(draw.uniform(lo=0.0, hi=1.0) * (h - eh + 1))
    x0 = torch.floor(draw.uniform(lo=0.0, hi=1.0) * (w - ew + 1))
    rows = torch.arange(h, device=x.device, dtype=eh.dtype)[None, :]
    cols = torch.arange(w, device=x.device, dtype=ew.dtype)[None, :]
    in_rows = (rows >= y0[:, None]) & (rows < (y0 + eh)[:, None])  # (B, H)
    in_cols = (cols >= x0[:, None]) & (cols < (x0 + ew)[:, None])  # (B, W)
    mask = in_rows[:, :, None] & in_cols[:, None, :] & hit[:, None, None]
    fill = draw.uniform(c, h, w, lo=0.0, hi=1.0).to(x.dtype)
    return torch.where(mask[:, None], fill, x)


def _shift(x: torch.Tensor, generator: torch.Generator, shift_px: int) -> torch.Tensor:
    """Per-sample integer shift, borders filled by replicating the edge pixels."""
    size = x.shape[-1]
    padded = F.pad(x, (shift_px,) * 4, mode="replicate")
    offsets = torch.randint(
        0, 2 * shift_px + 1, (x.shape[0], 2), generator=generator, device=generator.device
    )
    out = torch.empty_like(x)
    for i, (dy, dx) in enumerate(offsets.tolist()):
        out[i] = padded[i, :, dy : dy + size, dx : dx + size]
    return out
