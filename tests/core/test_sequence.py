"""core.sequence: the frame of a time series a scene frame shows, as Blender's volume_sequence_frame."""

import pytest

from voxel_optics.core.sequence import sequence_frame


def test_each_mode_maps_scene_frames_as_blender_does():
    frames = range(-1, 10)
    shown = {mode: [sequence_frame(f, 1, 4, 0, mode) for f in frames] for mode in ("CLIP", "EXTEND", "REPEAT")}
    assert shown["CLIP"] == [None, None, 1, 2, 3, 4, None, None, None, None, None]
    assert shown["EXTEND"] == [1, 1, 1, 2, 3, 4, 4, 4, 4, 4, 4]
    assert shown["REPEAT"] == [3, 4, 1, 2, 3, 4, 1, 2, 3, 4, 1]
    assert [sequence_frame(f, 1, 4, 0, "PING_PONG") for f in range(1, 11)] == [1, 2, 3, 4, 3, 2, 1, 2, 3, 4]


def test_start_and_offset_shift_the_sequence():
    assert sequence_frame(10, frame_start=10, frame_duration=3) == 1
    assert sequence_frame(12, frame_start=10, frame_duration=3, frame_offset=5) == 8  # the offset comes last
    assert sequence_frame(5, 1, 1, 0, "PING_PONG") == 1  # one frame: no division by zero
    assert sequence_frame(1, 1, 0) is None
    with pytest.raises(ValueError, match="sequence mode"):
        sequence_frame(1, mode="BOUNCE")
