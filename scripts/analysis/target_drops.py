#!/usr/bin/env python3
"""Every frame where Algorithm 1 dropped a tracked target (its score at or below
δ_sw), with what the ground truth says about it. (README, "The whole table at one
commit".)

Per drop: whether the dropped id was on the labelled target (IoU >= 0.5), whether
another track touched its box in that frame, and, for the frames after it while the
same id stayed in view and reid output nothing, on how many the id was still on the
target and on how many it was not. A rule that kept following a low-scoring target
while nobody touches it would gain the first count and follow someone else for the
second.

    python3 scripts/analysis/target_drops.py D/ocl/task*/frames.jsonl
"""
import json
import re
import sys

from boxes import iou

DROP = re.compile(r"target id (\d+) at (-?[\d.]+) ≤ δ_sw: dropped")


totals = {"alone": [0, 0, 0], "touched": [0, 0, 0]}  # drops, frames on the target after, frames not
for path in sys.argv[1:]:
    records = [json.loads(line) for line in open(path)]
    for k, r in enumerate(records):
        m = DROP.search((r.get("decision") or {}).get("reason", ""))
        if not m:
            continue
        tid = int(m.group(1))
        tracks = {t["id"]: t["bbox"] for t in r["decision"]["tracks"]}
        box = tracks[tid]
        near = [j for j, b in tracks.items() if j != tid and iou(b, box) > 0]  # the boxes touch
        on = r.get("gt") is not None and iou(box, r["gt"]) >= 0.5
        after_on = after_off = 0
        for s in records[k + 1:]:
            now = {t["id"]: t["bbox"] for t in (s.get("decision") or {}).get("tracks", [])}
            if tid not in now or s.get("output_track") is not None:
                break
            if s.get("gt") is not None and iou(now[tid], s["gt"]) >= 0.5:
                after_on += 1
            else:
                after_off += 1
        kind = "touched" if near else "alone"
        totals[kind][0] += 1
        totals[kind][1] += after_on
        totals[kind][2] += after_off
        print(f"{path}: frame {r['frame']}: id {tid} at {m.group(2)}, {'on the target' if on else 'not on the target'}, "
              f"touched by {near or 'no track'}; then {after_on} frames on the target, {after_off} not")
for kind, (n, on, off) in totals.items():
    print(f"{kind}: {n} drops; after them, while the id stayed and nothing was output: {on} frames on the target, {off} not")
