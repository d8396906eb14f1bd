#!/usr/bin/env python3
"""The interior montage of the README ("Clean at low sample counts"): one crop of a frame,
denoised without and with its render passes, as two rows of five columns: the noisy
frame, an earlier awam, this awam, Intel OIDN (given the same passes as awam in that row)
and the reference. It also writes each full denoised frame as EXR, so that `awam eval`
can score them beside awam's own.

Needs numpy, opencv-python-headless, OpenEXR and pyoidn (pip install numpy
opencv-python-headless OpenEXR pyoidn) and two awam binaries: this one and an earlier
build (for the README's figure, commit fffcce9, the default as it was before the work on
low sample counts began):

    git worktree add /tmp/awam-before fffcce9
    cargo build --release --manifest-path /tmp/awam-before/Cargo.toml
    python3 docs/interior_montage.py --before /tmp/awam-before/target/release/awam \\
        --awam target/release/awam --out docs/interior_montage.png --frames /tmp/interior
"""

import argparse
import os
import subprocess

try:
    import cv2
    import numpy as np
    import OpenEXR
except ImportError as e:
    raise SystemExit(f"{e}: pip install numpy opencv-python-headless OpenEXR pyoidn")

ALBEDO = "ViewLayer.Denoising Albedo"
NORMAL = "ViewLayer.Denoising Normal"


def groups(path):
    """Every channel group of an EXR as a float32 H×W×C array, keyed by its name."""
    chans = {}
    with OpenEXR.File(path) as f:
        for part in f.parts:
            for name, c in part.channels.items():
                chans[name] = np.array(c.pixels, np.float32)
    out, order = {}, {c: i for i, c in enumerate("RGBAXYZ")}
    for name, a in chans.items():
        if a.ndim == 2 and "." in name:
            g, c = name.rsplit(".", 1)
            out.setdefault(g, []).append((c, a))
        else:
            out[name] = a
    for g, v in list(out.items()):
        if isinstance(v, list):
            v.sort(key=lambda t: order.get(t[0], 99))
            out[g] = np.stack([a for _, a in v], -1)
    return out


def beauty(path):
    """The Combined pass (or bare RGB) of an EXR, linear RGB."""
    g = groups(path)
    for name in ("RGB", "RGBA", "ViewLayer.Combined"):
        if name in g:
            return g[name][..., :3]
    raise SystemExit(f"{path}: no beauty among {sorted(g)}")


def srgb8(x):
    x = np.clip(np.nan_to_num(x, nan=0.0, posinf=1.0, neginf=0.0), 0, 1)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(s * 255).astype(np.uint8)


def write_exr(path, rgb):
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": np.ascontiguousarray(rgb, np.float32)}) as f:
        f.write(path)


def awam(binary, noisy, out, passes):
    cmd = [binary, "denoise", noisy, "-o", out, "-q"]
    if not passes:
        cmd += ["--aux", "none"]
    subprocess.run(cmd, check=True)
    return beauty(out)


def oidn(noisy, passes):
    import pyoidn

    g = groups(noisy)
    colour = np.ascontiguousarray(beauty(noisy))
    if not passes:
        return pyoidn.denoise(colour, hdr=True)
    albedo = np.ascontiguousarray(g[ALBEDO][..., :3])
    normal = np.ascontiguousarray(g[NORMAL][..., :3])
    return pyoidn.denoise(colour, albedo, normal, hdr=True)


def label(tile, text):
    strip = np.full((22, tile.shape[1], 3), 255, np.uint8)
    cv2.putText(strip, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([strip, tile])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--awam", required=True, help="this awam binary")
    ap.add_argument("--before", required=True, help="the earlier awam binary")
    ap.add_argument("--noisy", default="fixtures/room_hd/room_hd_0004spp.exr")
    ap.add_argument("--reference", default="fixtures/room_hd/room_hd_ref.exr")
    ap.add_argument("--crop", default="60,200,192,128", help="X,Y,W,H in pixels")
    ap.add_argument("--zoom", type=int, default=2)
    ap.add_argument("--frames", required=True, help="folder for the full denoised frames")
    ap.add_argument("--out", required=True, help="the montage (PNG)")
    a = ap.parse_args()
    x, y, w, h = (int(v) for v in a.crop.split(","))
    os.makedirs(a.frames, exist_ok=True)
    noisy, ref = beauty(a.noisy), beauty(a.reference)
    rows = []
    for passes in (False, True):
        tag = "passes" if passes else "no_passes"
        theirs = oidn(a.noisy, passes)
        write_exr(f"{a.frames}/oidn_{tag}.exr", theirs)
        frames = [
            ("noisy", noisy),
            ("awam before", awam(a.before, a.noisy, f"{a.frames}/before_{tag}.exr", passes)),
            ("awam", awam(a.awam, a.noisy, f"{a.frames}/awam_{tag}.exr", passes)),
            ("OIDN", theirs),
            ("reference", ref),
        ]
        tiles = []
        for name, img in frames:
            crop = srgb8(img[y : y + h, x : x + w])[..., ::-1]
            crop = cv2.resize(crop, (w * a.zoom, h * a.zoom), interpolation=cv2.INTER_NEAREST)
            title = f"{name}, {'with' if passes else 'no'} passes" if name.startswith(("awam", "OIDN")) else name
            tiles.append(label(crop, title))
        rows.append(np.hstack([np.pad(t, ((0, 4), (0, 4), (0, 0)), constant_values=255) for t in tiles]))
    cv2.imwrite(a.out, np.vstack(rows), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {a.out} and the frames in {a.frames}")


if __name__ == "__main__":
    main()
