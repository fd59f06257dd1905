#!/usr/bin/env python3
"""Our forest trainer against scikit-learn's RandomForestClassifier on the same training pixels.

What it measures
  Per-pixel part classification (F1 per class, mean F1 over the robot's parts) and training time of
  two random decision forests trained on exactly the same sampled pixels of the same synthetic
  depth images and evaluated on exactly the same test pixels:
  - ours: `armpose train` (5 trees, 100 candidate features per node, >= 15 samples per leaf, Gini,
    depth-difference features drawn afresh at every node, every image for every tree), evaluated
    with `armpose eval --stride 2 --no-cleanup` (the forest alone; the default clean-up beside);
  - scikit-learn's RandomForestClassifier, the implementation Bohg et al. (ICRA 2014) used:
    n_estimators=5, max_features=100, min_samples_leaf=15, criterion="gini", n_jobs=2, on a fixed
    pool of 500 features of our kind, precomputed with numpy for every sample.
  The pixels are the ones `armpose train --export-samples` wrote (2000 foreground + 1000 background
  per image); the test pixels are every 2nd pixel in x and y with valid depth of the first test
  frames, the pixels `armpose eval --stride 2` scores.
  Times: ours is the training time `armpose train` prints (without reading the images); for
  scikit-learn the feature precomputation and the fit are timed separately (reading the PNGs is
  timed apart and counted in neither).

How to run (from any directory; the repository root is the parent of benches/):
  python3 benches/forest_vs_sklearn.py [--reuse] [--work /tmp/armpose-sklearn] ...
  It renders a 300-frame training set and a 20-frame test set under --work (--reuse keeps complete
  ones from an earlier run), builds target/release/armpose with `cargo build --release -p armpose`
  (a no-op when it is up to date; --no-build skips that) and runs a copy of it from --work (so that
  a rebuild of target/ meanwhile cannot mix builds), trains, evaluates, prints a table and writes
  benches/results/forest_vs_sklearn.json. It takes several minutes and a few GB of memory
  (the training feature matrix is 900,000 x 500 float32, 1.8 GB).

What it needs
  Python 3 with numpy, pillow and scikit-learn (`pip install numpy pillow scikit-learn`), and cargo
  unless --no-build is given with the binary already built.
"""
import argparse
import hashlib
import json
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import time

try:
    import numpy as np
    from PIL import Image
    import sklearn
    from sklearn.ensemble import RandomForestClassifier
    MISSING = None
except ImportError as e:  # reported after argparse, so that --help works without them
    MISSING = e.name or str(e)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_BIN = os.path.join(ROOT, "target", "release", "armpose")
DEFAULT_OUT = os.path.join(ROOT, "benches", "results", "forest_vs_sklearn.json")
# What invalid (0), outside and too far pixels read, millimetres: `armpose train --d-max-mm` default.
D_MAX = 3000
# Dataset label values below this are background (0 no return, 1 background, 2 static robot body).
LABEL_FIRST_PART = 3
BACKGROUND = 0
# The scikit-learn forest: the paper's settings, matched to ours.
SKLEARN_PARAMS = dict(n_estimators=5, max_features=100, min_samples_leaf=15, criterion="gini", n_jobs=2, random_state=0)
# The eval grid: every 2nd pixel in x and y.
STRIDE = 2


def fail(msg):
    sys.exit(f"forest_vs_sklearn.py: {msg}")


def run(cmd, what, log=None):
    """Runs a command from the repository root; returns (stdout, stderr, wall seconds). On failure it
    stops with the command and the tail of its output."""
    print(f"$ {shlex.join(cmd)}", flush=True)
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    except FileNotFoundError:
        fail(f"{what}: {cmd[0]} not found")
    wall = time.perf_counter() - t0
    if log:
        with open(log, "w") as f:
            f.write(f"$ {shlex.join(cmd)}\n--- stdout\n{p.stdout}\n--- stderr\n{p.stderr}\n--- exit {p.returncode}, {wall:.1f} s\n")
    if p.returncode != 0:
        tail = "\n".join((p.stdout + p.stderr).replace("\r", "\n").strip().splitlines()[-20:])
        fail(f"{what} failed (exit {p.returncode}): {shlex.join(cmd)}\n{tail}")
    return p.stdout, p.stderr, wall


