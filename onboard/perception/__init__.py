"""Perception: tank-wall detection from the Micron mechanical scanning sonar.

Pipeline (paper, advanced GNC, Algorithm 1): sonar beams -> first strong return per beam
(:func:`.scan.wall_return`) -> motion-corrected world-frame point cloud per 360 deg turn or
sector sweep (:class:`.scan.ScanAssembler`) -> wall lines by split-and-merge or RANSAC
(:mod:`.lines`) -> two path-following waypoints at a set distance from one wall
(:mod:`.waypoints`). Sans-IO and deterministic.
"""

from onboard.perception.lines import (
    LineConfig, Segment, fit_line_tls, ransac_lines, split_and_merge,
)
from onboard.perception.scan import PoseHistory, Scan, ScanAssembler, ScanConfig, wall_return
from onboard.perception.waypoints import select_wall, waypoints_from_wall

__all__ = [
    "LineConfig", "Segment", "fit_line_tls", "ransac_lines", "split_and_merge",
    "PoseHistory", "Scan", "ScanAssembler", "ScanConfig", "wall_return",
    "select_wall", "waypoints_from_wall",
]
