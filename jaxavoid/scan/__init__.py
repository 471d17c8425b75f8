"""Scans to room files: read clouds (E57, LAS/LAZ, PLY, PCD, XYZ), level them, fit wall and
object prisms, and model the space no sensor ray passed through as unknown prisms."""

from .boxes import box_iou
from .cloud import SCAN_FORMATS, Cloud, read_scan
from .cover import CoverageReport, coverage_report
from .figure import plot_scan
from .io import FORMATS, is_organized, read_cloud, write_cloud
from .model_figure import plot_room_model
from .occupancy import FREE, OCCUPIED, UNKNOWN, Occupancy, classify
from .pipeline import CEILING, FLOOR, NOISE, WALL_OR_OUTSIDE, ScanParams, ScanResult, scan_to_room

__all__ = [
    "CEILING", "FLOOR", "FORMATS", "FREE", "NOISE", "OCCUPIED", "SCAN_FORMATS", "UNKNOWN",
    "WALL_OR_OUTSIDE", "Cloud", "CoverageReport", "Occupancy", "ScanParams", "ScanResult",
    "box_iou", "classify", "coverage_report", "is_organized", "plot_room_model", "plot_scan",
    "read_cloud", "read_scan", "scan_to_room", "write_cloud",
]
