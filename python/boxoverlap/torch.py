"""The boxoverlap network as a plain PyTorch module, in your own torch.

Loads a checkpoint folder written by ``boxoverlap train`` (``model.safetensors`` +
``config.json``) into :class:`BoxOverlapNet`, an ``nn.Module`` that gives the embeddings of
the Rust CLI (``boxoverlap embed``) to float rounding, and carries the box algebra of the
training loss in torch, differentiable, so the network can be fine-tuned here::

    import boxoverlap.torch as bot
    net = bot.load("runs/box/best")                     # eval mode, on the CPU
    images = net.load_images(["a.png", "b.png"])        # [2, 3, H, W] in [0, 1], resized as Rust does
    lower, upper = net(images)                          # box corners [2, D] (a vector head: one [2, D])
    print(net.pairwise_overlap(net(images)))            # NBO(i→j), as `boxoverlap scale` prints

The architecture mirrors ``crates/model`` (``net.rs``, ``backbone.rs``,
``efficientnet.rs``): backbone → global average pool → ``fc`` (512) + ReLU → ``fc1`` (box
centre, or the vector) and ``fc2`` (box size, softplus + 0.1), corners centre ∓ size / 2;
inputs ``(x − mean) / std`` on [0, 1] pixels with the checkpoint's normalisation. Parameter
names are the checkpoint's (torchvision's ResNet names under ``encoder.``), so
``net.state_dict()`` is the Rust state dict plus PyTorch's batch-norm step counters.

Needs PyTorch (``pip install torch``, or ``pip install "./python[torch]"``); reading image
files also needs Pillow. ``import boxoverlap`` itself never imports torch.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple, Union

try:
    import torch
    from torch import Tensor, nn
    from torch.nn import functional as F
except ImportError as error:  # torch is an optional dependency of the package
    raise ImportError(
        "boxoverlap.torch needs PyTorch, which is not installed in this Python: "
        "`pip install torch` (or `pip install \"./python[torch]\"`); the rest of boxoverlap "
        "works without it"
    ) from error

import numpy as np

__all__ = [
    "BACKBONES",
    "BoxOverlapNet",
    "BoxVolume",
    "Boxes",
    "NetConfig",
    "SCALE_MIN_OVERLAP",
    "box_loss",
    "cross_distance",
    "cross_nbo",
    "load",
    "load_images",
    "log_volume",
    "nbo",
    "read_image",
    "resize",
    "vector_loss",
    "vector_overlap",
]

PathLike = Union[str, "os.PathLike[str]"]

MODEL_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
#: Width of the dense layer between the pooled feature and the heads (the paper's 512).
HIDDEN = 512
#: Added to the softplus of the size head: no box side is below it (boxes::algebra::SIZE_OFFSET).
SIZE_OFFSET = 0.1
#: Inside the log of each smoothed side (boxes::algebra::LOG_EPSILON).
LOG_EPSILON = 1e-10
EULER_GAMMA = 0.5772156649015329
#: The backbones a checkpoint may name, as ``config.json`` spells them.
BACKBONES = ("resnet18", "resnet34", "resnet50", "small", "efficientnet-lite0")


# ---------------------------------------------------------------------------------------
# Box algebra (crates/model/src/algebra.rs), differentiable.


@dataclass(frozen=True)
class BoxVolume:
    """How box sides become volumes: ``smooth`` (softplus(ρ·v)/ρ, the released models')
    or ``gumbel`` (Dasgupta et al. 2020, temperature β, expected side τ·softplus((v − 2γβ)/τ))."""

    kind: str = "smooth"
    rho: float = 5.0
    beta: float = 0.0
    tau: float = 0.0

    @staticmethod
    def from_json(value: Dict[str, object]) -> "BoxVolume":
        kind = value.get("kind")
        if kind == "smooth":
            return BoxVolume("smooth", rho=float(value["rho"]))  # type: ignore[arg-type]
        if kind == "gumbel":
            return BoxVolume("gumbel", beta=float(value["beta"]), tau=float(value["tau"]))  # type: ignore[arg-type]
        raise ValueError(f"unknown box volume kind {kind!r} (smooth or gumbel)")

    def log_side(self, v: Tensor) -> Tensor:
        """The log of the volume factor of a side of length ``v``."""
        if self.kind == "smooth":
            return torch.log(F.softplus(v * self.rho) / self.rho + LOG_EPSILON)
        if self.kind == "gumbel":
            return torch.log(F.softplus((v - 2.0 * EULER_GAMMA * self.beta) / self.tau)) + math.log(self.tau)
        raise ValueError(f"unknown box volume kind {self.kind!r} (smooth or gumbel)")


VolumeLike = Union[float, BoxVolume]
BoxPair = Tuple[Tensor, Tensor]


def _volume(volume: VolumeLike) -> BoxVolume:
    return volume if isinstance(volume, BoxVolume) else BoxVolume("smooth", rho=float(volume))


def log_volume(lower: Tensor, upper: Tensor, volume: VolumeLike = 5.0) -> Tensor:
    """Log volumes ``[...]`` of boxes with corners ``[..., D]``; ``volume`` is ρ of the
    smoothed volume or a :class:`BoxVolume`."""
    return _volume(volume).log_side(upper - lower).sum(-1)


def nbo(a: BoxPair, b: BoxPair, volume: VolumeLike = 5.0) -> Tensor:
    """NBO(a→b) = vol(a ∧ b) / vol(a) of boxes given as (lower, upper), shapes broadcasting
    with D last: aligned rows ``[P, D]`` give ``[P]``; ``[A, 1, D]`` against ``[1, B, D]``
    gives ``[A, B]``. Smoothed (ρ = 5 by default, the training loss's) or Gumbel volumes,
    in log space as the Rust training does; not clamped (a smoothed intersection can exceed
    the smoothed volume by a hair)."""
    v = _volume(volume)
    if v.kind == "gumbel":
        lo = torch.logaddexp(a[0] / v.beta, b[0] / v.beta) * v.beta
        hi = -torch.logaddexp(-a[1] / v.beta, -b[1] / v.beta) * v.beta
    else:
        lo, hi = torch.maximum(a[0], b[0]), torch.minimum(a[1], b[1])
    return torch.exp(v.log_side(hi - lo).sum(-1) - log_volume(a[0], a[1], v))


def cross_nbo(a: BoxPair, b: BoxPair, volume: VolumeLike = 5.0) -> Tensor:
    """NBO(a_i→b_j) from every box of ``a`` ``[A, D]`` to every box of ``b`` ``[B, D]``: ``[A, B]``."""
    return nbo((a[0].unsqueeze(1), a[1].unsqueeze(1)), (b[0].unsqueeze(0), b[1].unsqueeze(0)), volume)


def cross_distance(a: Tensor, b: Tensor) -> Tensor:
    """Euclidean distances ``[A, B]`` between the rows of ``a`` ``[A, D]`` and ``b`` ``[B, D]``,
    with 1e-12 inside the root so the gradient at distance 0 is finite (as in training)."""
    diff = a.unsqueeze(1) - b.unsqueeze(0)
    return torch.sqrt(diff.square().sum(-1) + 1e-12)


def vector_overlap(a: Tensor, b: Tensor) -> Tensor:
    """The vector baseline's overlap ``[A, B]``: max(0, 1 − ‖a_i − b_j‖) (trained so that the
    distance is 1 − NSO_sym)."""
    return (1.0 - cross_distance(a, b)).clamp_min(0.0)


def _supervised(truth: Tensor) -> Tuple[Tensor, Tensor]:
    """The mask of known off-diagonal targets and the targets with NaN (unknown) as 0."""
    n = truth.shape[0]
    off_diagonal = ~torch.eye(n, dtype=torch.bool, device=truth.device)
    return torch.isfinite(truth) & off_diagonal, torch.nan_to_num(truth, nan=0.0)


#: The smallest NSO, both ways, of a pair that the relative-scale term of :func:`box_loss`
#: supervises (the pairs ``eval --scale`` scores).
SCALE_MIN_OVERLAP = 0.1


def box_loss(
    boxes: BoxPair,
    truth: Tensor,
    volume: VolumeLike = 5.0,
    scale_weight: float = 0.0,
    log_scales: Optional[Tensor] = None,
) -> Tensor:
    """The box training loss of a batch: mean (NBO(i→j) − NSO(i→j))² over every directed pair
    i ≠ j whose target ``truth[i, j]`` (``[B, B]``, NaN = unknown) is known; with
    ``scale_weight`` w > 0 (``train --scale-weight``), plus w times the mean of
    |ln NBO(i→j)/NBO(j→i) − ln NSO(i→j)/NSO(j→i)| over the pairs with NSO ≥
    :data:`SCALE_MIN_OVERLAP` both ways (the box ratio is vol(j)/vol(i)). With ``log_scales``
    (``[B, B]``, ln s(i→j) of the geometric relative scale, NaN = unknown; ``train
    --scale-target geometric``) the term's target is −2 ln s(i→j) instead, over those pairs
    where it is known."""
    mask, target = _supervised(truth)
    residual = cross_nbo(boxes, boxes, volume) - target
    loss = (residual.square() * mask.float()).sum() / mask.float().sum().clamp_min(1.0)
    if scale_weight > 0.0:
        logv = log_volume(boxes[0], boxes[1], volume)
        predicted = logv.unsqueeze(0) - logv.unsqueeze(1)  # [i, j] = ln vol(j) − ln vol(i)
        measured = mask & (target >= SCALE_MIN_OVERLAP)
        both = measured & measured.T
        if log_scales is None:
            log_truth = target.clamp_min(SCALE_MIN_OVERLAP).log()
            wanted = log_truth - log_truth.T
        else:
            both = both & torch.isfinite(log_scales)
            wanted = -2.0 * torch.nan_to_num(log_scales, nan=0.0)
        both = both.float()
        ratio = ((predicted - wanted).abs() * both).sum() / both.sum().clamp_min(1.0)
        loss = loss + scale_weight * ratio
    return loss


def vector_loss(vectors: Tensor, truth: Tensor) -> Tensor:
    """The vector baseline's loss, the paper's |NSO_sym − 1 + ‖f(x) − f(y)‖|², over the pairs
    known both ways (``truth`` ``[B, B]`` directed NSO, NaN = unknown)."""
    mask, target = _supervised(truth)
    symmetric = (target + target.T) * 0.5
    both = (mask & mask.T).float()
    d = cross_distance(vectors, vectors)
    return ((symmetric - 1.0 + d).square() * both).sum() / both.sum().clamp_min(1.0)


# ---------------------------------------------------------------------------------------
# Images, decoded and resized as crates/model/src/data.rs does.


def _resample_axis(x: np.ndarray, new: int, axis: int) -> np.ndarray:
    """One pass of the ``image`` crate's (0.25) separable Triangle resampling along ``axis``,
    float32 in the same order of operations, so the result is bit for bit Rust's."""
    f32 = np.float32
    old = x.shape[axis]
    ratio = f32(old) / f32(new)
    sratio = ratio if ratio >= f32(1.0) else f32(1.0)
    support = f32(1.0) * sratio
    out_shape = list(x.shape)
    out_shape[axis] = new
    out = np.empty(out_shape, dtype=np.float32)
    moved_in, moved_out = np.moveaxis(x, axis, 0), np.moveaxis(out, axis, 0)
    for o in range(new):
        centre = (f32(o) + f32(0.5)) * ratio
        left = min(max(int(math.floor(centre - support)), 0), old - 1)
        right = min(max(int(math.ceil(centre + support)), left + 1), old)
        centre = centre - f32(0.5)
        weights, total = [], f32(0.0)
        for i in range(left, right):
            t = (f32(i) - centre) / sratio
            w = f32(1.0) - abs(t) if abs(t) < f32(1.0) else f32(0.0)
            weights.append(w)
            total = total + w
        acc = np.zeros(moved_in.shape[1:], dtype=np.float32)
        for k, w in enumerate(weights):
            acc += moved_in[left + k] * (w / total)
        moved_out[o] = acc
    return out


def resize(image: np.ndarray, size: Tuple[int, int]) -> np.ndarray:
    """Resizes an ``H×W×3`` ``uint8`` image to ``size`` = (height, width), anisotropically,
    exactly as the Rust inference does (``image::imageops::resize`` with
    ``FilterType::Triangle``: vertical pass then horizontal, float32, rounded half away from
    zero). Bit-exact against the CLI; returns ``uint8`` ``h×w×3``."""
    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"resize takes an H×W×3 uint8 image, got {array.dtype} of shape {array.shape}")
    h, w = (int(s) for s in size)
    if h < 1 or w < 1:
        raise ValueError(f"the size must be positive, got {h}×{w}")
    if array.shape[:2] == (h, w):  # the crate copies instead of resampling
        return array.copy()
    tall = _resample_axis(array.astype(np.float32), h, 0)
    wide = _resample_axis(tall, w, 1)
    # Rust's f32::round (half away from zero) after the clamp; in float64 so that x + 0.5
    # cannot round up before the floor.
    return np.floor(np.clip(wide, 0.0, 255.0).astype(np.float64) + 0.5).astype(np.uint8)


