#!/usr/bin/env python3
"""Position baselines that know only the training frames of the 7-Scenes excerpt split
(train 0-499, test 600-699): the mean training position, and the nearest training position
(a retrieval oracle), as median distances to the test positions (docs/real-7scenes.md)."""
import numpy as np

D = "../shared/data/7scenes_redkitchen_excerpt"
poses = [np.loadtxt(f"{D}/frame-{i:06d}.pose.txt") for i in range(700)]
train = np.array([p[:3, 3] for p in poses[:500]])
test = np.array([p[:3, 3] for p in poses[600:]])
mean_err = np.linalg.norm(test - train.mean(0), axis=1)
nearest = np.linalg.norm(test[:, None, :] - train[None, :, :], axis=2).min(1)
print(f"mean training position: median error {np.median(mean_err):.2f} m")
print(f"nearest training position: median distance {np.median(nearest):.2f} m")
