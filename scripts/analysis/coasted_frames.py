#!/usr/bin/env python3
"""Coasted frames (reid's `coasting`, README "Coasting through a detector's miss") in
lock-step `frames.jsonl` files, as that section counts them: each coasted box is
  ok       within 50 px of the label (the success criterion),
  off      labelled, but farther,
  absent   nobody labelled,
and "covered" where another track covers more than 0.2 of the coasted box (the target
hidden behind someone: only `coast_hidden = true` coasts there).

    python3 scripts/analysis/coasted_frames.py D/ocl/task*/frames.jsonl [--people tests/data/pets09_s2l1_people.txt]
    python3 scripts/analysis/coasted_frames.py D/seed-*/frames.jsonl      # rpf eval follow (its own labels)
"""
import argparse, collections, json

from boxes import centre_distance
from reid_waits import load


def covered(a, b):
    w = min(a["x"] + a["w"], b["x"] + b["w"]) - max(a["x"], b["x"])
    h = min(a["y"] + a["h"], b["y"] + b["h"]) - max(a["y"], b["y"])
    return max(w, 0) * max(h, 0) / (a["w"] * a["h"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("frames", nargs="+")
    ap.add_argument("--people", help="PETS09 people file: score by person, as rpf eval pets09 --people")
    ap.add_argument("--gt", default="../shared/data/pets09_s2l1/gt/gt.txt")
    a = ap.parse_args()
    c = collections.Counter()
    for path in a.frames:
        for r in load(path, a.people, a.gt):
            if "coasted" not in r["decision"]["reason"] or r.get("ignored"):
                continue
            o, g = r["output"], r["gt"]
            kind = "absent" if g is None else "ok" if centre_distance(o, g) <= 50 else "off"
            hidden = max([covered(o, t["bbox"]) for t in r["decision"]["tracks"]] + [0]) > 0.2
            c[(kind, "covered" if hidden else "in plain view")] += 1
    for k in sorted(c):
        print(f"{k[0]:>6}, {k[1]:<13} {c[k]}")
    print(f"coasted frames: {sum(c.values())}")


if __name__ == "__main__":
    main()
