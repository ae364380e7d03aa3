"""ResNet-18 with torchvision's exact module layout, so torchvision checkpoints load strictly.

Why not ``torchvision.models.resnet18``: torchvision does not run beside this project's CPU torch
(SPEC §1), and a broken torchvision also breaks transformers. The architecture is the standard one
(He et al. 2016; torchvision's ``BasicBlock`` with the stride on the 3x3 conv, a 1x1 conv + BN
shortcut), and the parameter names are torchvision's (``conv1``, ``bn1``, ``layer1.0.conv1``,
``layer2.0.downsample.0``, ...). :func:`load_torchvision_weights` reads a torchvision ``.pth`` file
(e.g. ``resnet18-f37072fd.pth``) for users who have one; where torchvision is installed, the tests
check output equality against it.

``stages`` keeps the first N residual stages (4 = the full network; the Perceptual Alignment Filter
uses 3, i.e. features at stride 16, because it predicts a dense map).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
WIDTHS = (64, 128, 256, 512)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(inplanes, planes, 1, stride, bias=False), nn.BatchNorm2d(planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """ResNet-18 trunk; ``forward`` returns the feature map of every kept stage (strides 4..32)."""

    def __init__(self, stages: int = 4):
        super().__init__()
        if not 1 <= stages <= 4:
            raise ValueError(f"ResNet18: stages must be 1-4, got {stages}")
        self.stages = stages
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        inplanes = 64
        for k in range(stages):
            planes = WIDTHS[k]
            stride = 1 if k == 0 else 2
            layer = nn.Sequential(BasicBlock(inplanes, planes, stride), BasicBlock(planes, planes))
            setattr(self, f"layer{k + 1}", layer)
            inplanes = planes
        self.out_channels = WIDTHS[:stages]
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        feats = []
        for k in range(self.stages):
            x = getattr(self, f"layer{k + 1}")(x)
            feats.append(x)
        return feats


def normalize(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) in [0, 1] -> ImageNet-normalised, as torchvision's weights expect."""
    mean = torch.tensor(IMAGENET_MEAN, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def load_torchvision_weights(model: ResNet18, path: str | Path) -> list[str]:
    """Load a torchvision ResNet-18 state dict (``.pth``) into ``model``; the classifier (``fc``)
    and the stages the model does not keep are skipped and returned. Any other mismatch raises."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"ResNet-18 weights: {p} does not exist")
    sd = torch.load(p, map_location="cpu", weights_only=True)
    if isinstance(sd, dict) and "state_dict" in sd:
        sd = sd["state_dict"]
    kept = {f"layer{k + 1}." for k in range(model.stages)}
    skipped = [
        k
        for k in sd
        if k.startswith("fc.") or (k.startswith("layer") and k[: k.index(".") + 1] not in kept)
    ]
    own = {k: v for k, v in sd.items() if k not in skipped}
    try:
        missing, unexpected = model.load_state_dict(own, strict=False)
    except RuntimeError as e:  # shape mismatches
        raise ValueError(f"ResNet-18 weights {p}: {e}") from e
    if missing or unexpected:
        raise ValueError(
            f"ResNet-18 weights {p}: not a torchvision ResNet-18 state dict "
            f"(missing {missing[:5]}, unexpected {unexpected[:5]})"
        )
    return skipped
