#!/usr/bin/env python3
"""Golden values for tests/parity.rs, computed with PyTorch (run once; CI does not need torch).

    pip install torch safetensors && python3 tests/parity/make_golden.py

Each block is built with the authors' module names (models.py of the SelectFusion code:
FlowNet conv stack as Sequential(Conv2d, LeakyReLU), Fc_Flownet `fc.0`, RecImu / RecFeat
`lstm`, Soft_Mask `fc.0`, Hard_Mask `fc.0`/`fc.2` with the straight-through Gumbel-softmax,
PoseRegressor `tr_pred.0`/`ro_pred.0`) and torchvision's BasicBlock names. Weights, inputs and
outputs go to tests/parity/<block>.safetensors as `w.<name>`, `in.<name>`, `out.<name>`.
"""
import os

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
torch.manual_seed(0)
torch.set_default_dtype(torch.float32)


def save(name, module_prefix, module, inputs, outputs):
    tensors = {f"w.{module_prefix}{k}": v.detach().contiguous() for k, v in module.state_dict().items()
               if not k.endswith("num_batches_tracked")}
    tensors.update({f"in.{k}": v.detach().contiguous() for k, v in inputs.items()})
    tensors.update({f"out.{k}": v.detach().contiguous() for k, v in outputs.items()})
    save_file(tensors, os.path.join(HERE, f"{name}.safetensors"))


# 1. FlowNetS contracting encoder (widths / 16, 64x64 input), no activation after conv6_1
#    (the paper), then Fc_Flownet.
WIDTHS = [4, 8, 16, 16, 32, 32, 32, 32, 64, 64]
KERNELS = [7, 5, 5, 3, 3, 3, 3, 3, 3, 3]
STRIDES = [2, 2, 2, 1, 2, 1, 2, 1, 2, 1]
NAMES = ["conv1", "conv2", "conv3", "conv3_1", "conv4", "conv4_1", "conv5", "conv5_1", "conv6", "conv6_1"]


