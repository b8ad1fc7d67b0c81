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

With `--mot ../shared/data/pets09_s2l1 --people tests/data/pets09_s2l1_people.txt`, an
"absent" re-identification also names the ground-truth id under the output (IoU >= 0.5)
and whether that id is the task's own person under a later id ("absent, same person"):
the ground truth gives a person who comes back into view a new id (README, "The same
person under several ids"). The task's id is read from its folder name (`taskNN`).
"""
import argparse, collections, json

from boxes import iou

ap = argparse.ArgumentParser()
ap.add_argument("--width", type=float, required=True, help="the frames' width in pixels")
ap.add_argument("--mot", help="a MOTChallenge folder (gt/gt.txt): name the person an absent re-identification took")
ap.add_argument("--people", help="the people file (ids that are one person), with --mot")
ap.add_argument("frames", nargs="+")
a = ap.parse_args()

gt = collections.defaultdict(dict)  # 0-based frame -> {id: box}
if a.mot:
    for line in open(f"{a.mot}/gt/gt.txt"):
        f, pid, x, y, w, h = line.split(",")[:6]
        gt[int(f) - 1][int(pid)] = {"x": float(x), "y": float(y), "w": float(w), "h": float(h)}
person = {}  # id -> the first id of its person
if a.people:
    for line in open(a.people):
        ids = [int(t) for t in line.split("#")[0].split()]
        for i in ids:
            person[i] = ids[0]


def under(frame, box):
    """The ground-truth id whose box the output covers (IoU >= 0.5), or None."""
    best = max(((iou(b, box), pid) for pid, b in gt[frame].items()), default=(0.0, None))
    return best[1] if best[0] >= 0.5 else None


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
        task = path.split("/")[-2]
        who = ""
        if kind == "absent" and a.mot:
            pid = under(r["frame"], r["output"])
            own = int(task.removeprefix("task"))
            if pid is not None and person.get(pid, pid) == person.get(own, own):
                kind = "absent, same person"
            who = f", on ground-truth id {pid}" if pid is not None else ", on no ground-truth person"
        born, b = first[r["output_track"]]
        edge = at_edge(b)
        counts[(kind, edge)] += 1
        recent = [t for q in rows[max(0, k - 4):k + 1] for t in (q.get("decision") or {}).get("tracks", []) if t["id"] == r["output_track"]]
        ts = sum(t["target_similarity"] for t in recent) / len(recent)
        os_ = sum(t["other_similarity"] for t in recent) / len(recent)
        sims[kind].append((ts, os_))
        print(f"{task} frame {r['frame']}: {kind:6s} track {r['output_track']}{who}, {r['frame'] - born} frames old, first box x {b['x']:.0f} w {b['w']:.0f}"
              f"{' (at the edge)' if edge else ''}; similarity to the nearest target / other sample {ts:.3f} / {os_:.3f}")
print()
for (kind, edge), n in sorted(counts.items()):
    print(f"{kind:6s} {'walked in at the edge' if edge else 'first seen inside the frame'}: {n}")
for kind, v in sorted(sims.items()):
    t, o = [x[0] for x in v], [x[1] for x in v]
    print(f"{kind:6s} target similarity {min(t):.3f}-{max(t):.3f}, other similarity {min(o):.3f}-{max(o):.3f}, margin {min(x - y for x, y in v):+.3f} to {max(x - y for x, y in v):+.3f}")
