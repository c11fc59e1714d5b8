"""GI-NNet (Shukla et al.), dense or Edge-PopUp sparse, from one definition.

GR-ConvNet's stem (conv1..3, BN, ReLU) -> dropout 0.3 -> 3 x [inception block -> BN] ->
dropout 0.3 -> 2 x [inception block -> BN] -> dropout 0.5 -> GR-ConvNet's decoder (conv4..6) ->
2x2 heads with sigmoid on pos, tanh on cos and sin, linear width. With 4 input channels the dense
network has 592,300 parameters.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .grconvnet import GraspNet
from .layers import LayerFactory


class InceptionBlock(nn.Module):
    """128 -> 128 inception block: 1x1(36) | 1x1(32)->3x3(68) | 1x1(8)->5x5(16) |
    maxpool3->1x1(8), ReLU after every conv, concatenated (128) and added to the input, ReLU."""

    def __init__(self, f: LayerFactory, channels: int = 128):
        super().__init__()
        self.b1 = f.conv(channels, 36, 1)
        self.b2_reduce = f.conv(channels, 32, 1)
        self.b2 = f.conv(32, 68, 3, padding=1)
        self.b3_reduce = f.conv(channels, 8, 1)
        self.b3 = f.conv(8, 16, 5, padding=2)
        self.b4 = f.conv(channels, 8, 1)
        if 36 + 68 + 16 + 8 != channels:
            raise ValueError(f"the inception block's branches give 128 channels, not {channels}")

    def forward(self, x):
        y1 = F.relu(self.b1(x))
        y2 = F.relu(self.b2(F.relu(self.b2_reduce(x))))
        y3 = F.relu(self.b3(F.relu(self.b3_reduce(x))))
        y4 = F.relu(self.b4(F.max_pool2d(x, 3, stride=1, padding=1)))
        return F.relu(torch.cat([y1, y2, y3, y4], dim=1) + x)


class GINNet(GraspNet):
    """GI-NNet.

    Args:
        f: the layer factory (``DenseLayers`` or ``SparseLayers``).
        in_channels: input channels n (4 for RGB-D, order depth, R, G, B).
        dropout: keep the reference's dropout layers (0.3, 0.3, 0.5); False removes them.
        loss_weights: per-map loss weights (pos, cos, sin, width).
    """

    def __init__(self, f: LayerFactory, in_channels: int = 4, dropout: bool = True,
                 loss_weights=(1.0, 1.0, 1.0, 1.0)):
        super().__init__()
        c = 32
        self.loss_weights = tuple(float(v) for v in loss_weights)
        self._add_stem(f, in_channels, c)
        self.drop1 = nn.Dropout(0.3) if dropout else nn.Identity()
        self.inc1, self.inc_bn1 = InceptionBlock(f), f.bn(4 * c)
        self.inc2, self.inc_bn2 = InceptionBlock(f), f.bn(4 * c)
        self.inc3, self.inc_bn3 = InceptionBlock(f), f.bn(4 * c)
        self.drop2 = nn.Dropout(0.3) if dropout else nn.Identity()
        self.inc4, self.inc_bn4 = InceptionBlock(f), f.bn(4 * c)
        self.inc5, self.inc_bn5 = InceptionBlock(f), f.bn(4 * c)
        self.drop3 = nn.Dropout(0.5) if dropout else nn.Identity()
        self._add_decoder(f, c)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The 32-channel map after conv6 (before the heads)."""
        x = self.drop1(self._stem(x))
        x = self.inc_bn1(self.inc1(x))
        x = self.inc_bn2(self.inc2(x))
        x = self.inc_bn3(self.inc3(x))
        x = self.drop2(x)
        x = self.inc_bn4(self.inc4(x))
        x = self.inc_bn5(self.inc5(x))
        return self._decode(self.drop3(x))

    def forward(self, x: torch.Tensor):
        """x: (B, n, 224, 224) float32 -> (pos in (0,1), cos, sin in (-1,1), width), each
        (B, 1, 224, 224)."""
        x = self.features(x)
        return (torch.sigmoid(self.pos_output(x)), torch.tanh(self.cos_output(x)),
                torch.tanh(self.sin_output(x)), self.width_output(x))
