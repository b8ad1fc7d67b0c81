"""PETS09's ground-truth person crops (`reid_crops/<id>/<frame>.jpg`) for the analysis
scripts: every crop resized to 128×256 RGB, with its id and frame, and the ImageNet
normalisation the OSNet exports take. Needs ffmpeg."""
import glob, os, subprocess
import numpy as np


def load(f):
    raw = subprocess.run(["ffmpeg", "-loglevel", "error", "-i", f, "-vf", "scale=128:256", "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
                         capture_output=True, check=True).stdout
    return np.frombuffer(raw, np.uint8).reshape(256, 128, 3)


def pets09_crops(shared):
    """(X [N, 256, 128, 3] uint8, ids [N], frames [N]) of every crop, sorted by path."""
    crops_dir = os.path.join(shared, "data/pets09_s2l1/reid_crops")
    files = sorted(glob.glob(crops_dir + "/*/*.jpg"))
    if not files:
        raise SystemExit(f"no crops under {crops_dir}")
    X = np.stack([load(f) for f in files])
    ids = np.array([int(f.split("/")[-2]) for f in files])
    frames = np.array([int(os.path.basename(f)[:-4]) for f in files])
    return X, ids, frames


def normalised(X):
    """NCHW float32, /255 then ImageNet mean and std, as the OSNet exports take it."""
    return ((X / 255.0 - [0.485, 0.456, 0.406]) / [0.229, 0.224, 0.225]).transpose(0, 3, 1, 2).astype(np.float32)