def read_image(path: PathLike, size: Tuple[int, int]) -> np.ndarray:
    """Decodes an image file to RGB (alpha dropped, grey replicated, as Rust's ``to_rgb8``) and
    resizes it with :func:`resize`: ``3×h×w`` ``uint8``.

    Decoding is Pillow's: lossless 8-bit files (PNG, the synthetic scenes) give Rust's pixels
    bit for bit; JPEG decoders (Pillow's libjpeg-turbo, Rust's zune-jpeg) may round some
    pixels differently, so JPEG embeddings agree to about 1e-3 rather than 1e-6.
    """
    try:
        from PIL import Image
    except ImportError as error:
        raise ImportError("boxoverlap.torch.read_image needs Pillow: `pip install pillow`") from error
    try:
        with Image.open(path) as img:
            rgb = np.asarray(img.convert("RGB"))
    except OSError as error:
        raise OSError(f"{path}: cannot decode the image: {error}") from error
    return np.ascontiguousarray(resize(rgb, size).transpose(2, 0, 1))


def load_images(
    paths: Sequence[PathLike], size: Tuple[int, int], device: Union[str, torch.device] = "cpu"
) -> Tensor:
    """The images at ``paths`` as the network's input: ``[B, 3, h, w]`` float32 in [0, 1] on
    ``device``, ``size`` = (h, w) (a checkpoint's ``config.input``), read with
    :func:`read_image`."""
    if len(paths) == 0:
        raise ValueError("no images to load")
    pixels = np.stack([read_image(p, size) for p in paths])
    return torch.from_numpy(pixels).to(device).to(torch.float32) / 255.0


