#!/usr/bin/env python3
"""Failed frames of lock-step `frames.jsonl` runs grouped into runs of consecutive
failures, longest first, with what each run was (README, "Where the default still
fails"). A frame fails where rpf's output is not on the labelled target (centre within
50 px, as `rpf eval` scores it) or where it outputs a box while nobody is labelled.

Per run: its frames, how many were
  absent   an output while nobody is labelled
  nodet    no track box on the target (IoU >= 0.5) and no output
  wait     a track on the target, no output (not re-identified yet)
  wrong    an output off the target
the range of the target's own track's score in the run, and the reason of its first
frame (numbers masked).

    python3 scripts/analysis/failure_segments.py D/ocl/task*/frames.jsonl \
        --people tests/data/pets09_s2l1_people.txt [--min 3] [--top 20]
    python3 scripts/analysis/failure_segments.py D/seed-0/frames.jsonl   # rpf eval follow or rpf demo: their own labels
"""
import argparse
import re

from boxes import iou, is_success
from reid_waits import load, run_args


def segments(rows):
    runs, cur = [], None
    for r in rows:
        d, gt, out = r["decision"], r["gt"], r["output"]
        ok = (gt is None and out is None) or is_success(out, gt)
        if ok:
            if cur:
                runs.append(cur)
            cur = None
            continue
        own = next((t for t in d["tracks"] if gt and iou(gt, t["bbox"]) >= 0.5), None)
        kind = "absent" if gt is None else "wrong" if out is not None else "wait" if own else "nodet"
        if cur is None or cur["last"] != r["frame"] - 1:
            if cur:
                runs.append(cur)
            cur = dict(first=r["frame"], last=r["frame"], kinds={}, own=[], reason=re.sub(r"-?\d+\.\d+", "N", d["reason"])[:120])
        cur["last"] = r["frame"]
        cur["kinds"][kind] = cur["kinds"].get(kind, 0) + 1
        if own:
            cur["own"].append(own["confidence"])
    if cur:
        runs.append(cur)
    return runs


def main():
    ap = argparse.ArgumentParser()
    run_args(ap)
    ap.add_argument("--min", type=int, default=3, help="shortest run listed")
    ap.add_argument("--top", type=int, default=20, help="runs listed")
    a = ap.parse_args()
    listed, total = [], 0
    for path in a.frames:
        rows = [r for r in load(path, a.people, a.gt) if not r.get("ignored")]
        for s in segments(rows):
            n = s["last"] - s["first"] + 1
            total += n
            if n >= a.min:
                listed.append((n, path, s))
    print(f"{total} failed frames")
    for n, path, s in sorted(listed, key=lambda x: -x[0])[: a.top]:
        o = s["own"]
        own = f"{min(o):.2f}-{max(o):.2f}" if o else "-"
        kinds = ", ".join(f"{k} {v}" for k, v in sorted(s["kinds"].items()))
        print(f"{path}: frames {s['first']}-{s['last']} ({n}: {kinds}), own track {own} | {s['reason']}")


if __name__ == "__main__":
    main()
