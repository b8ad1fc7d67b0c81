#!/usr/bin/env python3
"""Every re-identification in lock-step `frames.jsonl` files, and whether the track it
took had walked in at the frame's left or right edge (README, "Newcomers at the frame's
edge, and three more measurements").

Per re-identification: the task, the frame, right (the output on the labelled target,
IoU >= 0.5), wrong (on someone else) or absent (no labelled target), the candidate's age
in frames, its first box (x, width) with whether it reached the left or right edge
(within 1 % of the frame's width), and its mean similarity to the nearest target and
nearest other memory sample over its last five frames (`target_similarity`,
`other_similarity`). Then the counts and the similarity ranges per kind.

    python3 scripts/analysis/reid_events.py --width 768 D/ocl/task*/frames.jsonl
"""
import argparse, collections, json

from boxes import iou

ap = argparse.ArgumentParser()
ap.add_argument("--width", type=float, required=True, help="the frames' width in pixels")
ap.add_argument("frames", nargs="+")
a = ap.parse_args()


def at_edge(b):
    margin = 0.01 * a.width
    return b["x"] <= margin or b["x"] + b["w"] >= a.width - margin


counts = collections.Counter()
sims = collections.defaultdict(list)
for path in a.frames:
    first = {}
    rows = [json.loads(line) for line in open(path)]
    for k, r in enumerate(rows):
        d = r.get("decision") or {}
        for t in d.get("tracks", []):
            first.setdefault(t["id"], (r["frame"], t["bbox"]))
        if "re-identified" not in d.get("reason", "") or not r["output"]:
            continue
        g = r["gt"]
        kind = "absent" if g is None else "right" if iou(g, r["output"]) >= 0.5 else "wrong"
        born, b = first[r["output_track"]]
        edge = at_edge(b)
        counts[(kind, edge)] += 1
        recent = [t for q in rows[max(0, k - 4):k + 1] for t in (q.get("decision") or {}).get("tracks", []) if t["id"] == r["output_track"]]
        ts = sum(t["target_similarity"] for t in recent) / len(recent)
        os_ = sum(t["other_similarity"] for t in recent) / len(recent)
        sims[kind].append((ts, os_))
        task = path.split("/")[-2]
        print(f"{task} frame {r['frame']}: {kind:6s} track {r['output_track']}, {r['frame'] - born} frames old, first box x {b['x']:.0f} w {b['w']:.0f}"
              f"{' (at the edge)' if edge else ''}; similarity to the nearest target / other sample {ts:.3f} / {os_:.3f}")
print()
for (kind, edge), n in sorted(counts.items()):
    print(f"{kind:6s} {'walked in at the edge' if edge else 'first seen inside the frame'}: {n}")
for kind, v in sorted(sims.items()):
    t, o = [x[0] for x in v], [x[1] for x in v]
    print(f"{kind:6s} target similarity {min(t):.3f}-{max(t):.3f}, other similarity {min(o):.3f}-{max(o):.3f}, margin {min(x - y for x, y in v):+.3f} to {max(x - y for x, y in v):+.3f}")
