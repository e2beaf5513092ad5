"""Pixel statistics of image files, as JSON on stdout: run INSIDE the Debian root by its python3 (Debian's
OpenImageIO and numpy), so the host needs neither. tests/binary/conftest.py's image_stats() calls it.

    python3 tests/binary/image_stats.py IMAGE [IMAGE …] [--crop X Y W H]   (crop: pixels, from the top left)

Per image: width, height, channels, min/max/mean/std of the colour, of the middle half (where the orbit camera puts
the volume, away from legends and scale bars) and of the crop if given, the share of those pixels that differ
from the image's corner colour (the background) by more than 2 %, the share of those whose red or blue exceeds their
green (``not_green``: colours other than a green colour map's), and the alpha's mean where there is one.
"""

import json
import sys

import numpy as np
import OpenImageIO as oiio


def region_stats(rgb, background, alpha=None):
    differs = np.abs(rgb - background).max(axis=-1) > 0.02
    if alpha is not None:
        differs |= alpha > 0.02
    seen = rgb[differs]
    return {
        "mean": float(rgb.mean()),
        "std": float(rgb.std()),
        "min": float(rgb.min()),
        "max": float(rgb.max()),
        "coverage": float(differs.mean()),
        "not_green": float((seen[:, [0, 2]].max(axis=-1) > seen[:, 1] + 0.02).mean()) if len(seen) else 0.0,
    }


def stats(path, crop=None):
    buf = oiio.ImageBuf(path)
    pixels = buf.get_pixels(oiio.FLOAT)
    if pixels is None:
        return {"error": buf.geterror() or "unreadable"}
    pixels = np.asarray(pixels, dtype=np.float64)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    height, width, channels = pixels.shape
    rgb = pixels[..., :3] if channels >= 3 else np.repeat(pixels[..., :1], 3, axis=-1)
    alpha = pixels[..., 3] if channels == 4 else None
    background = rgb[0, 0]
    out = {
        "width": width,
        "height": height,
        "channels": channels,
        "background": background.tolist(),
        "all": region_stats(rgb, background, alpha),
    }
    h0, h1, w0, w1 = height // 4, height - height // 4, width // 4, width - width // 4
    out["middle"] = region_stats(rgb[h0:h1, w0:w1], background, None if alpha is None else alpha[h0:h1, w0:w1])
    if alpha is not None:
        out["alpha_mean"] = float(alpha.mean())
        out["alpha_max"] = float(alpha.max())
    if crop:
        x, y, w, h = crop
        part = rgb[y : y + h, x : x + w]
        out["crop"] = region_stats(part, part[0, 0])
        out["crop"]["box"] = [x, y, w, h]
    return out


def main(argv):
    crop = None
    if "--crop" in argv:
        at = argv.index("--crop")
        crop = [int(v) for v in argv[at + 1 : at + 5]]
        argv = argv[:at] + argv[at + 5 :]
    json.dump({path: stats(path, crop) for path in argv}, sys.stdout, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
