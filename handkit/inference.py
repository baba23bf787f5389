"""The execution path of a torch network at inference: its dtype and memory layout.

``fp32`` runs the network as trained; ``bf16`` casts the weights once (``net.to(bfloat16)``, not
autocast, which re-casts every weight on every call) and feeds bf16 inputs: fast where the CPU
has AMX / AVX512-BF16 (:func:`handkit.config.cpu_has_native_bf16`), emulated and slow elsewhere,
so ``auto`` picks bf16 only there. ``channels_last`` stores 4-D weights and inputs as NHWC, the
layout oneDNN's convolutions run fastest in. Every path folds each BatchNorm that directly follows a
convolution into that convolution's weights (:func:`fold_batchnorm`; eval-mode BN is an affine
map per channel, so the outputs are the same to rounding). bf16 outputs come back as float32, so decoding
(box coordinates, heatmap peaks, metrics) never runs in bf16. ONNX Runtime is the other path:
an exported ``.onnx`` file (:mod:`handkit.export`) loaded where a checkpoint is expected.

Speed and accuracy cost of each path: ``benchmarks/bench_models.py`` -> ``reports/perf.md``.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import TYPE_CHECKING, Any

from handkit.config import cpu_has_native_bf16

if TYPE_CHECKING:  # torch itself is imported by the methods that run a network, not by the settings
    import torch
    from torch import nn

#: Precision settings a config may name; ``auto`` resolves to bf16 where the CPU has native bf16.
PRECISIONS = ("fp32", "bf16", "auto")
#: The resolved precisions -> their torch dtype names.
_DTYPES = {"fp32": "float32", "bf16": "bfloat16"}


@dataclasses.dataclass(frozen=True)
class InferencePath:
    """A resolved execution path: ``precision`` ``fp32`` | ``bf16`` and the ``channels_last`` layout."""

    precision: str = "fp32"
    channels_last: bool = False

    def __post_init__(self):
        if self.precision not in _DTYPES:
            raise ValueError(f"InferencePath.precision must be one of {sorted(_DTYPES)}, got {self.precision!r}")

    @property
    def dtype(self) -> torch.dtype:
        import torch

        return getattr(torch, _DTYPES[self.precision])

    @property
    def memory_format(self) -> torch.memory_format:
        import torch

        return torch.channels_last if self.channels_last else torch.contiguous_format

    def prepare(self, net: nn.Module) -> nn.Module:
        """``net`` in eval mode, its conv-BN pairs folded (:func:`fold_batchnorm`), its floating
        weights and buffers cast to :attr:`dtype` and its 4-D ones in :attr:`memory_format`, in
        place (returned for chaining). For inference only: the folded net cannot load or train
        the original state dict."""
        fold_batchnorm(net.eval())
        return net.to(dtype=self.dtype, memory_format=self.memory_format)

    def inputs(self, x: Any) -> Any:
        """Floating tensors in ``x`` (a tensor, or a dict / list / tuple of them) cast to the
        network's dtype, 4-D ones in its memory format; other values unchanged."""
        return map_floating_tensors(x, lambda t: t.to(dtype=self.dtype, memory_format=self.memory_format)
                            if t.ndim == 4 else t.to(self.dtype))

    @staticmethod
    def outputs(out: Any) -> Any:
        """bf16 / fp16 tensors in ``out`` as float32, all floating ones contiguous, the rest unchanged."""
        import torch

        return map_floating_tensors(out, lambda t: (t.float() if t.dtype in (torch.bfloat16, torch.float16) else t).contiguous())

    def run(self, net: nn.Module, x: Any) -> Any:
        """``net`` (already :meth:`prepare`-d) on ``x``: inputs cast in, outputs at least float32."""
        return self.outputs(net(self.inputs(x)))

    def describe(self) -> dict[str, Any]:
        """The settings as recorded beside a number (metrics.json, reports)."""
        return {"precision": self.precision, "channels_last": self.channels_last}

    def __str__(self) -> str:
        return self.precision + (" channels_last" if self.channels_last else "")


