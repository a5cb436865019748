"""Per-frame pose regression probe: a PyTorch copy of the compact relocalization ResNet18 (1/4 width)
with a linear pose head (`lin`) or the temporal LSTM over windows of 5 (`lstm`).
Usage: DIR=... [FR=50] python3 train.py lin|lstm EPOCHS NTAKES (20: takes 0-19; 220: with the
200 short takes)"""
import math, os, sys, time
import numpy as np, torch, torch.nn as nn
DIR = os.environ.get('DIR', '/tmp/reloc_probe')
torch.manual_seed(0); torch.set_num_threads(2)
Z = np.load(f'{DIR}/room.npz')
mode = sys.argv[1]; epochs = int(sys.argv[2]); ntakes = int(sys.argv[3]) if len(sys.argv) > 3 else 20
def X(k):
    x = torch.tensor(Z[f'x{k}']).float().permute(0, 3, 1, 2) / 255 - 0.43
    return x
FR = int(os.environ.get('FR', 50))
extra = (list(range(21,100)) + list(range(200,321)))[:max(0, ntakes - 20)]
tr = list(range(20)) + extra
Xtr = torch.cat([X(k)[:FR if k > 20 else None] for k in tr]); Ptr = torch.tensor(np.concatenate([Z[f'p{k}'][:FR if k > 20 else None] for k in tr])).float()
print('frames', len(Xtr))
class Block(nn.Module):
    def __init__(s, ci, co, st):
        super().__init__()
        s.c1 = nn.Conv2d(ci, co, 3, st, 1, bias=False); s.b1 = nn.BatchNorm2d(co)
        s.c2 = nn.Conv2d(co, co, 3, 1, 1, bias=False); s.b2 = nn.BatchNorm2d(co)
        s.ds = nn.Sequential(nn.Conv2d(ci, co, 1, st, bias=False), nn.BatchNorm2d(co)) if st != 1 or ci != co else None
    def forward(s, x):
        y = s.b2(s.c2(torch.relu(s.b1(s.c1(x)))))
        return torch.relu(y + (s.ds(x) if s.ds else x))
class Net(nn.Module):
    def __init__(s):
        super().__init__()
        w = [16, 32, 64, 128]
        s.stem = nn.Sequential(nn.Conv2d(3, 16, 7, 2, 3, bias=False), nn.BatchNorm2d(16), nn.ReLU(), nn.MaxPool2d(3, 2, 1))
        L = []; ci = 16
        for i, c in enumerate(w):
            L += [Block(ci, c, 1 if i == 0 else 2), Block(c, c, 1)]; ci = c
        s.layers = nn.Sequential(*L)
        s.fc = nn.Linear(128, 64)
        if mode == 'lstm':
            s.lstm = nn.LSTM(64, 128, 2, batch_first=True, dropout=0.2); s.head = nn.Linear(128, 7)
        else:
            s.head = nn.Linear(64, 7)
    def forward(s, x, t=1):
        f = s.fc(s.layers(s.stem(x)).mean((2, 3)))
        if mode == 'lstm':
            f, _ = s.lstm(f.view(-1, t, 64)); f = f.reshape(-1, 128)
        return s.head(f)
def loss(o, p):
    q = o[:, 3:] / o[:, 3:].norm(dim=1, keepdim=True).clamp(min=1e-12)
    return (o[:, :3] - p[:, :3]).abs().mean() + 10 * (q - p[:, 3:]).abs().mean()
def err(o, p):
    q = o[:, 3:] / o[:, 3:].norm(dim=1, keepdim=True)
    pe = (o[:, :3] - p[:, :3]).norm(dim=1)
    d = (q * p[:, 3:]).sum(1).abs().clamp(max=1)
    return pe.median().item(), (2 * torch.acos(d) * 57.3).median().item()
net = Net(); opt = torch.optim.Adam(net.parameters(), 1e-3)
T = 5; n = len(Xtr) // T
def evaluate(k):
    net.eval()
    with torch.no_grad():
        x = X(k); p = torch.tensor(Z[f'p{k}']).float()
        if mode == 'lstm':
            o = net(x[None].reshape(-1, 3, 64, 64), t=len(x))
        else: o = net(x)
    net.train(); return err(o, p)
t0 = time.time()
for ep in range(epochs):
    for g in opt.param_groups: g['lr'] = 1e-5 + (1e-3 - 1e-5) * 0.5 * (1 + math.cos(math.pi * ep / epochs))
    perm = torch.randperm(n); tot = 0
    for i in range(0, n, 8):
        w = perm[i:i + 8]
        idx = (w[:, None] * T + torch.arange(T)).reshape(-1)
        o = net(Xtr[idx], t=T); l = loss(o, Ptr[idx])
        opt.zero_grad(); l.backward(); opt.step(); tot += l.item() * len(w)
    if ep % 4 == 3 or ep == epochs - 1:
        print(ep, f'{tot / n:.3f}', 'train0', ['%.2f' % v for v in evaluate(0)], 'val', ['%.2f' % v for v in evaluate(20)], 'test', [['%.2f' % v for v in evaluate(k)] for k in (100, 101, 102)], f'{time.time() - t0:.0f}s', flush=True)

torch.save(net.state_dict(), f'{DIR}/net-{mode}-{epochs}-{ntakes}-{FR}.pt')
