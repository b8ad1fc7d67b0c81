#!/usr/bin/env python3
"""One character per frame of `frames.jsonl` runs (lock-step `rpf eval`, whose output is
`output`, or `rpf demo`, whose output is `bbox`), 100 frames a line, so that
runs (seeds, configs) can be read against each other (README, "Newcomers at the frame's
edge, and three more measurements"):

  .  the output is on the labelled target (IoU >= 0.5)
  x  the output is on someone else
  -  the target is labelled and there is no output
  o  an output while no target is labelled
  _  a frame left out of scoring (PETS09's flag-0 rows, `ignored`)
     (blank) neither

    python3 scripts/analysis/timeline.py D/seed-*/frames.jsonl
"""
import json, sys

from boxes import iou

paths = sys.argv[1:]
if not paths:
    sys.exit(__doc__)
for path in paths:
    line = ""
    for text in open(path):
        r = json.loads(text)
        g, o = r.get("gt"), r.get("output", r.get("bbox"))
        line += "_" if r.get("ignored") else ("." if iou(g, o) >= 0.5 else "x") if g and o else "-" if g else "o" if o else " "
    print(path)
    for i in range(0, len(line), 100):
        print(f"{i:4d} |{line[i:i + 100]}|")
