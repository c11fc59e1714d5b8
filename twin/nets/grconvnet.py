"""GR-ConvNet (Kumra et al. 2020), dense or Edge-PopUp sparse, from one definition.

Layers are exactly those of the authors' public implementation (Kumra et al., github.com/skumra/robotic-grasping), C = 32:
conv1 9x9 -> conv2 4x4/2 -> conv3 4x4/2 (each BN, ReLU) -> 5 residual blocks -> conv4, conv5
transposed 4x4/2 (BN, ReLU) -> conv6 transposed 9x9 -> four 2x2 heads (pos, cos, sin, width).
For a (B, n, 224, 224) input the maps are (B, 1, 224, 224); with n = 4 the dense network has
1,900,900 parameters.
"""
from __future__ import annotations

from typing import Dict, Optional, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from .layers import LayerFactory

MAP_NAMES = ("pos", "cos", "sin", "width")


class GraspNet(nn.Module):
    """Base of the grasp networks: the four output maps and the training loss.

    Subclasses set ``self.loss_weights`` (per-map weights of the loss, order pos, cos, sin, width).
    """

    loss_weights: Tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def compute_loss(self, pred: Sequence[torch.Tensor], target,
                     weights: Optional[Sequence[float]] = None
                     ) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
        """Smooth-L1 loss of each map, weighted and summed.

        Args:
            pred: (pos, cos, sin, width), each (B, 1, H, W), as returned by ``forward``.
            target: a (B, 4, H, W) tensor (channels pos, cos 2θ, sin 2θ, width / WIDTH_NORM, as
                ``twin.perception.decode.make_targets`` writes them) or a sequence of four (B, 1, H, W).
            weights: per-map weights (pos, cos, sin, width); default ``self.loss_weights``.

        Returns:
            (total loss, {map name: unweighted smooth-L1 of that map}).
        """
        if isinstance(target, torch.Tensor):
            if target.dim() != 4 or target.shape[1] != 4:
                raise ValueError(f"target must be (B, 4, H, W), got {tuple(target.shape)}")
            target = target.unbind(1)
            target = [t.unsqueeze(1) for t in target]
        w = self.loss_weights if weights is None else tuple(float(v) for v in weights)
        if len(w) != 4:
            raise ValueError(f"loss weights must be 4 numbers (pos, cos, sin, width), got {w}")
        parts = {}
        total = 0.0
        for name, p, t, wi in zip(MAP_NAMES, pred, target, w):
            loss = F.smooth_l1_loss(p.float(), t.to(p.device, torch.float32))
            parts[name] = loss
            total = total + wi * loss
        return total, parts

    # The stem and the decoder are the same in both architectures. They register their layers
    # on the model itself (names conv1..bn3 and conv4..width_output) and in this order, which is
    # the order the frozen weights of a sparse model are drawn in from its seed.
    def _add_stem(self, f: LayerFactory, in_channels: int, c: int) -> None:
        """conv1 9x9 -> conv2 4x4/2 -> conv3 4x4/2, each with a batch norm."""
        self.conv1 = f.conv(in_channels, c, 9, stride=1, padding=4)
        self.bn1 = f.bn(c)
        self.conv2 = f.conv(c, 2 * c, 4, stride=2, padding=1)
        self.bn2 = f.bn(2 * c)
        self.conv3 = f.conv(2 * c, 4 * c, 4, stride=2, padding=1)
        self.bn3 = f.bn(4 * c)

    def _add_decoder(self, f: LayerFactory, c: int) -> None:
        """conv4, conv5 transposed 4x4/2 (with batch norms), conv6 transposed 9x9, four 2x2
        heads."""
        self.conv4 = f.deconv(4 * c, 2 * c, 4, stride=2, padding=1, output_padding=1)
        self.bn4 = f.bn(2 * c)
        self.conv5 = f.deconv(2 * c, c, 4, stride=2, padding=2, output_padding=1)
        self.bn5 = f.bn(c)
        self.conv6 = f.deconv(c, c, 9, stride=1, padding=4)
        self.pos_output = f.conv(c, 1, 2)
        self.cos_output = f.conv(c, 1, 2)
        self.sin_output = f.conv(c, 1, 2)
        self.width_output = f.conv(c, 1, 2)

    def _stem(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        return F.relu(self.bn3(self.conv3(x)))

    def _decode(self, x: torch.Tensor) -> torch.Tensor:
        """conv4 .. conv6: the 32-channel map the heads read."""
        x = F.relu(self.bn4(self.conv4(x)))
        x = F.relu(self.bn5(self.conv5(x)))
        return self.conv6(x)


class ResidualBlock(nn.Module):
    """conv3x3 -> BN -> ReLU -> conv3x3 -> BN, plus the input."""

    def __init__(self, f: LayerFactory, channels: int):
        super().__init__()
        self.conv1 = f.conv(channels, channels, 3, padding=1)
        self.bn1 = f.bn(channels)
        self.conv2 = f.conv(channels, channels, 3, padding=1)
        self.bn2 = f.bn(channels)

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        return self.bn2(self.conv2(y)) + x


class GRConvNet(GraspNet):
    """GR-ConvNet; linear heads.

    Args:
        f: the layer factory (``DenseLayers`` or ``SparseLayers``).
        in_channels: input channels n (4 for RGB-D, order depth, R, G, B).
        channels: C (32 in the paper; other values change the parameter count).
        dropout: dropout probability before each head (0 = none, as the paper's recipe).
        loss_weights: per-map loss weights (pos, cos, sin, width).
    """

    def __init__(self, f: LayerFactory, in_channels: int = 4, channels: int = 32,
                 dropout: float = 0.0, loss_weights=(1.0, 1.0, 1.0, 1.0)):
        super().__init__()
        c = channels
        self.loss_weights = tuple(float(v) for v in loss_weights)
        self._add_stem(f, in_channels, c)
        self.res1 = ResidualBlock(f, 4 * c)
        self.res2 = ResidualBlock(f, 4 * c)
        self.res3 = ResidualBlock(f, 4 * c)
        self.res4 = ResidualBlock(f, 4 * c)
        self.res5 = ResidualBlock(f, 4 * c)
        self._add_decoder(f, c)
        self.dropout = nn.Dropout(p=dropout) if dropout > 0 else nn.Identity()

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The 32-channel map after conv6 (before the heads)."""
        x = self._stem(x)
        return self._decode(self.res5(self.res4(self.res3(self.res2(self.res1(x))))))

    def forward(self, x: torch.Tensor):
        """x: (B, n, 224, 224) float32 -> (pos, cos, sin, width), each (B, 1, 224, 224)."""
        x = self.dropout(self.features(x))
        return (self.pos_output(x), self.cos_output(x), self.sin_output(x),
                self.width_output(x))
