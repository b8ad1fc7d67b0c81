#!/usr/bin/env python3
"""Who the `[reid] skip_occluded_scores` rule held back, from `frames.jsonl` files of
`rpf eval follow` / `rpf eval pets09` (lock-step) run with the option on, as README
"Scores of tracks behind another" counts them.

Each frame whose decision reads "target id N back behind track M" is counted by who
track N is: `target` (its box at IoU >= 0.5 with the label), `other` (a label, but not
on it) or `absent` (no label that frame: the target is not in view).

    python3 scripts/analysis/held_back.py D/seed-0/frames.jsonl [more ...]
"""
import argparse, json, re

from boxes import iou


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("frames", nargs="+")
    a = ap.parse_args()
    total = {"target": 0, "other": 0, "absent": 0}
    for path in a.frames:
        n = {"target": 0, "other": 0, "absent": 0}
        for line in open(path):
            r = json.loads(line)
            d = r.get("decision")
            m = d and re.match(r"target id (\d+) back behind track \d+", d["reason"])
            if not m:
                continue
            track = next(t for t in d["tracks"] if t["id"] == int(m.group(1)))
            gt = r["gt"]
            who = "absent" if not gt else ("target" if iou(gt, track["bbox"]) >= 0.5 else "other")
            n[who] += 1
            print(f"{path}: frame {r['frame']}: {who}")
        print(f"{path}: held back {sum(n.values())}: target {n['target']}, other {n['other']}, absent {n['absent']}")
        for k in total:
            total[k] += n[k]
    print(f"all: held back {sum(total.values())}: target {total['target']}, other {total['other']}, absent {total['absent']}")


if __name__ == "__main__":
    main()
