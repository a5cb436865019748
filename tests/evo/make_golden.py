#!/usr/bin/env python3
"""Trajectory files as real tools write them, and evo 1.38.1's numbers on them, for
tests/evo_quirks.rs (run once; CI does not need evo).

    pip install evo==1.38.1 && python3 tests/evo/make_golden.py

The trajectories are made here (a seeded smooth hand-held path, an estimate in another frame
with drift and noise); no dataset file is copied. Each case is a ground-truth / estimate pair
written the way some tool writes it: repeated timestamps (with different poses, so which one is
associated matters), comment lines anywhere, CRLF line endings, scientific notation, EuRoC CSV
with spaces after the commas. evo reads those files itself. Tabs, several spaces and trailing
whitespace evo refuses (its TUM reader splits on single spaces); for those the golden values are
evo's on the canonical twin (`est.tum`), and the case records that evo refused the file.
Values go to tests/evo/golden.json.
"""
import copy
import json
import os

import numpy as np
from evo.core import metrics, sync
from evo.core.trajectory import PoseTrajectory3D
from evo.tools import file_interface
from scipy.spatial.transform import Rotation

HERE = os.path.dirname(os.path.abspath(__file__))
rng = np.random.RandomState(7)


def smooth_path(n):
    t = np.arange(n) / 30.0
    xyz = np.stack([0.6 * np.sin(0.7 * t), 0.3 * np.cos(0.5 * t) + 0.1 * t, 0.05 * np.sin(2.0 * t)], 1)
    rpy = np.stack([0.2 * np.sin(0.9 * t), 0.15 * np.cos(0.6 * t), 0.8 * t], 1)
    return xyz, Rotation.from_euler("xyz", rpy)


N_GT = 150
T0 = 1305031102.175304
gt_stamps = np.round(T0 + np.arange(N_GT) / 30.0, 6)
gt_xyz, gt_rot = smooth_path(N_GT)

# The estimate: frames 10..139, stamps jittered by up to 4 ms, in another world frame, with
# drift and noise.
idx = np.arange(10, 140)
est_stamps = np.round(gt_stamps[idx] + rng.uniform(-0.004, 0.004, len(idx)), 6)
world_rot = Rotation.from_euler("xyz", [0.1, -0.2, 0.7])
world_t = np.array([1.0, -2.0, 0.5])
drift = np.cumsum(rng.normal(0.0, 0.002, (len(idx), 3)), 0)
noise_rot = Rotation.from_rotvec(rng.normal(0.0, 0.01, (len(idx), 3)))
est_xyz = world_rot.apply(gt_xyz[idx] + drift) + world_t
est_rot = world_rot * gt_rot[idx] * noise_rot


def tum_lines(stamps, xyz, rot, fmt="{:.6f}", value="{:.9f}"):
    q = rot.as_quat()  # x y z w
    return [" ".join([fmt.format(s)] + [value.format(v) for v in (*p, *qq)]) for s, p, qq in zip(stamps, xyz, q)]


def euroc_lines(stamps, xyz, rot):
    q = rot.as_quat()
    return [
        ", ".join([str(int(round(s * 1e9)))] + ["{:.9f}".format(v) for v in (*p, q[3], q[0], q[1], q[2])])
        for s, p, q in zip(stamps, xyz, q)
    ]


def write(name, lines, header=None, newline="\n"):
    with open(os.path.join(HERE, name), "w", newline="") as f:
        if header:
            f.write(header + newline)
        for line in lines:
            f.write(line + newline)


def with_repeats(lines, at, shift):
    """Each line at index `at` is followed by a line with its timestamp and a moved position."""
    out = []
    for i, line in enumerate(lines):
        out.append(line)
        if i in at:
            f = line.split(" ")
            f[1] = "{:.9f}".format(float(f[1]) + shift)
            out.append(" ".join(f))
    return out


