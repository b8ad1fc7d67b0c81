#!/usr/bin/env python3
"""Part pooling across the box's width, uniform against centred (README, "Part pooling
towards the box's centre"): AUCs of the pretrained OSNet's part features on PETS09's
ground-truth crops, by part, before building `[reid] part_pooling`.

- within: for each id with >= 8 crops, its crops up to the median frame are the gallery;
  AUC = P(a later own crop is nearer the gallery (highest cosine) than another person's crop);
- returns: a person the ground truth gives a new id when they come back
  (tests/data/pets09_s2l1_people.txt): the earlier ids' crops are the gallery, the later
  id's crops the positives, every other person's crops the negatives.
Split by whether the (later) id is a tuning task (1, 3, 5, 9, 11, 13, 15, 18) or held out.
Parts are rows of the 16×8 feature map at the body proportions rpf falls back on
(head 0-0.18, torso 0.18-0.55, legs 0.5-0.9, feet 0.85-1, whole); columns are averaged
alike ("uniform") or with a Gaussian of σ = W/3 ("centred", what rpf builds) or W/4.

Run from the repo root with the project's venv (scripts/setup.sh makes it):
    .rpf/venv/bin/python scripts/analysis/part_pooling.py [--shared ../shared]
Needs ffmpeg (to decode and resize the crops to 128x256).
"""
import argparse, os
import numpy as np
import onnxruntime as ort

from reid_crops import normalised, pets09_crops

ap = argparse.ArgumentParser()
ap.add_argument("--shared", default="../shared")
ap.add_argument("--people", default="tests/data/pets09_s2l1_people.txt")
a = ap.parse_args()
X, ids, frames = pets09_crops(a.shared)
s = ort.InferenceSession(os.path.join(a.shared, "models/osnet_x0_25_market1501_featuremap.onnx"))
x = normalised(X)
F = np.concatenate([s.run(None, {"images": x[i:i + 32]})[0] for i in range(0, len(x), 32)])  # N, 128, 16, 8
people = [[int(t) for t in l.split()] for l in open(a.people) if l.strip() and not l.startswith("#")]
person = {i: i for i in np.unique(ids)}
for p in people:
    for i in p:
        person[i] = p[0]
pid = np.array([person[i] for i in ids])
tuning = {1, 3, 5, 9, 11, 13, 15, 18}
H, W = F.shape[2], F.shape[3]

def columns(kind):
    c = np.arange(W) - (W - 1) / 2
    if kind == "uniform":
        return np.ones(W) / W
    w = np.exp(-0.5 * (c / {"centred W/3": W / 3, "centred W/4": W / 4}[kind]) ** 2)
    return w / w.sum()

bands = {"head": (0, 0.18), "torso": (0.18, 0.55), "legs": (0.5, 0.9), "feet": (0.85, 1.0), "whole": (0, 1)}

def features(kind, band):
    t, b = bands[band]
    r0 = min(int(np.floor(t * H)), H - 1); r1 = max(int(np.ceil(b * H)), r0 + 1)
    f = (F[:, :, r0:r1, :] * columns(kind)).sum(3).mean(2)
    return f / np.linalg.norm(f, axis=1, keepdims=True)

def auc(pos, neg):
    return (pos[:, None] > neg[None, :]).mean()

def within(f, half):
    out = []
    for i in np.unique(ids):
        m = ids == i
        if m.sum() < 8 or (i in tuning) != (half == "tuning"):
            continue
        g = f[m & (frames <= np.median(frames[m]))]
        out.append(auc((f[m & (frames > np.median(frames[m]))] @ g.T).max(1), (f[pid != person[i]] @ g.T).max(1)))
    return np.mean(out)

def returns(f, half):
    out = []
    for p in people:
        for k in range(1, len(p)):
            if (p[k] in tuning) != (half == "tuning"):
                continue
            g = f[np.isin(ids, p[:k])]
            out.append(auc((f[ids == p[k]] @ g.T).max(1), (f[pid != p[0]] @ g.T).max(1)))
    return np.mean(out)

print(f"{'part':6s} {'pooling':12s} {'within, tuning':>15s} {'within, held-out':>17s} {'returns, tuning':>16s} {'returns, held-out':>18s}")
for band in bands:
    for kind in ["uniform", "centred W/3", "centred W/4"]:
        f = features(kind, band)
        print(f"{band:6s} {kind:12s} {within(f, 'tuning'):15.3f} {within(f, 'held'):17.3f} {returns(f, 'tuning'):16.3f} {returns(f, 'held'):18.3f}")
