#!/usr/bin/env python3
"""How the person followed while the target was absent became "the target", from
`frames.jsonl` files of `rpf eval follow` / `rpf eval pets09` (lock-step: `output`,
`output_track`) or `rpf demo` (realtime: `bbox`, `target_track`).

Every scored frame with an output and no label (*output while absent*; flag-0 frames
are `ignored` and left out) is counted under the decision that made its output id the
target: `re-identified`, `handed over`, `initial` (initial training or its relock), or
`other` (the tracker's id carried on since).

    python3 scripts/analysis/absent_origin.py out/pets/ocl/task*/frames.jsonl
"""
import collections, json, sys


def origin(reason):
    if "re-identified" in reason:
        return "re-identified"
    if "handed over" in reason:
        return "handed over"
    if "initial" in reason:
        return "initial"
    return "other"


def main():
    paths = sys.argv[1:]
    if not paths:
        sys.exit(__doc__)
    total = collections.Counter()
    for path in paths:
        became, current, n = {}, None, collections.Counter()
        for line in open(path):
            r = json.loads(line)
            reason = (r.get("decision") or {}).get("reason", "")
            target = r.get("output_track", r.get("target_track"))
            if target is not None and target != current:
                became[target] = origin(reason)
            if target is not None:
                current = target
            out = r.get("output", r.get("bbox"))
            if r.get("ignored") or out is None or r.get("gt") is not None:
                continue
            n[became.get(target, "other")] += 1
        print(path, " ".join(f"{k} {v}" for k, v in sorted(n.items())))
        total.update(n)
    if len(paths) > 1:
        print("all", " ".join(f"{k} {v}" for k, v in sorted(total.items())))


if __name__ == "__main__":
    main()
