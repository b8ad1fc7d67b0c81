#!/usr/bin/env python3
"""How well fixed person embedders separate PETS09 identities on the ground-truth crops
(README, "The re-identification witness").

For each identity with >= 8 crops, its crops up to the median frame are the gallery; a
crop's score is its highest cosine similarity to that gallery. AUC = P(the identity's
later crop scores above another identity's crop). Also prints the task-11 pair
(target id 11, the woman in red id 10).

Run from the repo root with the project's venv (scripts/setup.sh makes it):
    .rpf/venv/bin/python scripts/analysis/reid_crop_separation.py [--shared ../shared]
Needs ffmpeg (to decode and resize the crops to 128x256).
"""
import argparse, os
import numpy as np
import onnxruntime as ort

from reid_crops import normalised, pets09_crops

ap = argparse.ArgumentParser()
ap.add_argument("--shared", default="../shared")
a = ap.parse_args()
models = os.path.join(a.shared, "models")
X, ids, frames = pets09_crops(a.shared)
so = ort.SessionOptions(); so.intra_op_num_threads = 2

def osnet(X):
    s = ort.InferenceSession(os.path.join(models, "osnet_x0_25_market1501.onnx"), so)
    x = normalised(X)
    return np.concatenate([s.run(None, {"images": x[i:i + 32]})[0] for i in range(0, len(x), 32)])

def retail(X):
    s = ort.InferenceSession(os.path.join(models, "person-reidentification-retail-0248.onnx"), so)
    x = X[..., ::-1].astype(np.float32)  # BGR 0-255, NHWC, batch 1
    return np.concatenate([s.run(None, {"inputs:0": x[i:i + 1]})[0] for i in range(len(x))])

for name, fn in [("pretrained OSNet x0_25 Market-1501", osnet), ("OpenVINO person-reidentification-retail-0248", retail)]:
    F = fn(X); F /= np.linalg.norm(F, axis=1, keepdims=True)
    aucs = []
    for i in np.unique(ids):
        m = ids == i
        if m.sum() < 8:
            continue
        cut = np.median(frames[m]); g = F[m][frames[m] <= cut]
        pos = (F[m][frames[m] > cut] @ g.T).max(1); neg = (F[~m] @ g.T).max(1)
        aucs.append((pos[:, None] > neg[None, :]).mean())
        if i == 11:
            pair = (pos.mean(), (F[ids == 10] @ g.T).max(1).mean(), np.median(neg))
    print(f"{name}: AUC mean {np.mean(aucs):.3f}, lowest {np.min(aucs):.3f}; "
          f"id 11 own later {pair[0]:.2f}, id 10 {pair[1]:.2f}, median other {pair[2]:.2f}")
