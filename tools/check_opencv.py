#!/usr/bin/env python3
"""Checks awam's baselines against OpenCV on 8-bit PNG fixtures.

  python3 tools/check_opencv.py [--awam target/release/awam]
  python3 tools/check_opencv.py --write-vectors tests/opencv   # the vectors tests/opencv.rs uses

Needs numpy and opencv-python-headless (pip install numpy opencv-python-headless).
The median must equal cv2.medianBlur exactly away from the borders (awam replicates the
border like OpenCV, so it is compared everywhere too); Gaussian and bilateral are reported
as the largest and mean absolute difference (OpenCV uses fixed-point arithmetic for 8-bit
images, so a difference of 1 level is expected).
"""
import argparse, glob, os, subprocess, sys, tempfile
import numpy as np
import cv2


def run(awam, src, args):
    with tempfile.TemporaryDirectory() as td:
        out = os.path.join(td, "o.png")
        subprocess.run([awam, "denoise", src, "-o", out, "-q"] + args, check=True)
        return cv2.imread(out, cv2.IMREAD_UNCHANGED)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--awam", default="target/release/awam")
    ap.add_argument("--write-vectors", metavar="DIR", help="write OpenCV's outputs for tests/opencv.rs and stop")
    a = ap.parse_args()
    if a.write_vectors:
        src = cv2.imread("fixtures/checker/checker_0008spp.png", cv2.IMREAD_UNCHANGED)
        os.makedirs(a.write_vectors, exist_ok=True)
        for name, out in [("median3", cv2.medianBlur(src, 3)), ("median5", cv2.medianBlur(src, 5)),
                          ("gaussian1.3", cv2.GaussianBlur(src, (0, 0), 1.3)),
                          ("bilateral9-40-4", cv2.bilateralFilter(src, 9, 40, 4))]:
            cv2.imwrite(os.path.join(a.write_vectors, f"checker_0008spp_{name}.png"), out)
        return 0
    files = sorted(glob.glob("fixtures/*/*spp.png"))
    bad = 0
    for f in files:
        img = cv2.imread(f, cv2.IMREAD_UNCHANGED)
        for r in (1, 2):
            ours = run(a.awam, f, ["--method", "median", "--radius", str(r)])
            cv = cv2.medianBlur(img, 2 * r + 1)
            inner = (slice(r, -r), slice(r, -r))
            same_inner = np.array_equal(ours[inner], cv[inner])
            same_all = np.array_equal(ours, cv)
            bad += not same_inner
            print(f"{os.path.basename(f)} median k{2*r+1}: interior {'equal' if same_inner else 'DIFFERENT'}, whole image {'equal' if same_all else 'different'}")
        ours = run(a.awam, f, ["--method", "gaussian", "--sigma", "1.3"])
        d = np.abs(ours.astype(int) - cv2.GaussianBlur(img, (0, 0), 1.3).astype(int))
        print(f"{os.path.basename(f)} gaussian s1.3: max diff {d.max()}, mean {d.mean():.4f}")
        ours = run(a.awam, f, ["--method", "bilateral", "--diameter", "9", "--sigma-color", "40", "--sigma-space", "4"])
        d = np.abs(ours.astype(int) - cv2.bilateralFilter(img, 9, 40, 4).astype(int))
        print(f"{os.path.basename(f)} bilateral d9c40s4: max diff {d.max()}, mean {d.mean():.4f}")
    print("median: all equal to cv2.medianBlur" if bad == 0 else f"median: {bad} mismatches")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