# ---------------------------------------------------------------------------------------------------
# The armpose binary and the datasets


def ensure_binary(args):
    """The armpose binary, built with cargo when missing or stale (cargo decides; a no-op when fresh)."""
    # Recorded relative to the repository when it lies inside it, so a result names no machine path.
    shown = os.path.relpath(args.armpose, ROOT) if os.path.abspath(args.armpose).startswith(ROOT + os.sep) else args.armpose
    info = {"path": shown, "cargo_build_s": None}
    if args.no_build:
        if not os.path.exists(args.armpose):
            fail(f"{args.armpose} does not exist and --no-build was given")
        return info
    if shutil.which("cargo") is None:
        if not os.path.exists(args.armpose):
            fail(f"{args.armpose} does not exist and cargo is not on PATH to build it")
        print("warning: cargo not found; using the existing binary, which may be stale", file=sys.stderr)
        return info
    if os.path.abspath(args.armpose) != os.path.abspath(DEFAULT_BIN):
        return info  # a binary named by the user: not ours to build
    _, _, wall = run(["cargo", "build", "--release", "-p", "armpose"], "building armpose")
    info["cargo_build_s"] = round(wall, 2)
    return info


def snapshot_binary(args, info):
    """Copies the binary into the work dir and points args.armpose at the copy, so that every step
    runs the same build even if target/ is rebuilt meanwhile; records its time stamp and digest."""
    snap = os.path.join(args.work, "armpose")
    shutil.copy2(args.armpose, snap)
    with open(snap, "rb") as f:
        info["sha256"] = hashlib.sha256(f.read()).hexdigest()
    info["built"] = time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(os.path.getmtime(args.armpose)))
    info["snapshot"] = snap
    args.armpose = snap


