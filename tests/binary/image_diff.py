"""Two images compared, as JSON on stdout; the differences drawn into a third. Run INSIDE the Debian root by its
python3 (Debian's OpenImageIO and numpy), as tests/binary/image_stats.py is.

    python3 tests/binary/image_diff.py GOLDEN NEW DIFF.png

JSON: both sizes; ``changed``, the share of pixels whose colour differs by more than 0.1 in some channel (0…1
colours); ``mean_abs``, the mean absolute difference; ``box``, the bounding box (x, y, width, height, from the top
left) of the changed pixels. DIFF.png: the new image dimmed, its changed pixels red.
"""

import json
import sys

import numpy as np
import OpenImageIO as oiio

THRESHOLD = 0.1


def read_rgb(path):
    image = oiio.ImageBuf(path)
    pixels = image.get_pixels(oiio.FLOAT)
    if pixels is None or pixels.size == 0:
        raise SystemExit(f"cannot read {path}: {image.geterror()}")
    pixels = pixels.reshape(image.spec().height, image.spec().width, -1)
    return pixels[..., :3] if pixels.shape[2] >= 3 else np.repeat(pixels[..., :1], 3, axis=2)


def main(golden_path, new_path, diff_path):
    golden, new = read_rgb(golden_path), read_rgb(new_path)
    result = {"golden_size": list(golden.shape[1::-1]), "new_size": list(new.shape[1::-1])}
    if golden.shape != new.shape:
        result.update(changed=1.0, mean_abs=1.0, box=None)
        print(json.dumps(result))
        return
    difference = np.abs(golden - new)
    changed = difference.max(axis=2) > THRESHOLD
    rows, columns = np.nonzero(changed)
    box = None
    if rows.size:
        box = [
            int(columns.min()),
            int(rows.min()),
            int(columns.max() - columns.min() + 1),
            int(rows.max() - rows.min() + 1),
        ]
    picture = new * 0.35
    picture[changed] = (1.0, 0.0, 0.0)
    output = oiio.ImageBuf(oiio.ImageSpec(new.shape[1], new.shape[0], 3, oiio.UINT8))
    output.set_pixels(oiio.ROI(), np.ascontiguousarray(picture, dtype=np.float32))
    output.write(diff_path)
    result.update(changed=float(changed.mean()), mean_abs=float(difference.mean()), box=box)
    print(json.dumps(result))


if __name__ == "__main__":
    main(*sys.argv[1:4])
