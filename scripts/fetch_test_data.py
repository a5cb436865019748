#!/usr/bin/env python3
"""Fetch the real test files into the layout the tests read (../shared/data by default).

    python3 scripts/fetch_test_data.py [--dest DIR] [--check]

Every file the tests read from ../shared/data is listed, with its SHA-256, in
tests/test-data.sha256 (tests/test_data.rs checks that list against ../shared/data). This
script downloads each listed file from its public source, checks its checksum, and writes it
under DIR (via a temporary file, renamed when the checksum matches). Files already present with
the right checksum are kept. `--check` only verifies DIR against the list.

Sources (the licences are the sources' own; nothing is copied into the repository):
- trajectories/: the evo project's test data (github.com/MichaelGrupp/evo, test/data/).
- kitti_poses/: KITTI odometry ground-truth poses (data_odometry_poses.zip, dataset/poses/).
- euroc_v1_01_micro/: the Kimera-VIO project's test fixture (tests/data/MicroEurocDataset/,
  EuRoC V1_01_easy), with the two ground-truth files from OpenVINS (ov_data/euroc_mav/; the
  20 Hz vicon2gt CSV from sqrtVINS's copy of that folder, at a pinned commit).
- 7scenes_redkitchen_excerpt/: the tsdf-fusion-python project's demo data (data/; Microsoft
  7-Scenes redkitchen).
"""
import argparse
import hashlib
import io
import os
import sys
import urllib.request
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MANIFEST = os.path.join(ROOT, "tests", "test-data.sha256")
GITHUB = "https://raw.githubusercontent.com"
KITTI_POSES_ZIP = "https://s3.eu-central-1.amazonaws.com/avg-kitti/data_odometry_poses.zip"
OPENVINS = f"{GITHUB}/rpng/open_vins/master/ov_data/euroc_mav"
# The 20 Hz vicon2gt CSV as RPNG's sqrtVINS (built on OpenVINS) keeps it, at a pinned commit.
SQRTVINS = f"{GITHUB}/rpng/sqrtVINS/89eb3449bfef5d72349cbebb9f526bcb83607165/ov_data/euroc_mav"
EUROC_GT = "euroc_v1_01_micro/mav0/state_groundtruth_estimate0/"

# Exact files first, then folders (the first rule whose prefix matches wins).
RULES = [
    (EUROC_GT + "groundtruth_tum_euroc_original__from_openvins.txt", f"{OPENVINS}/V1_01_easy_original.txt"),
    (EUROC_GT + "groundtruth_vicon2gt_20hz__from_openvins.csv", f"{SQRTVINS}/V1_01_easy.csv"),
    ("euroc_v1_01_micro/", f"{GITHUB}/MIT-SPARK/Kimera-VIO/master/tests/data/MicroEurocDataset/{{rest}}"),
    ("trajectories/", f"{GITHUB}/MichaelGrupp/evo/master/test/data/{{rest}}"),
    ("7scenes_redkitchen_excerpt/", f"{GITHUB}/andyzeng/tsdf-fusion-python/master/data/{{rest}}"),
    ("kitti_poses/", "zip:" + KITTI_POSES_ZIP + "#dataset/poses/{rest}"),
]


def manifest():
    with open(MANIFEST) as f:
        for line in f:
            digest, path = line.rstrip("\n").split("  ", 1)
            yield digest, path


def source(path):
    for prefix, url in RULES:
        if path == prefix or (prefix.endswith("/") and path.startswith(prefix)):
            return url.format(rest=path[len(prefix):])
    raise SystemExit(f"no source for {path}: add a rule to {__file__}")


def download(url):
    with urllib.request.urlopen(url, timeout=120) as r:
        return r.read()


_zips = {}


def fetch(url):
    if not url.startswith("zip:"):
        return download(url)
    archive, member = url[len("zip:"):].split("#", 1)
    if archive not in _zips:
        print(f"downloading {archive}", file=sys.stderr)
        _zips[archive] = zipfile.ZipFile(io.BytesIO(download(archive)))
    return _zips[archive].read(member)


def sha256_of(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dest", default=os.path.join(os.path.dirname(ROOT), "shared", "data"))
    ap.add_argument("--check", action="store_true", help="only verify --dest against the list")
    args = ap.parse_args()
    entries = list(manifest())
    bad = []
    for i, (digest, path) in enumerate(entries):
        target = os.path.join(args.dest, path)
        if os.path.isfile(target) and sha256_of(target) == digest:
            continue
        if args.check:
            bad.append(f"{target}: missing or wrong checksum")
            continue
        url = source(path)
        data = fetch(url)
        got = hashlib.sha256(data).hexdigest()
        if got != digest:
            bad.append(f"{path}: {url} has SHA-256 {got}, expected {digest}")
            continue
        os.makedirs(os.path.dirname(target), exist_ok=True)
        tmp = target + ".tmp"
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, target)
        if i % 100 == 0:
            print(f"{i + 1}/{len(entries)} {path}", file=sys.stderr)
    if bad:
        print("\n".join(bad), file=sys.stderr)
        raise SystemExit(f"{len(bad)} of {len(entries)} files failed")
    print(f"{len(entries)} files in {args.dest} match {os.path.relpath(MANIFEST, ROOT)}")


if __name__ == "__main__":
    main()