class FlowNetS(nn.Module):
    def __init__(self):
        super().__init__()
        c = 6
        for i, n in enumerate(NAMES):
            layers = [nn.Conv2d(c, WIDTHS[i], KERNELS[i], STRIDES[i], (KERNELS[i] - 1) // 2, bias=True)]
            if i < 9:
                layers.append(nn.LeakyReLU(0.1))
            setattr(self, n, nn.Sequential(*layers))
            c = WIDTHS[i]

    def forward(self, x):
        for n in NAMES:
            x = getattr(self, n)(x)
        return x


class FlowNetWithFc(nn.Module):
    def __init__(self, flat, d):
        super().__init__()
        self.flownet = FlowNetS()
        self.fc_flownet = nn.Module()
        self.fc_flownet.fc = nn.Sequential(nn.Linear(flat, d))

    def forward(self, x):
        f = self.flownet(x)
        return f, self.fc_flownet.fc(f.flatten(1))


net = FlowNetWithFc(64 * 1 * 1, 10)
x = torch.randn(2, 6, 64, 64)
conv, feat = net(x)
save("flownet", "", net, {"x": x}, {"conv6_1": conv, "feature": feat})

# 2. RecImu: 2-layer bidirectional LSTM, output at the last time step.
imu = nn.Module()
imu.lstm = nn.LSTM(6, 16, 2, batch_first=True, bidirectional=True)
x = torch.randn(3, 11, 6)
out, _ = imu.lstm(x)
save("bilstm", "", imu, {"x": x}, {"sequence": out, "last": out[:, -1, :]})

# 3. Soft_Mask: Linear(n, n) + sigmoid.
n = 12
soft = nn.Module()
soft.fc = nn.Sequential(nn.Linear(n, n), nn.Sigmoid())
x = torch.randn(4, n)
m = soft.fc(x)
save("soft_mask", "", soft, {"x": x}, {"mask": m, "fused": x * m})

# 4. Hard_Mask with fixed Gumbel noise, straight-through; gradient of a loss through the mask.
hard = nn.Module()
hard.fc = nn.Sequential(nn.Linear(n, n), nn.ReLU(), nn.Linear(n, 2 * n), nn.ReLU())
x = torch.randn(4, n)
u = torch.rand(4, n, 2)
g = -torch.log(-torch.log(u + 1e-20) + 1e-20)
tau = 0.7
logits = hard.fc(x).view(-1, n, 2)
y = F.softmax((logits + g) / tau, dim=-1)
_, ind = y.max(dim=-1)
y_hard = torch.zeros_like(y).view(-1, 2)
y_hard.scatter_(1, ind.view(-1, 1), 1)
y_hard = y_hard.view(*y.shape)
z = (y_hard - y).detach() + y
mask = z[:, :, 1]
fused = x * mask
weights = torch.linspace(-1.0, 1.0, n)
loss = (fused * weights).sum()
loss.backward()
save("hard_mask", "", hard, {"x": x, "gumbel": g, "loss_weights": weights},
     {"mask": mask, "fused": fused, "logits": logits, "grad_fc0_weight": hard.fc[0].weight.grad,
      "grad_fc2_bias": hard.fc[2].bias.grad})

# 5. RecFeat: 2-layer LSTM over a window from zero state.
rec = nn.Module()
rec.lstm = nn.LSTM(12, 16, 2, batch_first=True)
x = torch.randn(2, 5, 12)
out, (h, c) = rec.lstm(x)
save("lstm", "", rec, {"x": x}, {"sequence": out, "h": h, "c": c})

# 6. PoseRegressor and the absolute-pose head.
heads = nn.Module()
heads.tr_pred = nn.Sequential(nn.Linear(16, 3))
heads.ro_pred = nn.Sequential(nn.Linear(16, 3))
heads.p_pred = nn.Sequential(nn.Linear(16, 3))
heads.q_pred = nn.Sequential(nn.Linear(16, 4))
x = torch.randn(3, 16)
rel = torch.cat([heads.tr_pred(x), heads.ro_pred(x)], 1)
absolute = torch.cat([heads.p_pred(x), heads.q_pred(x)], 1)
save("heads", "", heads, {"x": x}, {"relative": rel, "absolute": absolute})


# 7. torchvision BasicBlock (8 -> 16 channels, stride 2, projection shortcut), eval mode with
#    non-trivial running statistics.
class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + self.downsample(x))


block = BasicBlock(8, 16, 2)
for bn in [block.bn1, block.bn2, block.downsample[1]]:
    bn.running_mean.uniform_(-0.5, 0.5)
    bn.running_var.uniform_(0.5, 2.0)
    bn.weight.data.uniform_(0.5, 1.5)
    bn.bias.data.uniform_(-0.2, 0.2)
block.eval()
x = torch.randn(2, 8, 16, 16)
save("basic_block", "", block, {"x": x}, {"y": block(x)})
print("wrote", sorted(f for f in os.listdir(HERE) if f.endswith(".safetensors")))

# 8. A whole tiny VIO hard-fusion model saved as a PyTorch .pth state dict with the module
#    prefixes selectfusion uses (flownet, fc_flownet, rec_imu, hard_mask, rec_feat,
#    pose_regressor), and its output in deterministic (argmax) mode for a 2-step window.
class TinyVio(nn.Module):
    def __init__(self):
        super().__init__()
        self.flownet = FlowNetS()
        self.fc_flownet = nn.Module()
        self.fc_flownet.fc = nn.Sequential(nn.Linear(64, 10))
        self.rec_imu = nn.Module()
        self.rec_imu.lstm = nn.LSTM(6, 16, 2, batch_first=True, bidirectional=True)
        self.hard_mask = nn.Module()
        self.hard_mask.fc = nn.Sequential(nn.Linear(42, 42), nn.ReLU(), nn.Linear(42, 84), nn.ReLU())
        self.rec_feat = nn.Module()
        self.rec_feat.lstm = nn.LSTM(42, 16, 2, batch_first=True)
        self.pose_regressor = nn.Module()
        self.pose_regressor.tr_pred = nn.Sequential(nn.Linear(16, 3))
        self.pose_regressor.ro_pred = nn.Sequential(nn.Linear(16, 3))

    def forward(self, visual, imu):
        fv = self.fc_flownet.fc(self.flownet(visual).flatten(1))
        fi = self.rec_imu.lstm(imu)[0][:, -1, :]
        c = torch.cat([fv, fi], 1)
        logits = self.hard_mask.fc(c).view(-1, 42, 2)
        mask = (logits[:, :, 1] > logits[:, :, 0]).float()
        fused = (c * mask).view(1, -1, 42)
        h, _ = self.rec_feat.lstm(fused)
        pose = torch.cat([self.pose_regressor.tr_pred(h), self.pose_regressor.ro_pred(h)], 2)
        return pose, mask


tiny = TinyVio()
visual = torch.randn(2, 6, 64, 64)
imu_x = torch.randn(2, 11, 6)
pose, mask = tiny(visual, imu_x)
torch.save(tiny.state_dict(), os.path.join(HERE, "tiny_vio_hard.pth"))
save_file({"in.visual": visual, "in.imu": imu_x, "out.pose": pose.detach(), "out.mask": mask.detach()},
          os.path.join(HERE, "tiny_vio_hard.io.safetensors"))
print("mask keep rate", float(mask.mean()))
