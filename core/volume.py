"""The Volume model: a 3D array, its index→world affine in millimetres, and what its values mean."""

from dataclasses import dataclass, field

import numpy as np


class Spacing:
    """The voxel size of anything with an index → mm ``affine``."""

    @property
    def spacing(self):
        """Voxel size in mm along i, j, k (lengths of the affine's columns)."""
        return np.linalg.norm(self.affine[:3, :3], axis=0)

    @property
    def mean_spacing(self):
        return float(np.mean(self.spacing))


@dataclass
class Volume(Spacing):
    """A scalar field on a regular grid.

    data     array shaped (nx, ny, nz), indexed data[i, j, k]; original dtype kept.
    affine   4×4 float64, (i, j, k, 1) → world millimetres; voxel centres at integer indices.
    name     a short name (usually the file's stem).
    units    what a value means ("HU", "kT/e", "a.u.", …).
    modality "CT", "MR", "MICROSCOPY", "POTENTIAL", "DENSITY", or "" when unknown.
    metadata free-form source facts (header fields, file path, reader, …), JSON-serialisable.
    channels the channels' names when the last axis of a 4D ``data`` is channels (a multichannel volume:
             core.channels), not time; empty otherwise.
    """

    data: np.ndarray
    affine: np.ndarray = field(default_factory=lambda: np.eye(4))
    name: str = "volume"
    units: str = ""
    modality: str = ""
    metadata: dict = field(default_factory=dict)
    channels: tuple = ()

    def __post_init__(self):
        self.affine = np.asarray(self.affine, dtype=np.float64)
        self.channels = tuple(str(name) for name in self.channels)
        if self.data.ndim not in (3, 4):
            raise ValueError(f"a Volume needs a 3D (or 4D time series) array, found shape {self.data.shape}")
        if self.channels and (self.data.ndim != 4 or self.data.shape[3] != len(self.channels)):
            raise ValueError(
                f"{len(self.channels)} channels need data shaped (nx, ny, nz, {len(self.channels)}), "
                f"found {self.data.shape}"
            )
        if self.affine.shape != (4, 4):
            raise ValueError(f"the affine must be 4×4, found {self.affine.shape}")
        if min(self.data.shape[:3]) < 1:
            raise ValueError(f"a Volume needs at least one voxel on each axis, found shape {self.data.shape}")

    @property
    def shape(self):
        """(nx, ny, nz): the spatial shape (a 4D series' frames are the last axis)."""
        return tuple(self.data.shape[:3])

    @property
    def is_multichannel(self):
        return bool(self.channels)

    @property
    def is_series(self):
        """A 4D time series (frames on the last axis), not a multichannel volume."""
        return self.data.ndim == 4 and not self.channels

    def channel(self, c):
        """Channel ``c`` as a 3D Volume (its name appended to the volume's)."""
        return Volume(
            data=self.data[..., c],
            affine=self.affine,
            name=f"{self.name}_{self.channels[c]}",
            units=self.units,
            modality=self.modality,
            metadata=dict(self.metadata, channel=c),
        )

    def outside_values(self):
        """:meth:`outside_value` of each channel (a one-channel volume: of itself)."""
        if not self.channels:
            return [self.outside_value()]
        return [self.channel(c).outside_value() for c in range(len(self.channels))]

    @property
    def value_range(self):
        """(min, max) over finite values, as Python floats."""
        finite = self.data[np.isfinite(self.data)] if self.data.dtype.kind == "f" else self.data
        if finite.size == 0:
            return (0.0, 0.0)
        return (float(finite.min()), float(finite.max()))

    def outside_value(self):
        """The value the scan has around its content: the median of its six boundary faces (finite values).

        Used as the grid's background, so that interpolation across the grid's edge blends into what
        the scan shows there (air in a CT, 0 around a potential) rather than into an arbitrary 0.
        """
        d = self.data if self.data.ndim == 3 else self.data[..., 0]
        faces = np.concatenate([f.ravel() for f in (d[0], d[-1], d[:, 0], d[:, -1], d[:, :, 0], d[:, :, -1])])
        faces = faces[np.isfinite(faces)] if faces.dtype.kind == "f" else faces
        return float(np.median(faces)) if faces.size else 0.0

    def corners_mm(self):
        """The 8 corners of the voxel-cell box (index −0.5 … n−0.5) in world millimetres, (8, 3)."""
        nx, ny, nz = self.shape
        lo, hi = -0.5, np.array([nx, ny, nz]) - 0.5
        idx = np.array([[x, y, z, 1.0] for x in (lo, hi[0]) for y in (lo, hi[1]) for z in (lo, hi[2])])
        return (idx @ self.affine.T)[:, :3]

    def extent_mm(self):
        """Physical size along i, j, k: n · spacing."""
        return np.array(self.shape) * self.spacing
