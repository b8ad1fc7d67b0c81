#!/usr/bin/env python3
"""What re-identification waited for, from lock-step `frames.jsonl` files of
`rpf eval pets09 --reid ocl` (scored by person, as `--people` does) or `rpf eval follow`
(its own labels), as README "A candidate that is clearly the target" counts them:

  waiting   target frames without output while the target's own track (IoU >= 0.5 with
            the label) scores above --delta-reid in that frame and in its evidence
  clear     the "clearly the target" re-identifications: on the label, on someone else,
            or where nobody is labelled
  runs      runs of consecutive frames above --clear-score, by length (6 = 6 or more),
            of tracks mostly on the label and of the others
  early     outputs while nobody is labelled, and how many of them are on a track that
            is on the label within the next 5 frames (the target entering before its box)

    python3 scripts/analysis/reid_waits.py D/ocl/task*/frames.jsonl [--people tests/data/pets09_s2l1_people.txt]
"""
import argparse, collections, json, re

from boxes import iou


def person_labels(gt_path, ids):
    """Frame (0-based) -> box of any of `ids` (the person's ground-truth ids), and the flag-0 frames."""
    boxes, ignored = {}, set()
    for line in open(gt_path):
        r = line.strip().split(",")
        if len(r) < 7 or int(r[1]) not in ids:
            continue
        f = int(r[0]) - 1
        if r[6] == "0":
            ignored.add(f)
        else:
            boxes[f] = dict(x=float(r[2]), y=float(r[3]), w=float(r[4]), h=float(r[5]))
    return boxes, ignored - set(boxes)


def load(path, people, gt):
    rows = [json.loads(t) for t in open(path)]
    task = re.search(r"task(\d+)", path)
    if people and task:
        t = int(task.group(1))
        ids = next((set(map(int, l.split("#")[0].split())) for l in open(people) if str(t) in l.split("#")[0].split()), {t})
        boxes, ignored = person_labels(gt, ids)
        for r in rows:
            r["gt"], r["ignored"] = boxes.get(r["frame"]), r["frame"] in ignored
    for r in rows:
        # `rpf demo`'s frames.jsonl names the output `bbox` and `target_track`.
        r.setdefault("output", r.get("bbox"))
        r.setdefault("output_track", r.get("target_track"))
        r.setdefault("ignored", False)
    return [r for r in rows if "decision" in r]


def run_args(ap):
    """The arguments every reader of runs takes: the frames, and how to score PETS09 by person."""
    ap.add_argument("frames", nargs="+")
    ap.add_argument("--people", help="PETS09 people file: score by person, as rpf eval pets09 --people")
    ap.add_argument("--gt", default="../shared/data/pets09_s2l1/gt/gt.txt")


def on_label(r, box):
    return bool(r["gt"]) and box is not None and iou(r["gt"], box) >= 0.5


def main():
    ap = argparse.ArgumentParser()
    run_args(ap)
    ap.add_argument("--delta-reid", type=float, default=0.7)
    ap.add_argument("--clear-score", type=float, default=0.85)
    a = ap.parse_args()
    c = collections.Counter()
    runs = {True: collections.Counter(), False: collections.Counter()}
    for path in a.frames:
        rows = load(path, a.people, a.gt)
        open_runs = {}
        for i, r in enumerate(rows):
            tracks = r["decision"]["tracks"]
            if r["gt"] and not r["ignored"] and r["output"] is None:
                own = [t for t in tracks if on_label(r, t["bbox"])]
                if own and own[0]["confidence"] > a.delta_reid and own[0]["evidence"] > a.delta_reid:
                    c["waiting"] += 1
            if "clearly the target" in r["decision"]["reason"]:
                c["clear, " + ("nobody labelled" if not r["gt"] else "on the label" if on_label(r, r["output"]) else "someone else")] += 1
            if r["gt"] is None and not r["ignored"] and r["output"] is not None:
                c["early: outputs while nobody is labelled"] += 1
                later = rows[i + 1 : i + 6]
                if any(on_label(q, next((t["bbox"] for t in q["decision"]["tracks"] if t["id"] == r["output_track"]), None)) for q in later):
                    c["early: ... on the label within 5 frames"] += 1
            seen = set()
            for t in tracks:
                if t["confidence"] > a.clear_score:
                    n, hits = open_runs.get(t["id"], (0, 0))
                    open_runs[t["id"]] = (n + 1, hits + on_label(r, t["bbox"]))
                    seen.add(t["id"])
            for tid in [t for t in open_runs if t not in seen]:
                n, hits = open_runs.pop(tid)
                runs[hits >= n / 2][min(n, 6)] += 1
        for n, hits in open_runs.values():
            runs[hits >= n / 2][min(n, 6)] += 1
    for k in sorted(c):
        print(f"{k}: {c[k]}")
    print(f"runs above {a.clear_score}, by length: on the label {sorted(runs[True].items())}, others {sorted(runs[False].items())}")


if __name__ == "__main__":
    main()