gt = tum_lines(gt_stamps, gt_xyz, gt_rot)
est = tum_lines(est_stamps, est_xyz, est_rot)
# Estimate stamps equal to ground-truth stamps (exact association where the repeats sit).
est_exact = tum_lines(gt_stamps[idx], est_xyz, est_rot)
write("gt.tum", gt, "# timestamp tx ty tz qx qy qz qw")
write("est.tum", est, "# timestamp tx ty tz qx qy qz qw")
write("est_exact.tum", est_exact)
# Repeats inside, at frames the estimate covers, and at the very end.
write("gt_repeats.tum", with_repeats(gt, {20, 21, 45, 80, 81, 82, 120, 149}, 0.05))
write("est_repeats.tum", with_repeats(est, {5, 30, 31, 77, 129}, -0.03))
commented = ["# tool v1.0 output", "# timestamp tx ty tz qx qy qz qw"] + est[:40] + ["# tracking lost, relocalised"] + est[40:] + ["# end"]
write("est_comments.tum", commented)
write("est_crlf.tum", est, "# timestamp tx ty tz qx qy qz qw", newline="\r\n")
write("est_sci.tum", tum_lines(est_stamps, est_xyz, est_rot, fmt="{:.16e}", value="{:.12e}"))
write("est_tabs.tum", [line.replace(" ", "\t") for line in est])
write("est_spaces.tum", [line.replace(" ", "   ") for line in est])
write("est_trailing.tum", [line + ("  " if i % 2 else " \t") for i, line in enumerate(est)])
write("gt_spaces.csv", euroc_lines(gt_stamps, gt_xyz, gt_rot), "#timestamp [ns], p_x [m], p_y [m], p_z [m], q_w, q_x, q_y, q_z")
write("est_spaces.csv", euroc_lines(est_stamps, est_xyz, est_rot), "#timestamp [ns], p_x [m], p_y [m], p_z [m], q_w, q_x, q_y, q_z")


def read(name):
    path = os.path.join(HERE, name)
    if name.endswith(".csv"):
        return file_interface.read_euroc_csv_trajectory(path)
    return file_interface.read_tum_trajectory_file(path)


def values(ref, est):
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.01)
    out = {"matched": int(ref.num_poses)}
    for align in ("none", "se3", "sim3"):
        e = copy.deepcopy(est)
        if align != "none":
            e.align(ref, correct_scale=(align == "sim3"))
        ape = metrics.APE(metrics.PoseRelation.translation_part)
        ape.process_data((ref, e))
        out[f"ate_{align}_rmse_m"] = ape.get_statistic(metrics.StatisticsType.rmse)
        if align == "se3":
            rot = metrics.APE(metrics.PoseRelation.rotation_angle_deg)
            rot.process_data((ref, e))
            out["ate_se3_rotation_rmse_deg"] = rot.get_statistic(metrics.StatisticsType.rmse)
    for relation, key in (
        (metrics.PoseRelation.translation_part, "rpe_translation_rmse_m"),
        (metrics.PoseRelation.rotation_angle_deg, "rpe_rotation_rmse_deg"),
    ):
        rpe = metrics.RPE(relation, delta=1, delta_unit=metrics.Unit.frames, all_pairs=False)
        rpe.process_data((ref, est))
        out[key] = rpe.get_statistic(metrics.StatisticsType.rmse)
    return out


CASES = [
    # (name, reference file, estimate file, format, file evo reads in place of the estimate)
    ("canonical", "gt.tum", "est.tum", "tum", None),
    ("repeated_reference", "gt_repeats.tum", "est.tum", "tum", None),
    ("repeated_estimate", "gt.tum", "est_repeats.tum", "tum", None),
    ("repeated_both", "gt_repeats.tum", "est_repeats.tum", "tum", None),
    ("repeated_reference_exact_stamps", "gt_repeats.tum", "est_exact.tum", "tum", None),
    ("comments", "gt.tum", "est_comments.tum", "tum", None),
    ("crlf", "gt.tum", "est_crlf.tum", "tum", None),
    ("scientific", "gt.tum", "est_sci.tum", "tum", None),
    ("tabs", "gt.tum", "est_tabs.tum", "tum", "est.tum"),
    ("several_spaces", "gt.tum", "est_spaces.tum", "tum", "est.tum"),
    ("trailing_whitespace", "gt.tum", "est_trailing.tum", "tum", "est.tum"),
    ("euroc_spaces_after_commas", "gt_spaces.csv", "est_spaces.csv", "euroc", None),
]

golden = {"evo": "1.38.1", "max_diff_s": 0.01, "cases": []}
for name, ref_file, est_file, fmt, twin in CASES:
    case = {"name": name, "reference": ref_file, "estimate": est_file, "format": fmt}
    if twin is not None:
        try:
            read(est_file)
            raise SystemExit(f"evo read {est_file}; expected it to refuse the file")
        except file_interface.FileInterfaceException:
            case["evo_refuses_estimate"] = True
            case["values_from_estimate"] = twin
    case.update(values(read(ref_file), read(twin or est_file)))
    golden["cases"].append(case)
    print(name, {k: v for k, v in case.items() if k.startswith(("matched", "ate_se3_rmse"))})

with open(os.path.join(HERE, "golden.json"), "w") as f:
    json.dump(golden, f, indent=1)
    f.write("\n")
