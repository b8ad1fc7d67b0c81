#!/usr/bin/env python3
"""Three changes to re-identification checked on the frames of lock-step runs before
building any of them (README, "Where the default still fails"). Each reads what the
default decided and saw; none replays the learning, so each is an estimate of the
frames a change would touch, not of its score.

  lower-bar   re-identifying frames where the best track's evidence is in (BAR, δ_reid]
              and every other track scores at most δ_sw: whether that track is on the
              labelled target, on someone else, or nobody is labelled (a bar lowered
              for a candidate far ahead of everyone would output it there)
  aggregate   every track's target confidence from its part scores, aggregated as
              Eq. 3 (mean) and three other ways: how well each separates the labelled
              target's tracks from the others' (AUC, and the rates above δ_reid)
  exclusion   every re-identification, by whether the track it took had been in view
              beside the tracked target without touching its box (a rule that
              excluded such tracks, "a track seen with the target is not the target",
              would have blocked it)

    python3 scripts/analysis/reid_alternatives.py D/ocl/task*/frames.jsonl \
        --people tests/data/pets09_s2l1_people.txt
"""
import argparse
import bisect
import collections
import statistics

from reid_waits import load, on_label, run_args


def where(r, box):
    return "on the label" if on_label(r, box) else "nobody labelled" if not r["gt"] else "someone else"


def lower_bar(rows, bars, delta_reid, delta_sw, out):
    for r in rows:
        tracks = sorted(r["decision"]["tracks"], key=lambda t: -t["evidence"])
        if r["state"] != "re-identifying" or not tracks:
            continue
        best, others = tracks[0], tracks[1:]
        for bar in bars:
            if bar < best["evidence"] <= delta_reid and all(o["confidence"] <= delta_sw for o in others):
                out[bar][where(r, best["bbox"])] += 1


def aggregates(parts):
    v = [p for p in parts if p is not None]
    if not v:
        return {}
    s = sorted(v)
    whole = parts[4] if parts[4] is not None else parts[9]
    return {
        "mean (Eq. 3)": sum(v) / len(v),
        "median": statistics.median(v),
        "trimmed mean": sum(s[1:-1]) / (len(s) - 2) if len(s) >= 3 else sum(v) / len(v),
        "whole body only": whole if whole is not None else sum(v) / len(v),
    }


def aggregate(rows, pos, neg):
    for r in rows:
        if r["state"] == "initial-training":
            continue
        for t in r["decision"]["tracks"]:
            for k, v in aggregates(t["parts"]).items():
                (pos if on_label(r, t["bbox"]) else neg)[k].append(v)


def auc(p, n):
    n = sorted(n)
    return sum(bisect.bisect_left(n, x) + 0.5 * (bisect.bisect_right(n, x) - bisect.bisect_left(n, x)) for x in p) / len(p) / len(n)


def touching(a, b):
    return not (a["x"] + a["w"] < b["x"] or b["x"] + b["w"] < a["x"] or a["y"] + a["h"] < b["y"] or b["y"] + b["h"] < a["y"])


def exclusion(rows, out):
    beside, touched = set(), set()
    for r in rows:
        d = r["decision"]
        tracks = {t["id"]: t for t in d["tracks"]}
        if r["state"] == "tracking" and r["output_track"] in tracks:
            target = tracks[r["output_track"]]["bbox"]
            for i, t in tracks.items():
                if i != r["output_track"]:
                    (touched if touching(target, t["bbox"]) else beside).add(i)
        if ("clearly the target" in d["reason"] or "mean of its last" in d["reason"]) and r["output_track"] in tracks:
            tid = r["output_track"]
            seen = "beside the target, never touching it" if tid in beside - touched else "touched the target" if tid in touched else "new"
            out[(where(r, tracks[tid]["bbox"]), seen)] += 1


def main():
    ap = argparse.ArgumentParser()
    run_args(ap)
    ap.add_argument("--delta-reid", type=float, default=0.7)
    ap.add_argument("--delta-sw", type=float, default=0.35)
    ap.add_argument("--bars", type=float, nargs="+", default=[0.4, 0.5, 0.6])
    a = ap.parse_args()
    bars = {b: collections.Counter() for b in a.bars}
    pos, neg = collections.defaultdict(list), collections.defaultdict(list)
    reids = collections.Counter()
    for path in a.frames:
        rows = [r for r in load(path, a.people, a.gt) if not r.get("ignored")]
        lower_bar(rows, a.bars, a.delta_reid, a.delta_sw, bars)
        aggregate(rows, pos, neg)
        exclusion(rows, reids)
    print(f"lower-bar: re-identifying frames, best track's evidence in (bar, {a.delta_reid}], every other track <= {a.delta_sw}")
    for b, c in bars.items():
        print(f"  bar {b}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items())))
    print("aggregate: target tracks against the others' (frames after initial training)")
    for k in pos:
        p, n = pos[k], neg[k]
        print(
            f"  {k}: {len(p)} target / {len(n)} other track-frames, AUC {auc(p, n):.4f}, "
            f"above {a.delta_reid}: target {sum(x > a.delta_reid for x in p) / len(p):.3f}, others {sum(x > a.delta_reid for x in n) / len(n):.4f}"
        )
    print("exclusion: re-identifications, by what the track taken was")
    for (w, seen), v in sorted(reids.items()):
        print(f"  {w}, {seen}: {v}")


if __name__ == "__main__":
    main()