# ---------------------------------------------------------------------------------------
# The network (crates/model/src/net.rs, backbone.rs, efficientnet.rs).


def _conv(c_in: int, c_out: int, kernel: int, stride: int, padding: int) -> nn.Conv2d:
    return nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=padding, bias=False)


class _BasicBlock(nn.Module):
    """torchvision's (and tch's) ResNet basic block."""

    def __init__(self, c_in: int, c_out: int, stride: int) -> None:
        super().__init__()
        self.conv1, self.bn1 = _conv(c_in, c_out, 3, stride, 1), nn.BatchNorm2d(c_out)
        self.conv2, self.bn2 = _conv(c_out, c_out, 3, 1, 1), nn.BatchNorm2d(c_out)
        self.downsample = (
            nn.Sequential(_conv(c_in, c_out, 1, stride, 0), nn.BatchNorm2d(c_out))
            if stride != 1 or c_in != c_out
            else None
        )

    def forward(self, x: Tensor) -> Tensor:
        y = self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x)))))
        return F.relu((x if self.downsample is None else self.downsample(x)) + y)


class _Bottleneck(nn.Module):
    """torchvision's ResNet-50 bottleneck (stride on the 3×3, expansion 4)."""

    def __init__(self, c_in: int, width: int, stride: int) -> None:
        super().__init__()
        c_out = 4 * width
        self.conv1, self.bn1 = _conv(c_in, width, 1, 1, 0), nn.BatchNorm2d(width)
        self.conv2, self.bn2 = _conv(width, width, 3, stride, 1), nn.BatchNorm2d(width)
        self.conv3, self.bn3 = _conv(width, c_out, 1, 1, 0), nn.BatchNorm2d(c_out)
        self.downsample = (
            nn.Sequential(_conv(c_in, c_out, 1, stride, 0), nn.BatchNorm2d(c_out))
            if stride != 1 or c_in != c_out
            else None
        )

    def forward(self, x: Tensor) -> Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return F.relu((x if self.downsample is None else self.downsample(x)) + y)


