"""Every spec of sample_data/specs/ through Debian's Blender 4.3.2: `blender -b --command voxel_optics render SPEC`.

Quick looks (128² px, 4 samples, the first 2 frames, into out/binary/specs/<spec>/, the spec's file names kept),
so that all six take a few minutes on 2 cores; one spec (the generated head phantom) also renders exactly as
written, to the spec's own output path. Each run must exit 0, write the images and `.report.json` files the spec
names, and the images must show the volume (the middle of the image varies and differs from the background).
"""

import json
import os
import re
import shutil

import pytest

from binary_env import OUT, ROOT, image_stats, run_in_root, spec_files

RESOLUTION = (128, 128)
SAMPLES = 4
FRAMES = 2
SPECS = spec_files()


def expected_images(spec, folder, frames=None):
    """The image files a spec writes (core.spec.RenderSpec.output_path): a run of '#' becomes the zero-padded frame
    number; an animation without one gets _0001 before the extension; a still without one keeps its name."""
    name = os.path.basename(spec["output"]["path"])
    animation = spec.get("animation", {"kind": "STILL"})
    kind = animation.get("kind", "STILL")
    if kind == "STILL":
        numbers = [animation.get("frame", 1)]
    elif kind == "FRAMES":
        numbers = list(range(animation["first"], animation["last"] + 1))
    else:
        numbers = list(range(1, animation["frames"] + 1))
    if frames is not None:
        numbers = numbers[:frames]
    stem, ext = os.path.splitext(name)
    paths = []
    for number in numbers:
        run = re.search(r"#+(?!.*#)", stem)
        if run:
            text = stem[: run.start()] + str(number).zfill(len(run.group())) + stem[run.end() :]
        elif kind == "STILL":
            text = stem
        else:
            text = f"{stem}_{number:04d}"
        paths.append(os.path.join(folder, text + ext))
    return paths


def check_written(spec_path, images, resolution):
    """Each image exists with its report beside it; the reports name the spec and the size; the images show a volume."""
    for image in images:
        assert os.path.isfile(image), f"{image} was not written; the folder has {os.listdir(os.path.dirname(image))}"
        report_path = os.path.splitext(image)[0] + ".report.json"
        assert os.path.isfile(report_path), f"no report {report_path}"
        report = json.load(open(report_path))
        assert os.path.basename(report["image"]) == os.path.basename(image), report["image"]
        assert os.path.basename(report["spec_file"]) == os.path.basename(spec_path), report["spec_file"]
        assert list(report["settings"]["resolution"]) == list(resolution), report["settings"]
        assert report["volume"]["voxel_count"] > 0, report["volume"]
        assert report["render_seconds"] >= 0
    stats = image_stats(images)
    for image in images:
        s = stats[image]
        assert "error" not in s, s
        assert (s["width"], s["height"]) == tuple(resolution), s
        middle = s["middle"]
        assert middle["std"] > 0.005, f"{image}: the middle of the image is flat ({middle})"
        assert middle["coverage"] > 0.02, f"{image}: the volume covers {middle['coverage']:.1%} of the middle ({s})"
    return stats


@pytest.mark.parametrize("spec_path", SPECS, ids=[os.path.basename(p)[:-5] for p in SPECS])
def test_render_spec(spec_path, blender_env):
    name = os.path.basename(spec_path)[:-5]
    spec = json.load(open(spec_path))
    folder = os.path.join(OUT, "specs", name)
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    command = ["blender", "-b", "--command", "voxel_optics", "render", os.path.relpath(spec_path, ROOT)]
    command += ["--output-dir", folder, "--resolution", *map(str, RESOLUTION)]
    command += ["--samples", str(SAMPLES), "--frames", str(FRAMES)]
    result = run_in_root(f"spec_{name}", command, env=blender_env, timeout=900)
    assert result.returncode == 0, result.describe()
    assert "Voxel Optics: error" not in result.output, result.describe()
    images = expected_images(spec, folder, FRAMES)
    assert f"{len(images)} frame(s) written" in result.stdout, result.describe()
    stats = check_written(spec_path, images, RESOLUTION)
    with open(os.path.join(folder, "stats.json"), "w") as f:
        json.dump({"seconds": round(result.seconds, 2), "images": stats}, f, indent=1)


def test_render_spec_as_written(blender_env):
    """The generated head phantom, no overrides: its own size, samples and output path (out/specs/…)."""
    spec_path = os.path.join(ROOT, "sample_data", "specs", "head_phantom_emission_absorption.json")
    spec = json.load(open(spec_path))
    folder = os.path.normpath(os.path.join(os.path.dirname(spec_path), os.path.dirname(spec["output"]["path"])))
    images = expected_images(spec, folder)
    for image in images:
        if os.path.exists(image):
            os.remove(image)
    result = run_in_root(
        "spec_as_written_head_phantom",
        ["blender", "-b", "--command", "voxel_optics", "render", os.path.relpath(spec_path, ROOT)],
        env=blender_env,
        timeout=600,
    )
    assert result.returncode == 0, result.describe()
    check_written(spec_path, images, spec["resolution"])


def test_validate_every_spec(blender_env):
    result = run_in_root(
        "validate_all",
        ["blender", "-b", "--command", "voxel_optics", "validate", *[os.path.relpath(p, ROOT) for p in SPECS]],
        env=blender_env,
        timeout=300,
    )
    assert result.returncode == 0, result.describe()
    for path in SPECS:
        assert f"{os.path.relpath(path, ROOT)}: valid" in result.stdout, result.describe()
