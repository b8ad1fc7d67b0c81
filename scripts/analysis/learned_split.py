#!/usr/bin/env python3
"""Which person the online learning was taught, from `frames.jsonl` files of
`rpf eval follow` / `rpf eval pets09` (lock-step: `output`) or `rpf demo` (realtime:
`bbox`), as README "Not learning a doubtful target" counts them.

A learned frame is on the wrong person when the output's centre is more than 50 px
from the label's, or the target is unlabelled (the rule of tests/eval_follow.rs,
`frames_learned_from_the_wrong_person`). Each is also counted when the output was the
only track, and split by the target track's evidence (its mean over its last ζ_reid
scores) at or below --delta-reid.

    python3 scripts/analysis/learned_split.py out/demo/frames.jsonl [more ...] [--delta-reid 0.7]
"""
import argparse, json

from boxes import is_success


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("frames", nargs="+")
    ap.add_argument("--delta-reid", type=float, default=0.7)
    a = ap.parse_args()
    total = {}
    for path in a.frames:
        n = {"learned": 0, "wrong": 0, "wrong_alone": 0, "doubt_right": 0, "doubt_wrong": 0}
        for line in open(path):
            r = json.loads(line)
            out = r.get("output", r.get("bbox"))
            d = r.get("decision") or {}
            if not (d.get("learned") and r.get("state") == "tracking" and out):
                continue
            gt = r.get("gt")
            on = is_success(out, gt)
            target = r.get("output_track", r.get("target_track"))
            tracks = d.get("tracks") or []
            ev = next((t.get("evidence") for t in tracks if t["id"] == target), None)
            n["learned"] += 1
            if not on:
                n["wrong"] += 1
                n["wrong_alone"] += len(tracks) == 1
            if ev is not None and ev <= a.delta_reid:
                n["doubt_right" if on else "doubt_wrong"] += 1
        print(path, " ".join(f"{k} {v}" for k, v in n.items()))
        for k, v in n.items():
            total[k] = total.get(k, 0) + v
    if len(a.frames) > 1:
        print("all", " ".join(f"{k} {v}" for k, v in total.items()))


if __name__ == "__main__":
    main()