class _ResNet(nn.Module):
    """torchvision's ResNet without its classifier, to the pooled feature."""

    def __init__(self, blocks: Tuple[int, int, int, int], bottleneck: bool) -> None:
        super().__init__()
        self.conv1, self.bn1 = _conv(3, 64, 7, 2, 3), nn.BatchNorm2d(64)
        c_in, expansion = 64, 4 if bottleneck else 1
        for i, (width, count) in enumerate(zip((64, 128, 256, 512), blocks)):
            layer = []
            for j in range(count):
                stride = 2 if i > 0 and j == 0 else 1
                layer.append(_Bottleneck(c_in, width, stride) if bottleneck else _BasicBlock(c_in, width, stride))
                c_in = width * expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*layer))
        self.features = c_in

    def forward(self, x: Tensor) -> Tensor:
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        for layer in (self.layer1, self.layer2, self.layer3, self.layer4):
            x = layer(x)
        return torch.flatten(F.adaptive_avg_pool2d(x, 1), 1)


class _SmallCnn(nn.Module):
    """The four-layer test CNN: stride-2 3×3 convolutions + batch norm + ReLU, then pooling."""

    WIDTHS = (16, 32, 64, 128)

    def __init__(self) -> None:
        super().__init__()
        c_in = 3
        for i, c_out in enumerate(self.WIDTHS):
            setattr(self, f"conv{i + 1}", _conv(c_in, c_out, 3, 2, 1))
            setattr(self, f"bn{i + 1}", nn.BatchNorm2d(c_out))
            c_in = c_out
        self.features = c_in

    def forward(self, x: Tensor) -> Tensor:
        for i in range(len(self.WIDTHS)):
            x = F.relu(getattr(self, f"bn{i + 1}")(getattr(self, f"conv{i + 1}")(x)))
        return torch.flatten(F.adaptive_avg_pool2d(x, 1), 1)


