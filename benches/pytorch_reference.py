#!/usr/bin/env python3
"""PyTorch reference for the Rust benches: the same layer shapes, loss and optimiser, timed the
same way (median over rounds, untimed warm-up), so `cargo bench` can print the ratio of the two
in one run. Needs `torch` (PyPI); the Rust benches call it when it imports and skip it otherwise.

    python3 benches/pytorch_reference.py CASE [--threads N] [--json]
    python3 benches/pytorch_reference.py {training,flownet} --serve [--threads N]

CASE is one of:
  training   one optimiser step of the compact vision-only VIO model: 8 windows x 5 frame pairs
             at 64x192, FlowNetS (widths / 8) + fc 64, 2-layer LSTM 128 with dropout 0.2 between
             layers and on the output, pose head, MSE(t) + 100 MSE(r), AdamW(lr 1e-4, wd 0)
             (benches/training.rs)
  inference  one streaming step of compact vio-vision, batch 1, one frame pair, LSTM state kept
             (benches/inference.rs)
  flownet    the paper FlowNetS convolutions (widths 64..1024, LeakyReLU 0.1 after all but the
             last) on one frame pair at 256x512, and each layer alone (benches/conv_layers.rs)
  flownet-fc the same convolutions, then the encoder's projection to 256 (benches/inference.rs)
"""

import argparse
import json
import statistics
import sys
import time

import torch
from torch import nn

KERNELS = [7, 5, 5, 3, 3, 3, 3, 3, 3, 3]
STRIDES = [2, 2, 2, 1, 2, 1, 2, 1, 2, 1]
PAPER_WIDTHS = [64, 128, 256, 256, 512, 512, 512, 512, 1024, 1024]


