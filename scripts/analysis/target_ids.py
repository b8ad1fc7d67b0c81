#!/usr/bin/env python3
"""Which tracker id covers the labelled target, frame by frame, from a lock-step
`frames.jsonl` of `rpf eval follow --reid fixed|ocl` (its per-track boxes), as runs
"id@first-last": `-` where no track covers the label at IoU >= 0.5; frames without a
label are left out. An id that returns after another id held the target, or that held
someone else between, is where the tracker moved ids between people.

    python3 scripts/analysis/target_ids.py D/seed-0/frames.jsonl
"""
import argparse, json

from boxes import iou


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("frames")
    a = ap.parse_args()
    runs = []
    for line in open(a.frames):
        r = json.loads(line)
        gt = r["gt"]
        if not gt:
            cur = None
        else:
            tracks = r.get("decision", {}).get("tracks", [])
            best = max(tracks, key=lambda t: iou(t["bbox"], gt), default=None)
            cur = best["id"] if best and iou(best["bbox"], gt) >= 0.5 else "-"
        if runs and runs[-1][0] == cur:
            runs[-1][2] = r["frame"]
        else:
            runs.append([cur, r["frame"], r["frame"]])
    print(" ".join(f"{c}@{s}-{e}" for c, s, e in runs if c is not None))


if __name__ == "__main__":
    main()
