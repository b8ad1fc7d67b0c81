#!/usr/bin/env python3
"""Does a track's appearance stay like itself from one frame to the next, and
change when the tracker moves its id to someone else? (README, "Newcomers at the
frame's edge, and three more measurements"; the comparison at moves below: "The whole
table at one commit, and the paper's rule with OCL".)

For every track id seen in two consecutive frames of lock-step `frames.jsonl`
files, the cosine similarity of the pretrained OSNet's 512-d global features of
its two crops, filed by what the ground truth says about the id:
  same    - both boxes cover the same labelled person (IoU >= 0.5);
  switch  - they cover two different labelled persons.
and by whether another track covers more than 0.2 of either box.

Then, for every move whose first person is on another track in the same frame,
whether the moved id's appearance history prefers that person: the cosine of the
id's exponential mean feature (weight 0.1 for the newest, as BoT-SORT keeps one) over
its last 30 frames on its first person, and of its previous frame's feature alone,
to the crop the id moved to and to the crop of its first person. If it preferred
the first person at most moves, a tracker that weighs appearance into association
would keep the id there.

    .rpf/venv/bin/python scripts/analysis/track_continuity.py --video ../shared/data/demo/zed_following.mp4 \
        --labels tests/data/demo_zed_following_labels.txt D/seed-0/frames.jsonl
    .rpf/venv/bin/python scripts/analysis/track_continuity.py --mot ../shared/data/pets09_s2l1 D/ocl/task*/frames.jsonl

Run with the project's venv (onnxruntime, numpy); needs ffmpeg.
"""
import argparse, json, os, subprocess
from collections import defaultdict

import numpy as np
import onnxruntime as ort

from boxes import iou

ap = argparse.ArgumentParser()
ap.add_argument("frames", nargs="+", help="frames.jsonl files of one sequence (their tracks are pooled)")
ap.add_argument("--video", help="the sequence as a video (frame i = line i of --labels)")
ap.add_argument("--labels", help="OCLReID labels.txt of the target (with --video)")
ap.add_argument("--mot", help="a MOTChallenge folder (img1/, gt/gt.txt)")
ap.add_argument("--model", default="../shared/models/osnet_x0_25_market1501.onnx")
ap.add_argument("--cover", type=float, default=0.2)
a = ap.parse_args()

# Track boxes per frame, pooled over the files (tracking is the same in every task).
tracks = defaultdict(dict)
for path in a.frames:
    for line in open(path):
        r = json.loads(line)
        for t in (r.get("decision") or {}).get("tracks", []):
            b = t["bbox"]
            tracks[r["frame"]][t["id"]] = (b["x"], b["y"], b["w"], b["h"])

# Labelled persons per frame: {frame: {person: box}}.
people = defaultdict(dict)
if a.mot:
    for line in open(os.path.join(a.mot, "gt/gt.txt")):
        f, pid, x, y, w, h, flag = [float(v) for v in line.split(",")[:7]]
        if flag > 0:
            people[int(f) - 1][int(pid)] = (x, y, w, h)  # rpf's frames are 0-based
else:
    for i, line in enumerate(open(a.labels)):
        v = [float(x) for x in line.split()[-4:]]
        if v[2] > 0 and v[3] > 0:
            people[i]["target"] = tuple(v)


def probe(path):
    """(width, height) of an image or video file."""
    out = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries", "stream=width,height", "-of", "csv=p=0", path],
                         capture_output=True, check=True, text=True).stdout.split(",")
    return int(out[0]), int(out[1])


def decode(path, size):
    """Every frame of an image or video file of `size`, RGB."""
    raw = subprocess.run(["ffmpeg", "-loglevel", "error", "-i", path, "-f", "rawvideo", "-pix_fmt", "rgb24", "-"], capture_output=True, check=True).stdout
    return np.frombuffer(raw, np.uint8).reshape(-1, size[1], size[0], 3)


def image_path(i):
    return os.path.join(a.mot, "img1", f"{i + 1:06d}.jpg")


# Every frame of a sequence has one size: probed once, not per frame.
size = probe(image_path(0) if a.mot else a.video)
video = None if a.mot else decode(a.video, size)


def frame_rgb(i):
    return decode(image_path(i), size)[0] if a.mot else video[i]


def patch(img, b):
    """Bilinear 128x256 patch of a box (edge pixels repeat), as rpf cuts one."""
    x, y, w, h = b
    ys = np.clip(y + (np.arange(256) + 0.5) * h / 256 - 0.5, 0, img.shape[0] - 1)
    xs = np.clip(x + (np.arange(128) + 0.5) * w / 128 - 0.5, 0, img.shape[1] - 1)
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    y1, x1 = np.minimum(y0 + 1, img.shape[0] - 1), np.minimum(x0 + 1, img.shape[1] - 1)
    wy, wx = (ys - y0)[:, None, None], (xs - x0)[None, :, None]
    im = img.astype(np.float32)
    top = im[y0][:, x0] * (1 - wx) + im[y0][:, x1] * wx
    bot = im[y1][:, x0] * (1 - wx) + im[y1][:, x1] * wx
    return top * (1 - wy) + bot * wy