def conv_stack(in_channels, widths, activate_last=False):
    layers = []
    c_in = in_channels
    for i, (k, s, c_out) in enumerate(zip(KERNELS, STRIDES, widths)):
        layers.append(nn.Conv2d(c_in, c_out, k, s, (k - 1) // 2, bias=True))
        if i < 9 or activate_last:
            layers.append(nn.LeakyReLU(0.1))
        c_in = c_out
    return nn.Sequential(*layers)


def output_hw(h, w):
    for k, s in zip(KERNELS, STRIDES):
        p = (k - 1) // 2
        h = (h + 2 * p - k) // s + 1
        w = (w + 2 * p - k) // s + 1
    return h, w


class CompactVioVision(nn.Module):
    """FlowNetS (compact) -> fc -> 2-layer LSTM -> [t, r] heads, as ModelConfig::preset(Compact,
    Vio, Single(Visual))."""

    def __init__(self, height=64, width=192, feature_dim=64, hidden=128, dropout=0.2):
        super().__init__()
        widths = [w // 8 for w in PAPER_WIDTHS]
        self.flownet = conv_stack(6, widths)
        h, w = output_hw(height, width)
        self.fc = nn.Linear(widths[-1] * h * w, feature_dim)
        # Dropout between the layers (nn.LSTM's own) and on the output, as TemporalLstm.
        self.lstm = nn.LSTM(feature_dim, hidden, num_layers=2, batch_first=True, dropout=dropout)
        self.out_dropout = nn.Dropout(dropout)
        self.tr = nn.Linear(hidden, 3)
        self.ro = nn.Linear(hidden, 3)

    def forward(self, x, b, t, state=None):
        f = self.fc(self.flownet(x).flatten(1)).reshape(b, t, -1)
        h, state = self.lstm(f, state)
        h = self.out_dropout(h)
        return torch.cat([self.tr(h), self.ro(h)], dim=-1), state


def median_ms(fn, rounds, per_round):
    fn()  # warm-up
    times = []
    for _ in range(rounds):
        fn()  # untimed, as the Rust benches' rounds
        start = time.perf_counter()
        for _ in range(per_round):
            fn()
        times.append((time.perf_counter() - start) * 1e3 / per_round)
    return statistics.median(times)


def training_step():
    """One optimiser step of the training case, as a function."""
    torch.manual_seed(0)
    batch, steps = 8, 5
    model = CompactVioVision().train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=0.0)
    x = torch.rand(batch * steps, 6, 64, 192) - 0.5
    target = torch.randn(batch, steps, 6) * 0.1
    mse = nn.MSELoss()

    def step():
        opt.zero_grad(set_to_none=True)
        pose, _ = model(x, batch, steps)
        loss = mse(pose[..., :3], target[..., :3]) + 100.0 * mse(pose[..., 3:], target[..., 3:])
        loss.backward()
        opt.step()

    return step


def training(rounds):
    ms = median_ms(training_step(), rounds, 3)
    return {"case": "training", "ms": ms, "pairs_per_s": 40 / ms * 1e3}


def serve(step):
    """Runs `step` on request, so that a Rust bench can interleave it with its own steps: each
    line on stdin is a count n; n steps run, each timed, and one JSON line
    {"ms": [...]} answers. Ends at end of input."""
    step()  # warm-up
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        times = []
        for _ in range(int(line)):
            start = time.perf_counter()
            step()
            times.append((time.perf_counter() - start) * 1e3)
        print(json.dumps({"ms": times}), flush=True)


def inference(rounds):
    torch.manual_seed(0)
    model = CompactVioVision().eval()
    x = torch.randn(1, 6, 64, 192)
    state = [None]

    def step():
        with torch.inference_mode():
            _, state[0] = model(x, 1, 1, state[0])

    return {"case": "inference", "ms": median_ms(step, rounds, 40)}


def flownet(rounds):
    torch.manual_seed(0)
    stack = conv_stack(6, PAPER_WIDTHS).eval()
    x = torch.randn(1, 6, 256, 512)
    with torch.inference_mode():
        total = median_ms(lambda: stack(x), rounds, 1)
        layers = []
        h = x
        convs = [m for m in stack if isinstance(m, nn.Conv2d)]
        for i, conv in enumerate(convs):
            act = (lambda y: nn.functional.leaky_relu(y, 0.1)) if i < 9 else (lambda y: y)
            inp = h
            layers.append(median_ms(lambda: act(conv(inp)), rounds, 1))
            h = act(conv(inp))
    return {"case": "flownet", "ms": total, "layer_ms": layers}


def flownet_step():
    """One call of the paper FlowNetS convolutions on one frame pair, as a function."""
    torch.manual_seed(0)
    stack = conv_stack(6, PAPER_WIDTHS).eval()
    x = torch.randn(1, 6, 256, 512)

    def step():
        with torch.inference_mode():
            stack(x)

    return step


def flownet_fc(rounds):
    """The paper FlowNetS encoder as benches/inference.rs times it: the convolutions, then the
    projection of the flattened 1024 x 4 x 8 features to 256 (Fc_Flownet)."""
    torch.manual_seed(0)
    stack = conv_stack(6, PAPER_WIDTHS).eval()
    h, w = output_hw(256, 512)
    fc = nn.Linear(PAPER_WIDTHS[-1] * h * w, 256).eval()
    x = torch.randn(1, 6, 256, 512)
    with torch.inference_mode():
        ms = median_ms(lambda: fc(stack(x).flatten(1)), rounds, 1)
    return {"case": "flownet-fc", "ms": ms}


def timed(fn):
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) * 1e3


def median_of(rounds, fn):
    fn()
    return statistics.median(fn() for _ in range(rounds))


def profile(rounds):
    """The rows of benches/training.rs --profile: the step's phases, then each operation alone at
    the step's shapes, forward and backward (names as the Rust bench prints them)."""
    torch.manual_seed(0)
    batch, steps = 8, 5
    n = batch * steps
    model = CompactVioVision().train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=0.0)
    x = torch.rand(n, 6, 64, 192) - 0.5
    target = torch.randn(batch, steps, 6) * 0.1
    mse = nn.MSELoss()

    def loss_of(pose):
        return mse(pose[..., :3], target[..., :3]) + 100.0 * mse(pose[..., 3:], target[..., 3:])

    phases = []
    for _ in range(rounds + 1):
        opt.zero_grad(set_to_none=True)
        t0 = time.perf_counter()
        loss = loss_of(model(x, batch, steps)[0])
        t1 = time.perf_counter()
        loss.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        phases.append(((t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3))
    phases = phases[1:]
    rows = [
        ["whole step: forward + loss / backward", statistics.median(p[0] for p in phases),
         statistics.median(p[1] for p in phases)],
        ["whole step: AdamW", statistics.median(p[2] for p in phases), 0.0],
    ]
    widths = [w // 8 for w in PAPER_WIDTHS]
    h, w, c_in = 64, 192, 6
    for i, (k, s, c_out) in enumerate(zip(KERNELS, STRIDES, widths)):
        conv = nn.Conv2d(c_in, c_out, k, s, (k - 1) // 2)
        act = (lambda y: nn.functional.leaky_relu(y, 0.1)) if i < 9 else (lambda y: y)
        xi = (torch.rand(n, c_in, h, w) - 0.5).requires_grad_(i > 0)
        with torch.no_grad():
            oh, ow = conv(xi[:1]).shape[2:]
        g = torch.randn(n, c_out, oh, ow)
        f = median_of(rounds, lambda: timed(lambda: act(conv(xi))))

        def backward():
            y = act(conv(xi))
            loss = (y * g).sum()
            return timed(loss.backward)

        b = median_of(rounds, backward)
        rows.append([f"{NAMES[i]} {c_in}->{c_out} k{k} s{s} at {h}x{w}", f, b])
        h, w, c_in = oh, ow, c_out
    flat = widths[-1] * h * w
    fc = nn.Linear(flat, 64)
    xf = torch.randn(n, flat, requires_grad=True)
    f = median_of(rounds, lambda: timed(lambda: fc(xf)))
    b = median_of(rounds, lambda: (lambda loss: timed(loss.backward))(fc(xf).sum()))
    rows.append([f"fc {flat}->64", f, b])
    lstm = nn.LSTM(64, 128, num_layers=2, batch_first=True, dropout=0.2).train()
    drop = nn.Dropout(0.2)
    feats = torch.randn(batch, steps, 64, requires_grad=True)
    f = median_of(rounds, lambda: timed(lambda: drop(lstm(feats)[0])))
    b = median_of(rounds, lambda: (lambda loss: timed(loss.backward))(drop(lstm(feats)[0]).sum()))
    rows.append([f"LSTM 2x128 over {batch}x{steps}x64 (dropout)", f, b])
    tr, ro = nn.Linear(128, 3), nn.Linear(128, 3)
    hidden = torch.randn(batch, steps, 128, requires_grad=True)

    def head():
        return loss_of(torch.cat([tr(hidden), ro(hidden)], dim=-1))

    f = median_of(rounds, lambda: timed(head))
    b = median_of(rounds, lambda: (lambda loss: timed(loss.backward))(head()))
    rows.append(["pose head + loss", f, b])
    return {"case": "profile", "rows": rows}


NAMES = ["conv1", "conv2", "conv3", "conv3_1", "conv4", "conv4_1", "conv5", "conv5_1", "conv6",
         "conv6_1"]

CASES = {
    "profile": (profile, 9),
    "training": (training, 5),
    "inference": (inference, 9),
    "flownet": (flownet, 7),
    "flownet-fc": (flownet_fc, 7),
}


# The cases --serve runs: each a function that builds the case and returns one step.
SERVED = {"training": training_step, "flownet": flownet_step}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("case", choices=sorted(CASES))
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--rounds", type=int, default=None)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument(
        "--serve",
        action="store_true",
        help="steps on request: a count per stdin line, their times as a JSON line "
        "(training, flownet)",
    )
    a = p.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    if a.serve:
        if a.case not in SERVED:
            p.error(f"--serve runs {', '.join(sorted(SERVED))}")
        serve(SERVED[a.case]())
        return 0
    fn, rounds = CASES[a.case]
    out = fn(a.rounds or rounds)
    out.update(torch=torch.__version__, threads=torch.get_num_threads())
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
