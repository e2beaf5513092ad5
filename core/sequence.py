"""Which frame of a time series (a Volume datablock's VDB sequence) a scene frame shows: Blender's own rule.

Blender's volume_sequence_frame (source/blender/blenkernel/intern/volume.cc, the same in 4.2 – 5.3) maps the scene
frame onto the sequence by the datablock's Start, Frames, Offset and Mode: Clip (nothing outside the frames),
Extend (hold the first and last), Repeat, Ping-Pong; the offset is added last. The renderers that read the grid
files themselves (the Voxel Optics engine, OSL's atlases) follow it so that they show what Cycles and EEVEE show.
"""

MODES = ("CLIP", "EXTEND", "REPEAT", "PING_PONG")


def sequence_frame(scene_frame, frame_start=1, frame_duration=1, frame_offset=0, mode="CLIP"):
    """The file number (1-based, offset added) a scene frame shows, or None where Clip shows nothing."""
    if mode not in MODES:
        raise ValueError(f"sequence mode must be one of {', '.join(MODES)}, found {mode!r}")
    if frame_duration <= 0:
        return None
    frame = int(scene_frame) - int(frame_start) + 1
    if mode == "CLIP":
        if frame < 1 or frame > frame_duration:
            return None
    elif mode == "EXTEND":
        frame = min(max(frame, 1), frame_duration)
    elif mode == "REPEAT":
        frame %= frame_duration  # (Python's modulo is never negative)
        frame = frame or frame_duration
    else:  # PING_PONG: 1, 2, …, n, n − 1, …, 2, 1, 2, …
        period = 2 * frame_duration - 2
        if period <= 0:  # one frame (Blender would divide by zero): that frame
            frame = 1
        else:
            frame %= period
            frame = frame or period
            if frame > frame_duration:
                frame = 2 * frame_duration - frame
    return frame + int(frame_offset)
