"""3DHandPoseNet (paper A, SPEC §4): FEM (stacked hourglass) -> [CaM] -> PRM, 3D joints from a crop.

``Pose3DNet(cascade=False)`` is the ablation baseline (hourglasses + residual + max-pool + 2 FC);
``cascade=True`` adds the cascade module (6 part subnetworks predicting their joints' heatmaps)
and the part-wise pose regression module. Bone losses are a training choice (handkit.losses).

Predicted ``kp3d_norm`` are root-relative 3D coordinates divided by a reference bone length
(root joint and bone are the task's config; the task builds the targets and denormalises).

Flatten -> FC size: each regressor's feature map is average-pooled to ``fc_grid`` x ``fc_grid``
(adaptive pooling) before flattening, so the FC input is ``width * fc_grid**2`` whatever the
input size (the paper config's 4x4 keeps a coarse spatial layout: at input 256 each cell averages
8x8 of the 32x32 part map). Without it the baseline's first FC would have 256*32*32*512 = 134M weights.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from handkit.models._registry import register_model
from handkit.models.hourglass import Residual, StackedHourglass, max_pool2x2
from handkit.skeleton import HAND_PARTS, NUM_HAND_JOINTS, PART_NAMES


def _mlp(in_features: int, hidden: int, out_features: int, dropout: float) -> nn.Sequential:
    """2 FC + dropout: FC - ReLU - Dropout - FC."""
    return nn.Sequential(
        nn.Linear(in_features, hidden),
        nn.ReLU(inplace=True),
        nn.Dropout(dropout),
        nn.Linear(hidden, out_features),
    )


class _ConvPool(nn.Module):
    """Residual block + 2x2 max-pool: (B, in_ch, h, w) -> (B, out_ch, h/2, w/2)."""

    def __init__(self, in_ch: int, out_ch: int):
        super().__init__()
        self.residual = Residual(in_ch, out_ch)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return max_pool2x2(self.residual(x))


@register_model("pose3dnet")
class Pose3DNet(nn.Module):
    """3DHandPoseNet; widths are configurable for CPU presets (paper defaults shown).

    Args:
        cascade: add CaM + part-wise PRM (True) or use the baseline regressor (False).
        num_stacks: hourglass stacks of the FEM (2). channels: FEM width (256).
        hourglass_depth: down/up levels per hourglass (4); input_size/4 must be divisible by
            2**hourglass_depth. input_size: square crop side (256); heatmaps are input_size/4.
        part_channels: width of each CaM part subnetwork (128). fc_hidden: hidden FC width (512).
        dropout: dropout probability of the FC layers (0.3). num_joints: 21.
        fc_grid: side of the adaptive average-pooled grid flattened into the FCs (8 here, so that
            runs saved before it was configured still load; conf/model/pose3dnet.yaml picks 4).

    forward(images (B, 3, input_size, input_size) float) -> dict with
        ``heatmaps``: list of (B, 21, input_size/4, input_size/4), one per stack;
        ``kp3d_norm``: (B, 21, 3) normalised root-relative joints (cascade: the entire-hand output);
        cascade only: ``part_heatmaps`` part -> (B, |s|, input_size/8, input_size/8) and
        ``part_kp3d_norm`` part -> (B, |s|, 3), parts as skeleton.HAND_PARTS.
    """

    heatmap_stride = 4  # input px per heatmap px

    def __init__(
        self,
        cascade: bool,
        num_stacks: int = 2,
        channels: int = 256,
        hourglass_depth: int = 4,
        input_size: int = 256,
        part_channels: int = 128,
        fc_hidden: int = 512,
        dropout: float = 0.3,
        num_joints: int = NUM_HAND_JOINTS,
        fc_grid: int = 8,
    ):
        super().__init__()
        heatmap_size = input_size // self.heatmap_stride
        if input_size % self.heatmap_stride or heatmap_size % (2**hourglass_depth) or heatmap_size < 2:
            raise ValueError(f"input_size/4 = {input_size / 4} must be divisible by 2**{hourglass_depth}")
        if num_joints != NUM_HAND_JOINTS and cascade:
            raise ValueError("the cascade parts are defined for the 21-joint hand")
        self.cascade = cascade
        self.num_joints = num_joints
        self.input_size = input_size
        self.fc_grid = fc_grid
        self.fem = StackedHourglass(num_stacks, channels, hourglass_depth, num_joints)
        fem_out = channels + num_joints  # last stack's features ++ its heatmaps
        flat = fc_grid * fc_grid
        if cascade:
            self.parts = nn.ModuleDict({p: _ConvPool(fem_out, part_channels) for p in PART_NAMES})
            self.part_heads = nn.ModuleDict(
                {p: nn.Conv2d(part_channels, len(HAND_PARTS[p]), 1) for p in PART_NAMES}
            )
            self.part_regressors = nn.ModuleDict(
                {
                    p: _mlp(part_channels * flat, fc_hidden, 3 * len(HAND_PARTS[p]), dropout)
                    for p in PART_NAMES
                }
            )
            self.hand_regressor = nn.Sequential(
                nn.Dropout(dropout), nn.Linear(len(PART_NAMES) * part_channels * flat, 3 * num_joints)
            )
        else:
            self.trunk = _ConvPool(fem_out, channels)
            self.regressor = _mlp(channels * flat, fc_hidden, 3 * num_joints, dropout)

    def _flatten(self, x: torch.Tensor) -> torch.Tensor:
        h, w = int(x.shape[-2]), int(x.shape[-1])  # Python ints: static sizes when traced for export
        if h % self.fc_grid == 0 and w % self.fc_grid == 0:
            # the same uniform windows as adaptive pooling, as a plain average pool: ONNX-exportable
            return F.avg_pool2d(x, (h // self.fc_grid, w // self.fc_grid)).flatten(1)
        return F.adaptive_avg_pool2d(x, self.fc_grid).flatten(1)

    def forward(self, images: torch.Tensor) -> dict:
        features, heatmaps = self.fem(images)
        x = torch.cat([features, heatmaps[-1]], dim=1)
        batch = images.shape[0]
        if not self.cascade:
            joints = self.regressor(self._flatten(self.trunk(x)))
            return {"heatmaps": heatmaps, "kp3d_norm": joints.view(batch, self.num_joints, 3)}
        part_heatmaps, part_joints, part_flat = {}, {}, []
        for p in PART_NAMES:
            f = self.parts[p](x)
            part_heatmaps[p] = self.part_heads[p](f)
            flat = self._flatten(f)
            part_flat.append(flat)
            part_joints[p] = self.part_regressors[p](flat).view(batch, len(HAND_PARTS[p]), 3)
        joints = self.hand_regressor(torch.cat(part_flat, dim=1)).view(batch, self.num_joints, 3)
        return {
            "heatmaps": heatmaps,
            "kp3d_norm": joints,
            "part_heatmaps": part_heatmaps,
            "part_kp3d_norm": part_joints,
        }
