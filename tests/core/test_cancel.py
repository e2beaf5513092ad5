"""core.cancel: long work stops at its next checkpoint once its token is cancelled, and leaves nothing behind."""

import os
import threading

import nibabel
import numpy as np
import pytest

from voxel_optics.core import cancel, io, vdb
from voxel_optics.core.io import _common, nifti
from voxel_optics.core.volume import Volume


def test_without_a_token_nothing_cancels_and_checkpoints_are_free():
    cancel.checkpoint(0.5, "anything")
    assert not cancel.cancelled()


def test_a_cancelled_token_stops_the_work_at_its_next_checkpoint():
    token = cancel.Token()
    reached = []
    with cancel.scope(token), pytest.raises(cancel.Cancelled, match="while second half"):
        with cancel.phase(0.5, 1.0, "second half"):
            cancel.checkpoint(0.5)
            assert token.fraction == pytest.approx(0.75) and token.what == "second half"
            token.cancel()
            reached.append("cancelled")
            cancel.checkpoint(0.6)
            reached.append("went on")
    assert reached == ["cancelled"]
    assert not cancel.cancelled()  # the scope ended


def test_phases_nest_and_a_cancel_reaches_through_them():
    token = cancel.Token()
    with cancel.scope(token), pytest.raises(cancel.Cancelled):
        with cancel.phase(0.5, 1.0, "outer"), cancel.phase(0.0, 0.5, "inner"):
            cancel.checkpoint(0.5)
            assert token.fraction == pytest.approx(0.625) and token.what == "inner"
            token.cancel()
            cancel.checkpoint()


def test_cancelled_is_not_an_exception_a_reader_would_turn_into_a_bad_file():
    """core.io.read turns every Exception a parser raises into VolumeReadError; a cancel must pass through."""
    assert not issubclass(cancel.Cancelled, Exception)


def test_cancel_all_reaches_a_token_of_another_thread():
    token, started, outcome = cancel.Token(), threading.Event(), []

    def work():
        with cancel.scope(token):
            started.set()
            try:
                while True:
                    cancel.checkpoint()
            except cancel.Cancelled:
                outcome.append("stopped")

    thread = threading.Thread(target=work)
    thread.start()
    started.wait(5)
    cancel.cancel_all()
    thread.join(5)
    assert outcome == ["stopped"]


def _big_nifti(tmp_path, monkeypatch):
    """A gzip NIfTI of several slabs (the slab made small, so that the test stays small)."""
    monkeypatch.setattr(nifti, "SLAB_BYTES", 16 * 16 * 4 * 2)
    data = np.arange(16 * 16 * 20, dtype=np.float32).reshape(16, 16, 20)
    path = str(tmp_path / "slabs.nii.gz")
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), path)
    return path, data


def test_a_nifti_read_in_slabs_reads_what_nibabel_reads(tmp_path, monkeypatch):
    path, data = _big_nifti(tmp_path, monkeypatch)
    np.testing.assert_array_equal(io.read(path).data, data)


def test_a_nifti_read_stops_between_slabs(tmp_path, monkeypatch):
    path, _ = _big_nifti(tmp_path, monkeypatch)
    token, seen = cancel.Token(), []
    real = cancel.checkpoint

    def checkpoint(fraction=None, what=None):
        seen.append(what)
        if what == "reading voxels" and len([w for w in seen if w == "reading voxels"]) == 3:
            token.cancel()  # as Esc would, in the middle of the voxels
        real(fraction, what)

    monkeypatch.setattr(cancel, "checkpoint", checkpoint)
    with cancel.scope(token), pytest.raises(cancel.Cancelled, match="reading voxels"):
        io.read(path)
    assert seen.count("reading voxels") == 3  # it stopped at the slab after the cancel, not at the end


def test_downsampling_in_slabs_is_the_block_mean_and_stops_when_cancelled():
    data = np.random.default_rng(3).random((30, 31, 47)).astype(np.float32)
    whole = _common._block_mean_slab(data, 3)
    np.testing.assert_array_equal(_common._block_mean(data, 3, slab_bytes=30 * 31 * 8 * 3 * 2), whole)
    token = cancel.Token()
    token.cancel()
    with cancel.scope(token), pytest.raises(cancel.Cancelled, match="downsampling"):
        _common._block_mean(data, 3, slab_bytes=30 * 31 * 8 * 3 * 2)


def test_a_write_cancelled_at_its_last_moment_leaves_no_file(ov, tmp_path, monkeypatch):
    """Cancelled after OpenVDB wrote the temporary file, before it is moved into place: neither remains."""
    token = cancel.Token()
    real_write = ov.write

    def write(path, grids):
        real_write(path, grids=grids)
        token.cancel()

    monkeypatch.setattr(ov, "write", write)
    with cancel.scope(token), pytest.raises(cancel.Cancelled):
        vdb.write_vdb(Volume(data=np.ones((8, 8, 8), np.float32), name="v"), tmp_path / "v.vdb")
    assert os.listdir(tmp_path) == []


def test_background_work_hands_over_its_result_or_its_error():
    from voxel_optics.adapter.jobs import BackgroundWork

    work = BackgroundWork(lambda: 42, "answering")
    assert work.wait(5) and work.result == 42 and work.error is None
    failing = BackgroundWork(lambda: 1 / 0, "dividing")
    assert failing.wait(5) and isinstance(failing.error, ZeroDivisionError)


def test_background_work_cancelled_stops_and_takes_back_what_it_made(tmp_path):
    """Esc while the work runs: it stops at its next checkpoint. Esc after its last checkpoint (the file already in
    place): undo removes the file, whichever of the thread and the cancel comes second."""
    from voxel_optics.adapter.jobs import BackgroundWork

    def looping():
        while True:
            cancel.checkpoint(None, "looping")

    running = BackgroundWork(looping, "looping")
    running.cancel()
    assert running.wait(5) and isinstance(running.error, cancel.Cancelled)

    def make_file(release):
        path = tmp_path / "made.vdb"
        path.write_bytes(b"grid")
        release.wait(5)  # the cancel comes now, after the last checkpoint
        return str(path)

    release = threading.Event()
    late = BackgroundWork(lambda: make_file(release), "writing", undo=os.remove)
    late.cancel()
    release.set()
    assert late.wait(5) and late.result is None
    assert os.listdir(tmp_path) == []
    released = threading.Event()
    released.set()
    finished = BackgroundWork(lambda: make_file(released), "writing", undo=os.remove)
    finished._thread.join(10)
    finished.cancel()  # the thread was done before the cancel: the cancel takes it back
    assert os.listdir(tmp_path) == [] and finished.result is None