def read_records(d):
    """The frame records of a dataset directory (frames.jsonl, one JSON object a line)."""
    with open(os.path.join(d, "frames.jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]


def dataset_complete(d, frames, seed, fps):
    """True when `d` holds a finished dataset of `frames` frames made with this seed and frame rate."""
    try:
        with open(os.path.join(d, "manifest.json")) as f:
            m = json.load(f)
        records = read_records(d)
    except (OSError, ValueError):
        return False
    if m.get("frame_count") != frames or m.get("seed") != seed or m.get("frame_rate_hz") != fps or len(records) != frames:
        return False
    return all(os.path.exists(os.path.join(d, r[k])) for r in records for k in ("depth", "labels"))


def make_dataset(args, d, frames, seed, fps=1):
    """Renders (or with --reuse keeps) a dataset; returns what was done."""
    if args.reuse and dataset_complete(d, frames, seed, fps):
        print(f"reusing {d} ({frames} frames, seed {seed})")
        return {"dir": d, "frames": frames, "seed": seed, "fps": fps, "reused": True, "synth_wall_s": None}
    cmd = [args.armpose, "synth", "--frames", str(frames), "--fps", str(fps), "--seed", str(seed), "--out", d, "--overwrite"]
    _, _, wall = run(cmd, "synth", log=d.rstrip("/") + ".synth.log")
    if not dataset_complete(d, frames, seed, fps):
        fail(f"`{shlex.join(cmd)}` exited 0 but {d} is not a complete dataset of {frames} frames (seed {seed}, fps {fps})")
    return {"dir": d, "frames": frames, "seed": seed, "fps": fps, "reused": False, "synth_wall_s": round(wall, 2)}


class Dataset:
    """Reads a dataset's depth (uint16 mm) and label (uint8) images with Pillow, frame by frame."""

    def __init__(self, d):
        self.dir = d
        with open(os.path.join(d, "manifest.json")) as f:
            self.manifest = json.load(f)
        self.width = self.manifest["camera"]["width"]
        self.height = self.manifest["camera"]["height"]
        self.label_names = self.manifest["label_names"]
        self.records = read_records(d)

    def _read(self, i, key, dtype):
        path = os.path.join(self.dir, self.records[i][key])
        with Image.open(path) as im:
            a = np.asarray(im)
        if a.shape != (self.height, self.width):
            fail(f"{path}: {a.shape} pixels, the manifest says {self.height} x {self.width}")
        return a.astype(dtype, copy=False)  # 16-bit PNGs open as I;16 (uint16) or, in old Pillows, I (int32)

    def depth(self, i):
        return self._read(i, "depth", np.uint16)

    def labels(self, i):
        return self._read(i, "labels", np.uint8)


def class_of_label(labels):
    """Dataset label values to classes: part k (label 3 + k) is class k + 1, anything else background."""
    labels = labels.astype(np.int64)
    return np.where(labels >= LABEL_FIRST_PART, labels - (LABEL_FIRST_PART - 1), BACKGROUND)


# ---------------------------------------------------------------------------------------------------
# Our features in numpy


def draw_probes(n, window, seed):
    """`n` probe pairs of our kind: du, dv uniform in [-window, window]^2 pixels, and in half the
    features (a fair coin each, as in our trainer) dv = (0, 0). Arrays of (dx, dy), shape (n, 2)."""
    rng = np.random.default_rng(seed)
    du = rng.integers(-window, window + 1, size=(n, 2))
    dv = rng.integers(-window, window + 1, size=(n, 2))
    dv[rng.random(n) < 0.5] = 0
    return du, dv


class Features:
    """phi(I, x) = I(x + du) - I(x + dv) for a fixed pool of probes, read from a depth image padded by
    `window` pixels of d_max, with invalid (0) and farther-than-d_max pixels replaced by d_max: the
    same values our DepthView::read gives. Gathers from the flattened padded image."""

    def __init__(self, du, dv, window, width, height):
        self.pad = window
        self.row = width + 2 * window
        self.shape = (height, width)
        self.off_u = (du[:, 1] * self.row + du[:, 0]).astype(np.int64)
        self.off_v = (dv[:, 1] * self.row + dv[:, 0]).astype(np.int64)

    def padded(self, depth):
        d = np.where((depth == 0) | (depth > D_MAX), D_MAX, depth).astype(np.int16)  # |phi| <= d_max fits int16
        return np.pad(d, self.pad, mode="constant", constant_values=D_MAX).ravel()

    def compute(self, flat, xs, ys, out):
        """Writes the features of pixels (xs, ys) into `out` (len(xs) x probes)."""
        base = ((ys + self.pad) * self.row + (xs + self.pad)).astype(np.int64)[:, None]
        out[...] = flat[base + self.off_u] - flat[base + self.off_v]


# ---------------------------------------------------------------------------------------------------
# Scores, with the definitions of armpose-metrics (parts.rs, confusion.rs)


def part_scores(conf, names):
    """Per class: precision TP/(TP+FP) (None if never predicted), recall TP/(TP+FN) and F1 2TP/(2TP+FP+FN)
    (None without support), support."""
    scores = []
    for c, name in enumerate(names):
        tp = int(conf[c, c])
        support = int(conf[c, :].sum())
        predicted = int(conf[:, c].sum())
        fp, fn = predicted - tp, support - tp
        scores.append({
            "name": name,
            "precision": tp / predicted if predicted else None,
            "recall": tp / support if support else None,
            "f1": 2 * tp / (2 * tp + fp + fn) if support else None,
            "support": support,
        })
    return scores


def mean_f1(scores):
    """Mean F1 over the foreground parts (all classes but background) whose F1 is defined."""
    f1s = [s["f1"] for i, s in enumerate(scores) if i != BACKGROUND and s["f1"] is not None]
    return sum(f1s) / len(f1s) if f1s else None


# ---------------------------------------------------------------------------------------------------
# The two forests


TRAIN_LINE = re.compile(r"trained (\d+) trees \((\d+) nodes, (\d+) leaves, depth up to (\d+)[^)]*\) in ([\d.]+) s \(\+([\d.]+) s reading\)")
READ_LINE = re.compile(r"(\d+) images \((\d+) skipped\), (\d+) sampled pixels, (\d+) classes")


def train_ours(args, train_dir, forest, samples):
    """`armpose train` with --export-samples; its printed times, tree sizes and wall-clock time."""
    cmd = [args.armpose, "train", "--overwrite", "--data", train_dir, "--out", forest, "--export-samples", samples,
           "--window", str(args.window), "--seed", "1",
           # Every tree sees every image, as each of scikit-learn's trees draws its bootstrap from
           # all the pixels (ours defaults to an overlapping half of the images per tree).
           "--image-fraction", "1.0"] + shlex.split(args.train_args)
    out, err, wall = run(cmd, "armpose train", log=os.path.join(args.work, "train.log"))
    m, r = TRAIN_LINE.search(out), READ_LINE.search(err)
    if not m or not r:
        fail(f"could not parse the output of `{shlex.join(cmd)}` (expected 'trained N trees (... ) in X s (+Y s reading)'"
             f" on stdout and 'N images (M skipped), ...' on stderr):\nstdout: {out.strip()}\nstderr: {err.strip()[-2000:]}")
    images, skipped, n_samples, n_classes = (int(v) for v in r.groups())
    if skipped:
        # The CSV's image column counts readable frames only: with skipped frames it is not the frame index.
        fail(f"`armpose train` skipped {skipped} frames of {train_dir}; the exported image indices would not be frame indices:\n{err.strip()[-2000:]}")
    return {
        "command": shlex.join(cmd), "wall_s": round(wall, 2), "train_s": float(m.group(5)), "reading_s": float(m.group(6)),
        "trees": int(m.group(1)), "nodes": int(m.group(2)), "leaves": int(m.group(3)), "max_depth": int(m.group(4)),
        "images": images, "samples": n_samples, "classes": n_classes, "stdout": out.strip(),
    }


def load_samples(path):
    """The exported samples: an int array of rows (image, x, y, class), sorted by image."""
    with open(path) as f:
        header = f.readline().strip()
    if header != "image,x,y,class":
        fail(f"{path}: header {header!r}, expected 'image,x,y,class'")
    s = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.int64, ndmin=2)
    return s[np.argsort(s[:, 0], kind="stable")]


def training_features(ds, samples, feats, n_probes):
    """The feature matrix of the samples (float32, Fortran order so that each feature's column is
    contiguous for the tree builder), the classes, and the reading / feature times. Also checks every
    sample against the dataset: valid depth, and the class its label gives."""
    n = len(samples)
    X = np.empty((n, n_probes), dtype=np.float32, order="F")
    y = samples[:, 3].astype(np.int64)
    images = np.unique(samples[:, 0])
    if images.min() < 0 or images.max() >= len(ds.records):
        fail(f"exported samples name images {images.min()}..{images.max()}, the dataset has {len(ds.records)} frames")
    starts = np.searchsorted(samples[:, 0], images, side="left")
    ends = np.searchsorted(samples[:, 0], images, side="right")
    read_s = feat_s = 0.0
    for img, s, e in zip(images, starts, ends):
        t0 = time.perf_counter()
        depth, labels = ds.depth(int(img)), ds.labels(int(img))
        xs, ys = samples[s:e, 1], samples[s:e, 2]
        bad = (depth[ys, xs] == 0) | (class_of_label(labels[ys, xs]) != y[s:e])
        if bad.any():
            k = s + int(np.argmax(bad))
            fail(f"exported sample {tuple(samples[k])} disagrees with frame {img} of {ds.dir}: depth {depth[samples[k, 2], samples[k, 1]]},"
                 f" label {labels[samples[k, 2], samples[k, 1]]} ({bad.sum()} such samples in this frame)")
        t1 = time.perf_counter()
        feats.compute(feats.padded(depth), xs, ys, X[s:e])
        t2 = time.perf_counter()
        read_s += t1 - t0
        feat_s += t2 - t1
    return X, y, read_s, feat_s, len(images)


def evaluate_sklearn(clf, ds, frames, feats, n_probes, chunk, n_classes):
    """Classifies the stride-2 grid pixels with valid depth of the first `frames` frames, in chunks of
    at most `chunk` pixels; returns the confusion matrix (rows truth, columns predicted) and times."""
    conf = np.zeros((n_classes, n_classes), dtype=np.int64)
    read_s = feat_s = pred_s = 0.0
    buf = np.empty((chunk, n_probes), dtype=np.float32)  # C order: predict walks each sample's row
    for i in range(frames):
        t0 = time.perf_counter()
        depth, labels = ds.depth(i), ds.labels(i)
        gy, gx = np.nonzero(depth[::STRIDE, ::STRIDE] != 0)
        ys, xs = gy * STRIDE, gx * STRIDE
        truth = class_of_label(labels[ys, xs])
        t1 = time.perf_counter()
        read_s += t1 - t0
        flat = feats.padded(depth)
        for s in range(0, len(xs), chunk):
            e = min(s + chunk, len(xs))
            t1 = time.perf_counter()
            feats.compute(flat, xs[s:e], ys[s:e], buf[: e - s])
            t2 = time.perf_counter()
            pred = clf.predict(buf[: e - s])
            t3 = time.perf_counter()
            feat_s += t2 - t1
            pred_s += t3 - t2
            conf += np.bincount(truth[s:e] * n_classes + pred.astype(np.int64), minlength=n_classes * n_classes).reshape(n_classes, n_classes)
    return conf, read_s, feat_s, pred_s


# ---------------------------------------------------------------------------------------------------


def fmt(v, spec=".3f"):
    return "n/a" if v is None else format(v, spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="/tmp/armpose-sklearn", help="work directory for datasets, forest, samples [%(default)s]")
    ap.add_argument("--reuse", action="store_true", help="keep complete datasets already in --work instead of rendering them again")
    ap.add_argument("--train-frames", type=int, default=300, help="training frames [%(default)s]")
    ap.add_argument("--train-seed", type=int, default=11, help="training dataset seed [%(default)s]")
    ap.add_argument("--test-frames", type=int, default=20, help="test frames, all evaluated [%(default)s]")
    ap.add_argument("--test-seed", type=int, default=99, help="test dataset seed [%(default)s]")
    ap.add_argument("--window", type=int, default=60, help="largest probe offset, pixels, for both forests [%(default)s]")
    ap.add_argument("--probes", type=int, default=500, help="size of scikit-learn's fixed feature pool [%(default)s]")
    ap.add_argument("--probe-seed", type=int, default=0, help="numpy seed of the feature pool [%(default)s]")
    ap.add_argument("--chunk", type=int, default=50_000, help="test pixels per scikit-learn feature/predict chunk [%(default)s]")
    ap.add_argument("--train-args", default="", help="extra options for `armpose train`, e.g. \"--max-depth 30\" [none]")
    ap.add_argument("--armpose", default=DEFAULT_BIN, help="the armpose binary [%(default)s]")
    ap.add_argument("--no-build", action="store_true", help="do not run `cargo build --release -p armpose` first")
    ap.add_argument("--out", default=DEFAULT_OUT, help="results JSON [%(default)s]")
    args = ap.parse_args()
    if MISSING:
        fail(f"needs numpy, pillow and scikit-learn, and {MISSING} is missing: pip install numpy pillow scikit-learn")
    if args.probes < SKLEARN_PARAMS["max_features"]:
        fail(f"--probes {args.probes} is below max_features={SKLEARN_PARAMS['max_features']}")
    args.work = os.path.abspath(args.work)
    args.armpose = os.path.abspath(args.armpose)
    os.makedirs(args.work, exist_ok=True)
    load_start = os.getloadavg()

    # 1. The binary and the datasets.
    binary = ensure_binary(args)
    snapshot_binary(args, binary)
    train_dir, test_dir = os.path.join(args.work, "train"), os.path.join(args.work, "test")
    datasets = {"train": make_dataset(args, train_dir, args.train_frames, args.train_seed),
                "test": make_dataset(args, test_dir, args.test_frames, args.test_seed)}

    # 2. Ours: train, exporting the sampled pixels.
    forest, samples_csv = os.path.join(args.work, "ours.forest"), os.path.join(args.work, "samples.csv")
    ours = train_ours(args, train_dir, forest, samples_csv)
    print(ours["stdout"])

    # 3. scikit-learn on the same pixels.
    train_ds, test_ds = Dataset(train_dir), Dataset(test_dir)
    names = ["background"] + train_ds.label_names
    if test_ds.label_names != train_ds.label_names:
        fail("the training and test datasets have different part tables")
    du, dv = draw_probes(args.probes, args.window, args.probe_seed)
    feats = Features(du, dv, args.window, train_ds.width, train_ds.height)
    samples = load_samples(samples_csv)
    if len(samples) != ours["samples"]:
        fail(f"{samples_csv} has {len(samples)} samples, `armpose train` reported {ours['samples']}")
    print(f"scikit-learn: features of {len(samples)} samples x {args.probes} probes ...", flush=True)
    X, y, sk_read_s, sk_feat_s, n_images = training_features(train_ds, samples, feats, args.probes)
    print(f"  {sk_feat_s:.1f} s (+{sk_read_s:.1f} s reading); fitting {SKLEARN_PARAMS} ...", flush=True)
    clf = RandomForestClassifier(**SKLEARN_PARAMS)
    t0 = time.perf_counter()
    clf.fit(X, y)
    sk_fit_s = time.perf_counter() - t0
    del X
    sk_trees = [{"nodes": int(e.tree_.node_count), "leaves": int(e.get_n_leaves()), "depth": int(e.get_depth())} for e in clf.estimators_]
    print(f"  fitted in {sk_fit_s:.1f} s", flush=True)

    # 4. Both on the same test pixels.
    eval_dir = os.path.join(args.work, "eval-ours")
    # The forests are compared as classifiers: ours without the clean-up by connected pieces that
    # `armpose eval` applies by default (reported beside, as what our inference gives).
    eval_cmd = [args.armpose, "eval", "--overwrite", "--data", test_dir, "--forest", forest, "--out", eval_dir, "--stride", str(STRIDE), "--frames", str(args.test_frames),
                "--no-cleanup"]
    eval_out, _, eval_wall = run(eval_cmd, "armpose eval", log=os.path.join(args.work, "eval.log"))
    print(eval_out.strip())
    with open(os.path.join(eval_dir, "report.json")) as f:
        report = json.load(f)
    sides_dir = os.path.join(args.work, "eval-ours-sides")
    sides_cmd = [sides_dir if a == eval_dir else a for a in eval_cmd if a != "--no-cleanup"]
    run(sides_cmd, "armpose eval (clean-up)", log=os.path.join(args.work, "eval-sides.log"))
    with open(os.path.join(sides_dir, "report.json")) as f:
        ours_sides_f1 = json.load(f)["mean_f1"]
    if report.get("frames") != args.test_frames or report.get("skipped_frames") or report.get("stride") != STRIDE:
        fail(f"`armpose eval` scored {report.get('frames')} frames (skipped {report.get('skipped_frames')}) at stride {report.get('stride')},"
             f" expected {args.test_frames} frames at stride {STRIDE}")
    if [p["name"] for p in report["parts"]] != names:
        fail(f"`armpose eval` classes {[p['name'] for p in report['parts']]} differ from background + the manifest's label_names {names}")
    print(f"scikit-learn: classifying the test pixels of {args.test_frames} frames ...", flush=True)
    conf, te_read_s, te_feat_s, te_pred_s = evaluate_sklearn(clf, test_ds, args.test_frames, feats, args.probes, args.chunk, len(names))
    sk_scores = part_scores(conf, names)
    sk_mean, ours_mean = mean_f1(sk_scores), report["mean_f1"]
    # Same pixels? The per-class support (true class counts) must agree exactly.
    same_pixels = [p["support"] for p in report["parts"]] == [s["support"] for s in sk_scores]
    if not same_pixels:
        print("WARNING: the two evaluations scored different pixels (per-class support differs):", file=sys.stderr)
        for p, s in zip(report["parts"], sk_scores):
            print(f"  {p['name']}: ours {p['support']}, scikit-learn {s['support']}", file=sys.stderr)

    # 5. The table and the JSON.
    fit_feat = sk_fit_s + sk_feat_s
    ratios = {"sklearn_fit_over_ours": sk_fit_s / ours["train_s"] if ours["train_s"] else None,
              "sklearn_fit_plus_features_over_ours": fit_feat / ours["train_s"] if ours["train_s"] else None}
    w = max(len(n) for n in names) + 2
    print()
    print(f"{'part':{w}s} {'ours F1':>9s} {'sklearn F1':>11s} {'support':>9s}")
    for p, s in zip(report["parts"], sk_scores):
        print(f"{p['name']:{w}s} {fmt(p['f1']):>9s} {fmt(s['f1']):>11s} {s['support']:9d}")
    print(f"{'mean F1 (parts)':{w}s} {fmt(ours_mean):>9s} {fmt(sk_mean):>11s}")
    diff = ours_mean - sk_mean if ours_mean is not None and sk_mean is not None else None
    print(f"mean F1 difference, ours - scikit-learn: {fmt(diff, '+.3f')}")
    print(f"ours with the clean-up by connected pieces (armpose eval's default): mean F1 {fmt(ours_sides_f1)}")
    print()
    print(f"training ({len(samples)} samples of {n_images} images, {os.cpu_count()} CPUs)")
    print(f"  {'ours (train time printed)':38s} {ours['train_s']:8.1f} s   (wall clock {ours['wall_s']:.1f} s incl. reading + export)")
    print(f"  {'scikit-learn fit':38s} {sk_fit_s:8.1f} s")
    print(f"  {'scikit-learn features':38s} {sk_feat_s:8.1f} s   (+{sk_read_s:.1f} s reading PNGs)")
    print(f"  {'scikit-learn fit + features':38s} {fit_feat:8.1f} s")
    print(f"  {'ratio sklearn fit / ours':38s} {fmt(ratios['sklearn_fit_over_ours'], '8.2f')} x")
    print(f"  {'ratio (sklearn fit + features) / ours':38s} {fmt(ratios['sklearn_fit_plus_features_over_ours'], '8.2f')} x")

    result = {
        "what": "armpose forest vs scikit-learn RandomForestClassifier: same training pixels, same test pixels",
        "command": shlex.join([sys.executable] + sys.argv),
        "cpus": os.cpu_count(),
        "machine": platform.node(),
        "load_average_1_5_15": {"start": [round(v, 2) for v in load_start], "end": [round(v, 2) for v in os.getloadavg()]},
        "versions": {"python": platform.python_version(), "numpy": np.__version__, "scikit_learn": sklearn.__version__},
        "binary": binary,
        "datasets": datasets,
        "samples": {"csv": samples_csv, "count": len(samples), "images": n_images,
                    "per_class": np.bincount(y, minlength=len(names)).tolist()},
        "test_pixels": {"frames": args.test_frames, "stride": STRIDE, "count": int(conf.sum()), "same_pixels_both": same_pixels},
        "ours": {
            "train_s": ours["train_s"], "reading_s": ours["reading_s"], "train_wall_s": ours["wall_s"],
            "train_command": ours["command"], "eval_command": shlex.join(eval_cmd), "eval_wall_s": round(eval_wall, 2),
            "trees": ours["trees"], "nodes": ours["nodes"], "leaves": ours["leaves"], "max_depth": ours["max_depth"],
            "classify_median_ms_per_frame": report.get("timings_ms", {}).get("classify_median"),
            "mean_f1": ours_mean, "parts": report["parts"],
            "mean_f1_with_cleanup": ours_sides_f1,
        },
        "sklearn": {
            "params": SKLEARN_PARAMS,
            "probes": {"count": args.probes, "window": args.window, "seed": args.probe_seed, "d_max_mm": D_MAX,
                       "self_referenced": int((dv == 0).all(axis=1).sum())},
            "fit_s": round(sk_fit_s, 3), "features_s": round(sk_feat_s, 3), "fit_plus_features_s": round(fit_feat, 3),
            "reading_s": round(sk_read_s, 3),
            "trees": sk_trees,
            "test": {"reading_s": round(te_read_s, 3), "features_s": round(te_feat_s, 3), "predict_s": round(te_pred_s, 3)},
            "mean_f1": sk_mean, "parts": sk_scores,
            "confusion_rows_truth_cols_predicted": conf.tolist(),
        },
        "mean_f1_difference_ours_minus_sklearn": diff,
        "ratios": ratios,
        "notes": [
            "Both forests see the same sampled pixels (armpose train --export-samples), but not the same way:"
            " ours gives each tree a random half of the images, draws 100 fresh probes and 10 random thresholds per node,"
            " scores splits on at most 20,000 samples and stops at depth 20; scikit-learn bootstraps the samples,"
            " picks 100 of a fixed pool of 500 precomputed probes per node, tries every threshold and has no depth limit.",
            "ours train_s is the 'in X s' time armpose train prints (training only, 0.1 s resolution);"
            " scikit-learn features_s is the numpy feature precomputation for the training samples, reading the PNGs excluded.",
            "Both train with 2 threads (rayon on all cores; n_jobs=2). The machine may be shared: see load_average_1_5_15.",
        ],
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