so = ort.SessionOptions()
so.intra_op_num_threads = 2
session = ort.InferenceSession(a.model, so)
mean, std = np.array([0.485, 0.456, 0.406]), np.array([0.229, 0.224, 0.225])
feats = {}
frames = sorted(tracks)
for n, f in enumerate(frames):
    img = frame_rgb(f)
    ids = sorted(tracks[f])
    x = np.stack([((patch(img, tracks[f][i]) / 255.0 - mean) / std).transpose(2, 0, 1) for i in ids]).astype(np.float32)
    out = session.run(None, {"images": x})[0]
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    for i, v in zip(ids, out):
        feats[(f, i)] = v
    if n % 100 == 0:
        print(f"features: frame {n + 1}/{len(frames)}", flush=True)


def box(b):
    return dict(zip("xywh", b))


def person(f, b):
    best = max(((iou(box(b), box(p)), pid) for pid, p in people[f].items()), default=(0, None))
    return best[1] if best[0] >= 0.5 else None


def covered(f, i):
    x, y, w, h = tracks[f][i]
    worst = 0.0
    for j, (u, v, s, t) in tracks[f].items():
        if j != i:
            iw = max(0, min(x + w, u + s) - max(x, u))
            ih = max(0, min(y + h, v + t) - max(y, v))
            worst = max(worst, iw * ih / max(w * h, 1e-9))
    return worst > a.cover


# (frame, id, its person in the frame before, in this frame) for every id seen in both.
pairs = [(f, i, person(f - 1, tracks[f - 1][i]), person(f, tracks[f][i]))
         for f in frames if f - 1 in tracks for i in tracks[f] if i in tracks[f - 1]]


rows = defaultdict(list)
for f, i, p0, p1 in pairs:
    if a.labels and not (p0 or p1):
        continue  # only the target is labelled: a pair without it says nothing
    if p0 and p0 == p1:
        kind = "same"
    elif p0 and p1:
        kind = "switch"
    elif a.labels and (p0 is None) != (p1 is None) and people[f] and people[f - 1]:
        kind = "switch"  # the labelled target under the id in one frame, labelled elsewhere in the other
    else:
        continue
    sim = float(feats[(f - 1, i)] @ feats[(f, i)])
    rows[(kind, covered(f, i) or covered(f - 1, i))].append((sim, f, i))

for (kind, cov), v in sorted(rows.items()):
    s = np.array([x[0] for x in v])
    q = np.quantile(s, [0.01, 0.05, 0.5, 0.95])
    print(f"{kind:6s} {'covered' if cov else 'clear  '} n={len(s):5d}  min {s.min():.3f}  q01 {q[0]:.3f}  q05 {q[1]:.3f}  median {q[2]:.3f}  q95 {q[3]:.3f}")
    if kind == "switch":
        print("   ", ", ".join(f"frame {f} id {i}: {sim:.3f}" for sim, f, i in sorted(v, key=lambda x: x[1])[:20]))


# Would the moved id's appearance history have kept it on its first person?
moves = []
for f, i, p0, p1 in pairs:
    if not p0 or p0 == p1:
        continue
    first = [j for j in sorted(tracks[f]) if j != i and person(f, tracks[f][j]) == p0]
    if not first:
        continue  # the first person is on no track in this frame: nothing to prefer
    j = first[0]
    mean = None
    for g in range(max(0, f - 30), f):
        if i in tracks.get(g, {}) and person(g, tracks[g][i]) == p0:
            v = feats[(g, i)]
            mean = v if mean is None else 0.9 * mean + 0.1 * v
            mean = mean / np.linalg.norm(mean)
    last = feats[(f - 1, i)]
    moved, kept = feats[(f, i)], feats[(f, j)]
    moves.append((float(mean @ kept) > float(mean @ moved), float(last @ kept) > float(last @ moved)))
    print(f"move at frame {f}: id {i} to another person, its first person on id {j}: "
          f"mean feature {float(mean @ moved):.3f} to the moved-to crop, {float(mean @ kept):.3f} to the first person's; "
          f"previous frame {float(last @ moved):.3f} / {float(last @ kept):.3f}")
if moves:
    print(f"the first person preferred at {sum(m[0] for m in moves)} of {len(moves)} moves by the mean feature, "
          f"{sum(m[1] for m in moves)} by the previous frame's")