class _SameConv(nn.Conv2d):
    """A bias-free convolution with TensorFlow's "SAME" padding, which EfficientNet-Lite's
    weights were trained with: an odd total padding puts the extra row and column at the
    bottom and right."""

    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int, groups: int) -> None:
        super().__init__(c_in, c_out, kernel, stride=stride, groups=groups, bias=False)

    def forward(self, x: Tensor) -> Tensor:  # type: ignore[override]
        kernel, stride = self.weight.shape[2], self.stride[0]

        def total(size: int) -> int:
            return max(((size + stride - 1) // stride - 1) * stride + kernel - size, 0)

        pad_h, pad_w = total(x.shape[2]), total(x.shape[3])
        if pad_h % 2 == 1 or pad_w % 2 == 1:
            x = F.pad(x, [0, pad_w % 2, 0, pad_h % 2])
        return F.conv2d(x, self.weight, None, self.stride, (pad_h // 2, pad_w // 2), 1, self.groups)


def _tf_bn(c: int) -> nn.BatchNorm2d:
    # TensorFlow's decay 0.99 and ε 1e-3, as the weights were trained with.
    return nn.BatchNorm2d(c, eps=1e-3, momentum=0.01)


class _MbConv(nn.Module):
    """EfficientNet-Lite's inverted bottleneck, without squeeze-and-excitation, ReLU6."""

    def __init__(self, c_in: int, expansion: int, kernel: int, stride: int, c_out: int) -> None:
        super().__init__()
        mid = c_in * expansion
        if expansion != 1:
            self._expand_conv, self._bn0 = _SameConv(c_in, mid, 1, 1, 1), _tf_bn(mid)
        self.expands = expansion != 1
        self._depthwise_conv, self._bn1 = _SameConv(mid, mid, kernel, stride, mid), _tf_bn(mid)
        self._project_conv, self._bn2 = _SameConv(mid, c_out, 1, 1, 1), _tf_bn(c_out)
        self.residual = stride == 1 and c_in == c_out

    def forward(self, x: Tensor) -> Tensor:
        y = F.relu6(self._bn0(self._expand_conv(x))) if self.expands else x
        y = F.relu6(self._bn1(self._depthwise_conv(y)))
        y = self._bn2(self._project_conv(y))  # the projection stays linear
        return y + x if self.residual else y


class _EfficientNetLite0(nn.Module):
    """EfficientNet-Lite0 to the pooled 1280 features, the PyTorch port's parameter names."""

    # (expansion, kernel, stride of the first block, output channels, blocks): B0's stages.
    STAGES = ((1, 3, 1, 16, 1), (6, 3, 2, 24, 2), (6, 5, 2, 40, 2), (6, 3, 2, 80, 3),
              (6, 5, 1, 112, 3), (6, 5, 2, 192, 4), (6, 3, 1, 320, 1))

    def __init__(self) -> None:
        super().__init__()
        self._conv_stem, self._bn0 = _SameConv(3, 32, 3, 2, 1), _tf_bn(32)
        blocks, c_in = [], 32
        for expansion, kernel, stride, c_out, repeats in self.STAGES:
            for r in range(repeats):
                blocks.append(_MbConv(c_in, expansion, kernel, stride if r == 0 else 1, c_out))
                c_in = c_out
        self._blocks = nn.ModuleList(blocks)
        self._conv_head, self._bn1 = _SameConv(c_in, 1280, 1, 1, 1), _tf_bn(1280)
        self.features = 1280

    def forward(self, x: Tensor) -> Tensor:
        x = F.relu6(self._bn0(self._conv_stem(x)))
        for block in self._blocks:
            x = block(x)
        x = F.relu6(self._bn1(self._conv_head(x)))
        return torch.flatten(F.adaptive_avg_pool2d(x, 1), 1)


def _backbone(name: str) -> nn.Module:
    if name == "resnet18":
        return _ResNet((2, 2, 2, 2), bottleneck=False)
    if name == "resnet34":
        return _ResNet((3, 4, 6, 3), bottleneck=False)
    if name == "resnet50":
        return _ResNet((3, 4, 6, 3), bottleneck=True)
    if name == "small":
        return _SmallCnn()
    if name == "efficientnet-lite0":
        return _EfficientNetLite0()
    raise ValueError(f"unknown backbone {name!r} (one of {', '.join(BACKBONES)})")


@dataclass(frozen=True)
class NetConfig:
    """What fixes a network's shape and input (``config.json``'s ``net``)."""

    backbone: str
    head: str  # "box" or "vector"
    dim: int
    input: Tuple[int, int]  # (height, width)
    mean: Tuple[float, float, float]
    std: Tuple[float, float, float]
    volume: Optional[BoxVolume]  # None for a vector head
    #: In eval mode, the mean of the embeddings of each image and its mirror image
    #: (``boxoverlap average --flip-average``).
    flip_average: bool = False

    @staticmethod
    def from_json(net: Dict[str, object]) -> "NetConfig":
        head = net["head"]
        assert isinstance(head, dict)
        kind = head.get("kind")
        if kind not in ("box", "vector"):
            raise ValueError(f"unknown head kind {kind!r} (box or vector)")
        backbone = str(net["backbone"])
        if backbone not in BACKBONES:
            raise ValueError(f"backbone {backbone!r} is not one boxoverlap.torch knows ({', '.join(BACKBONES)})")
        norm = net["normalisation"]
        assert isinstance(norm, dict)
        h, w = (int(s) for s in net["input"])  # type: ignore[attr-defined]
        return NetConfig(
            backbone=backbone,
            head=str(kind),
            dim=int(net["dim"]),  # type: ignore[arg-type]
            input=(h, w),
            mean=tuple(float(m) for m in norm["mean"]),  # type: ignore[arg-type]
            std=tuple(float(s) for s in norm["std"]),  # type: ignore[arg-type]
            volume=BoxVolume.from_json(head["volume"]) if kind == "box" else None,
            flip_average=bool(net.get("flip_average", False)),
        )


class Boxes(NamedTuple):
    """Box corners, each ``[B, D]``."""

    lower: Tensor
    upper: Tensor


Embedding = Union[Boxes, Tensor]


class BoxOverlapNet(nn.Module):
    """The boxoverlap network: backbone → global average pool → ``fc`` 512 + ReLU → head.

    ``net(images)`` takes ``[B, 3, H, W]`` float pixels in [0, 1] at ``config.input`` and
    returns :class:`Boxes` (lower, upper) for a box head or ``[B, D]`` vectors for a vector
    head; with ``config.flip_average``, in eval mode, the mean of each image's and its
    mirror image's. Attributes: ``config`` (:class:`NetConfig`) and ``checkpoint`` (the
    weights' FNV-1a hash that config.json records, with ``+flip`` for a flip-average network:
    what galleries name as their checkpoint).
    """

    def __init__(self, config: NetConfig, checkpoint: str = "", scale_weight: float = 0.0) -> None:
        super().__init__()
        self.config, self.checkpoint, self.scale_weight = config, checkpoint, scale_weight
        self.encoder = _backbone(config.backbone)
        self.fc = nn.Linear(self.encoder.features, HIDDEN)
        self.fc1 = nn.Linear(HIDDEN, config.dim)
        self.fc2 = nn.Linear(HIDDEN, config.dim) if config.head == "box" else None
        # Buffers, so that they follow .to(device); not in the state dict.
        self.register_buffer("mean", torch.tensor(config.mean, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(config.std, dtype=torch.float32).view(1, 3, 1, 1), persistent=False)

    @property
    def device(self) -> torch.device:
        return self.fc.weight.device

    def forward(self, images: Tensor) -> Embedding:  # type: ignore[override]
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be [B, 3, H, W], got shape {tuple(images.shape)}")
        if tuple(images.shape[2:]) != self.config.input:
            h, w = self.config.input
            raise ValueError(
                f"images are {images.shape[2]}×{images.shape[3]} but the checkpoint embeds {h}×{w} "
                "(H×W): resize them first (boxoverlap.torch.resize / net.load_images resize as the CLI does)"
            )
        if self.config.flip_average and not self.training:
            plain, mirrored = self._view(images), self._view(images.flip(3))
            if isinstance(plain, Boxes):
                return Boxes((plain.lower + mirrored[0]) / 2.0, (plain.upper + mirrored[1]) / 2.0)
            return (plain + mirrored) / 2.0
        return self._view(images)

    def _view(self, images: Tensor) -> Embedding:
        hidden = F.relu(self.fc(self.encoder((images - self.mean) / self.std)))
        first = self.fc1(hidden)
        if self.fc2 is None:
            return first
        half = (F.softplus(self.fc2(hidden)) + SIZE_OFFSET) / 2.0
        return Boxes(first - half, first + half)

    def load_images(self, paths: Sequence[PathLike]) -> Tensor:
        """The files at ``paths`` read and resized to ``config.input`` as the CLI does, on
        this network's device (see :func:`load_images`)."""
        return load_images(paths, self.config.input, self.device)

    def embed(self, paths: Sequence[PathLike], batch_size: int = 32) -> Embedding:
        """Embeds image files without gradients, ``batch_size`` at a time, as ``boxoverlap
        embed`` does (in whatever mode the module is; :func:`load` returns it in eval mode)."""
        if len(paths) == 0:
            raise ValueError("no images to embed")
        parts = []
        with torch.no_grad():
            for start in range(0, len(paths), max(batch_size, 1)):
                parts.append(self(self.load_images(paths[start : start + batch_size])))
        if self.fc2 is None:
            return torch.cat(parts)
        return Boxes(torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts]))

    def overlap(self, x: Embedding, y: Embedding) -> Tensor:
        """Predicted overlaps ``[A, B]`` from each embedding of ``x`` to each of ``y``:
        NBO(x_i→y_j) with the checkpoint's volume for boxes, max(0, 1 − ‖x_i − y_j‖) for
        vectors."""
        if self.config.volume is None:
            assert isinstance(x, Tensor) and isinstance(y, Tensor)
            return vector_overlap(x, y)
        return cross_nbo((x[0], x[1]), (y[0], y[1]), self.config.volume)

    def pairwise_overlap(self, e: Embedding) -> Tensor:
        """:meth:`overlap` between all members of one batch, ``[B, B]``."""
        return self.overlap(e, e)

    def loss(self, e: Embedding, truth: Tensor, log_scales: Optional[Tensor] = None) -> Tensor:
        """The training loss of ``boxoverlap train`` on one batch's embedding and its directed
        targets ``truth`` ``[B, B]`` (NSO(i→j), NaN = unknown): :func:`box_loss` with the
        checkpoint's volume and the scale weight it was trained with (``scale_weight``; pass
        the batch's ``log_scales`` for a run with ``--scale-target geometric``), or
        :func:`vector_loss`."""
        if self.config.volume is None:
            assert isinstance(e, Tensor)
            return vector_loss(e, truth)
        return box_loss((e[0], e[1]), truth, self.config.volume, self.scale_weight, log_scales)


# ---------------------------------------------------------------------------------------
# Checkpoints.

_DTYPES = {
    "F32": torch.float32, "F64": torch.float64, "F16": torch.float16, "BF16": torch.bfloat16,
    "I64": torch.int64, "I32": torch.int32, "I16": torch.int16, "I8": torch.int8,
    "U8": torch.uint8, "BOOL": torch.bool,
}


def _read_safetensors(path: Path) -> Dict[str, Tensor]:
    """The tensors of a ``.safetensors`` file (8-byte little-endian header length, a JSON
    header of dtype, shape and byte offsets, then the data), without the safetensors package."""
    try:
        raw = bytearray(path.read_bytes())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such weights file (a checkpoint folder holds {MODEL_FILE})") from None
    try:
        n = int.from_bytes(raw[:8], "little")
        header = json.loads(raw[8 : 8 + n].decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not a safetensors file ({error})") from None
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        dtype = _DTYPES.get(info.get("dtype"))
        if dtype is None:
            raise ValueError(f"{path}: tensor {name} has the unsupported dtype {info.get('dtype')}")
        start, end = info["data_offsets"]
        count = math.prod(info["shape"])
        if 8 + n + end > len(raw) or end - start != count * torch.empty((), dtype=dtype).element_size():
            raise ValueError(f"{path}: tensor {name} lies outside the file or has the wrong size (truncated?)")
        flat = torch.frombuffer(raw, dtype=dtype, count=count, offset=8 + n + start) if count else torch.empty(0, dtype=dtype)
        tensors[name] = flat.reshape(info["shape"])
    return tensors


def load(path: PathLike, device: Union[str, torch.device] = "cpu") -> BoxOverlapNet:
    """Loads a checkpoint folder of ``boxoverlap train`` (``best/`` or ``last/``: its
    ``config.json`` and ``model.safetensors``) into a :class:`BoxOverlapNet` on ``device``, in
    eval mode. Every tensor of the model must be in the file with its shape, and nothing
    else (batch-norm step counters aside), as the CLI requires. The weights' hash is not
    recomputed here; ``net.checkpoint`` is the one config.json records."""
    folder = Path(path)
    config_path = folder / CONFIG_FILE
    try:
        text = config_path.read_text(encoding="utf-8")
    except (FileNotFoundError, NotADirectoryError):
        raise FileNotFoundError(
            f"{config_path}: not a checkpoint folder (boxoverlap train writes {CONFIG_FILE} and {MODEL_FILE})"
        ) from None
    try:
        document = json.loads(text)
        config = NetConfig.from_json(document["net"])
        scale_weight = float(document.get("training", {}).get("config", {}).get("scale_weight", 0.0))
    except (ValueError, KeyError, TypeError, AssertionError) as error:
        raise ValueError(f"{config_path}: malformed or unsupported checkpoint config: {error}") from None
    # The gallery identity `boxoverlap embed` records (CheckpointConfig::model_id).
    model_id = str(document.get("weights_fnv1a64", "")) + ("+flip" if config.flip_average else "")
    net = BoxOverlapNet(config, model_id, scale_weight)
    weights_path = folder / MODEL_FILE
    found = _read_safetensors(weights_path)
    found = {k: v for k, v in found.items() if not k.endswith("num_batches_tracked")}
    expected = {k: v for k, v in net.state_dict().items() if not k.endswith("num_batches_tracked")}
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    mismatched = sorted(
        f"{k} {list(found[k].shape)} vs {list(v.shape)}" for k, v in expected.items() if k in found and found[k].shape != v.shape
    )
    if missing or unexpected or mismatched:
        problems = [f"{len(v)} {what}: {', '.join(v[:6])}{' …' if len(v) > 6 else ''}"
                    for what, v in (("missing from the file", missing), ("not in the model", unexpected),
                                    ("of another shape", mismatched)) if v]
        raise ValueError(
            f"{weights_path}: does not fit its config.json ({config.backbone}, {config.head} head, D = {config.dim}): "
            + "; ".join(problems)
        )
    net.load_state_dict(found, strict=False)  # only the step counters are left out
    return net.to(device).eval()
