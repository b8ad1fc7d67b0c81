"""Box helpers shared by the analysis scripts (boxes as in `frames.jsonl`: x, y, w, h)."""


def iou(a, b):
    iw = max(0.0, min(a["x"] + a["w"], b["x"] + b["w"]) - max(a["x"], b["x"]))
    ih = max(0.0, min(a["y"] + a["h"], b["y"] + b["h"]) - max(a["y"], b["y"]))
    inter = iw * ih
    union = a["w"] * a["h"] + b["w"] * b["h"] - inter
    return inter / union if union > 0 else 0.0


def centre_distance(a, b):
    return (((a["x"] + a["w"] / 2) - (b["x"] + b["w"] / 2)) ** 2 + ((a["y"] + a["h"] / 2) - (b["y"] + b["h"] / 2)) ** 2) ** 0.5


def is_success(out, gt):
    """`rpf eval`'s success: an output whose centre is within 50 px of the label's."""
    return out is not None and gt is not None and centre_distance(out, gt) <= 50.0
