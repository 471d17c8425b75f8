"""Point-cloud scans to room files: read clouds, level them, fit wall and object prisms."""

from .boxes import box_iou
from .figure import plot_scan
from .io import FORMATS, is_organized, read_cloud, write_cloud
from .pipeline import CEILING, FLOOR, NOISE, WALL_OR_OUTSIDE, ScanParams, ScanResult, scan_to_room

__all__ = [
    "CEILING", "FLOOR", "FORMATS", "NOISE", "WALL_OR_OUTSIDE", "ScanParams", "ScanResult",
    "box_iou", "is_organized", "plot_scan", "read_cloud", "scan_to_room", "write_cloud",
]
