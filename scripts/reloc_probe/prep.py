"""Packs the MCAP takes written by export.sh into $DIR/room.npz (RGB, depth, pose per frame, the
pose as [p, qx, qy, qz, qw] on the qw >= 0 hemisphere)."""
import os, struct
import numpy as np
from mcap.reader import make_reader

DIR = os.environ.get("DIR", "/tmp/reloc_probe")

def rd_str(b, o):
    o = (o + 3) & ~3; n = struct.unpack_from('<I', b, o)[0]; o += 4
    return b[o:o+n-1].decode(), o + n
def parse_header(b):
    o = 4  # after the CDR encapsulation header
    sec, ns = struct.unpack_from('<iI', b, o); o += 8
    fid, o = rd_str(b, o)
    return sec + ns * 1e-9, o
def image(b):
    t, o = parse_header(b)
    o = (o + 3) & ~3
    h, w = struct.unpack_from('<II', b, o); o += 8
    enc, o = rd_str(b, o)
    o += 1; o = (o + 3) & ~3
    step, n = struct.unpack_from('<II', b, o); o += 8
    data = b[o:o+n]
    return t, enc, h, w, data
def pose(b):
    t, o = parse_header(b)
    o = 4 + ((o - 4 + 7) & ~7)  # float64 alignment, counted from the end of the encapsulation
    v = struct.unpack_from('<7d', b, o)
    return t, v
def load(path):
    rgb, dep, gt = [], [], []
    with open(path, 'rb') as f:
        for sch, ch, msg in make_reader(f).iter_messages():
            if ch.topic == '/camera/image_raw':
                t, enc, h, w, d = image(msg.data); rgb.append((t, np.frombuffer(d, np.uint8).reshape(h, w, 3)))
            elif ch.topic == '/camera/depth/image_raw':
                t, enc, h, w, d = image(msg.data); dep.append((t, np.frombuffer(d, np.float32).reshape(h, w)))
            elif ch.topic == '/ground_truth/pose':
                gt.append(pose(msg.data))
    return rgb, dep, gt

out = {}
for k in list(range(0, 100)) + list(range(100, 103)) + list(range(200, 321)):
    r, d, g = load(f"{DIR}/room/t{k}.mcap")
    gt_t = np.array([x[0] for x in g]); gv = np.array([x[1] for x in g])
    idx = [int(np.argmin(abs(gt_t - x[0]))) for x in r]
    P = gv[idx]; P[P[:, 6] < 0, 3:] *= -1
    out[f"x{k}"] = np.stack([x[1] for x in r]); out[f"d{k}"] = np.stack([x[1] for x in d]); out[f"p{k}"] = P
np.savez(f"{DIR}/room.npz", **out)
