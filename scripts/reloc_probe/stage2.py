"""Stage 2 of the probe: the temporal LSTM trained over windows of 5 on the frozen per-frame encoder
of `train.py lin 8 220` (FR=50), evaluated with the state carried over each take and with a
sliding window of 5. Usage: DIR=... python3 stage2.py"""
import numpy as np, torch, torch.nn as nn, sys, time, math, os
sys.argv = ['tr.py', 'lin', '0', '220']
os.environ['FR'] = '50'
exec(open(os.path.join(os.path.dirname(__file__), 'train.py')).read().split('net = Net()')[0])
mode = 'lin'
enc = Net(); enc.load_state_dict(torch.load(f'{DIR}/net-lin-8-220-50.pt')); enc.eval()
def pooled(x):
    with torch.no_grad():
        return torch.cat([enc.layers(enc.stem(x[i:i+500])).mean((2, 3)) for i in range(0, len(x), 500)])
Ftr = pooled(Xtr)
class S2(nn.Module):
    def __init__(s):
        super().__init__()
        s.fc = nn.Linear(128, 64); s.fc.load_state_dict(enc.fc.state_dict())
        s.lstm = nn.LSTM(64, 128, 2, batch_first=True, dropout=0.2); s.head = nn.Linear(128, 7)
    def forward(s, f, t):
        h, _ = s.lstm(s.fc(f).view(-1, t, 64)); return s.head(h.reshape(-1, 128))
torch.manual_seed(0)
net = S2(); opt = torch.optim.Adam(net.parameters(), 1e-3)
T = 5; n = len(Ftr) // T; epochs = int(os.environ.get('EP', 20))
def ev(k, win):
    net.eval()
    with torch.no_grad():
        f = pooled(X(k)); p = torch.tensor(Z[f'p{k}']).float()
        if win == 0: o = net(f, len(f))
        else:
            o = torch.stack([net(f[max(0, i - win + 1):i + 1], min(i + 1, win))[-1] for i in range(len(f))])
    net.train(); return ['%.2f' % v for v in err(o, p)]
for ep in range(epochs):
    for g in opt.param_groups: g['lr'] = 1e-5 + (1e-3 - 1e-5) * 0.5 * (1 + math.cos(math.pi * ep / epochs))
    perm = torch.randperm(n); tot = 0
    for i in range(0, n, 8):
        w = perm[i:i + 8]; idx = (w[:, None] * T + torch.arange(T)).reshape(-1)
        l = loss(net(Ftr[idx], T), Ptr[idx]); opt.zero_grad(); l.backward(); opt.step(); tot += l.item() * len(w)
    if ep % 5 == 4:
        print(ep, f'{tot/n:.3f}', 'carried', [ev(k, 0) for k in (100, 101, 102)], 'win5', [ev(k, 5) for k in (100, 101, 102)], flush=True)