def _ordered_containers() -> tuple[type, ...]:
    """Module types whose children run one after another in registration order."""
    from timm.models._features import FeatureListNet
    from torch import nn

    return (nn.Sequential, FeatureListNet)


def _attribute_pairs() -> dict[type, tuple[tuple[str, str], ...]]:
    """timm blocks whose ``forward`` applies ``bn`` directly to ``conv``'s output, per (conv, bn) name."""
    from timm.models import dla, resnet

    three = (("conv1", "bn1"), ("conv2", "bn2"), ("conv3", "bn3"))
    return {dla.DlaBasic: three[:2], dla.DlaBottleneck: three, dla.DlaRoot: (("conv", "bn"),),
            resnet.BasicBlock: three[:2], resnet.Bottleneck: three}


def _fold_pair(conv: nn.Module, bn: nn.Module) -> nn.Module | None:
    """``conv`` with eval-mode ``bn`` folded into its weight and bias, or None when they do not fold."""
    import torch
    from torch import nn

    # exact types: subclasses may do more in forward (timm's BatchNormAct2d adds the activation)
    if not (type(conv) in (nn.Conv2d, nn.ConvTranspose2d) and type(bn) is nn.BatchNorm2d and not bn.training and bn.running_mean is not None
            and bn.num_features == conv.out_channels):
        return None
    return torch.nn.utils.fusion.fuse_conv_bn_eval(conv, bn, transpose=isinstance(conv, nn.ConvTranspose2d))


def fold_batchnorm(net: nn.Module) -> int:
    """Fold every eval-mode BatchNorm2d that directly follows a Conv2d / ConvTranspose2d into it,
    in place: the conv gets ``w * g / sqrt(var + eps)`` and the matching bias, the BN becomes an
    Identity. Pairs are found in sequential containers (``nn.Sequential``, timm's feature nets)
    and in the timm DLA / ResNet blocks whose forward is conv -> bn. Returns the number folded."""
    import torch
    from torch import nn

    with torch.no_grad():
        pairs, ordered = _attribute_pairs(), _ordered_containers()
        folded = 0
        for module in list(net.modules()):
            if isinstance(module, ordered):
                names = list(module._modules)
                for a, b in itertools.pairwise(names):
                    fused = _fold_pair(module._modules[a], module._modules[b])
                    if fused is not None:
                        module._modules[a], module._modules[b] = fused, nn.Identity()
                        folded += 1
            for a, b in pairs.get(type(module), ()):
                fused = _fold_pair(getattr(module, a, None), getattr(module, b, None))
                if fused is not None:
                    setattr(module, a, fused)
                    setattr(module, b, nn.Identity())
                    folded += 1
    return folded


def map_floating_tensors(x: Any, cast) -> Any:
    """``cast`` applied to every floating tensor in ``x`` (a tensor, or nested dicts / lists /
    tuples of them); other values as they are."""
    import torch

    if isinstance(x, torch.Tensor):
        return cast(x) if x.is_floating_point() else x
    if isinstance(x, dict):
        return {k: map_floating_tensors(v, cast) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(map_floating_tensors(v, cast) for v in x)
    return x


def resolve_precision(precision: str, where: str = "inference.precision") -> str:
    """``fp32`` | ``bf16`` for a configured precision (:data:`PRECISIONS`; ``auto`` -> bf16 where
    the CPU has native bf16, else fp32); ValueError naming ``where`` for another value."""
    if precision not in PRECISIONS:
        raise ValueError(f"{where} must be one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bf16" if cpu_has_native_bf16() else "fp32"
    return precision


def inference_path(precision: str = "auto", channels_last: bool = True, where: str = "inference") -> InferencePath:
    """The :class:`InferencePath` of a config's ``precision`` / ``channels_last`` settings."""
    if not isinstance(channels_last, bool):
        raise TypeError(f"{where}.channels_last must be true or false, got {channels_last!r}")
    return InferencePath(resolve_precision(precision, f"{where}.precision"), channels_last)
