"""What a views shard is made with: the sensor, the cloud and the labels (`ViewSettings`), kept apart from the
rendering so that configs and the CLI load without Open3D."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from recongen.sensors.camera import CAMERAS, Camera
from recongen.sensors.kinect_noise import KinectNoise
from recongen.volume import Volume

UNIT_BOX_MARGIN = 1.03  # clouds are scaled to fit a box of side 1/1.03 (the authors' margin)
OCCUPANCY_RES = 32  # VoxelCNN's grid over the unit box of the object frame
LATERAL_MARGIN_PX = 6  # crop margin for the lateral shift (about 4 sigma at normal incidence)


@dataclass(frozen=True)
class ViewSettings:
    views: int = 200
    points: int = 1000
    sdf_points: int = 3072
    distance: float = 1.5
    distance_range: tuple[float, float] | None = None
    """Each view's distance drawn uniformly in [near, far] instead of `distance` (see label_views)."""
    camera: Camera = field(default_factory=lambda: CAMERAS["kinect_v1"])
    noise: str = "kinect_v1"
    kinect: KinectNoise = field(default_factory=KinectNoise)
    cloud_sampling: str = "random"
    min_cloud_points: int = 64
    sdf_near_fractions: tuple[float, float] = (1 / 3, 1 / 3)
    sdf_near_variances: tuple[float, float] = (0.0025, 0.00025)
    volume: Volume = field(default_factory=Volume)
    winding_grid: int = 64

    def attrs(self) -> dict[str, Any]:
        """Everything that made the shard, as HDF5 attributes."""
        out: dict[str, Any] = {**self.camera.attrs(), **self.kinect.attrs()}
        for key, value in asdict(self).items():
            if key not in ("camera", "kinect", "volume", "distance_range"):
                out[key] = list(value) if isinstance(value, tuple) else value
        out["distance_range"] = list(self.distance_range or [])  # HDF5 holds no None: [] is no range
        out["noise"] = self.noise
        out["volume_center"], out["volume_half"] = list(self.volume.center), self.volume.half
        out["rotation_frame"] = (
            "rotation maps the catalog mesh frame (canonical * catalog scale: metres, centred on its box) "
            "to the camera; mesh_to_object maps the source mesh file to the object frame"
        )
        out["cloud_sampling"] = (
            f"{self.cloud_sampling}: without replacement, with replacement when a view has fewer valid "
            f"pixels than points (see cloud_pixels)"
        )
        out["occupancy_grid"] = (
            f"{OCCUPANCY_RES}^3 voxel centres ((i + 0.5) / {OCCUPANCY_RES} - 0.5) in the object frame, "
            "bit-packed in C order [x, y, z]; inside by generalised winding number, plus voxels the surface "
            "passes through"
        )
        return out
