"""LiDAR + camera late fusion (paper abstract, 1.5): the two trained networks and the projection
between them (`system`), a fused frame and its records (`fused_frame`), its files and pictures
(`outputs`), the scores of a fused split (`evaluation`) and the low-light study (`low_light`)."""
from .fused_frame import DEFAULT_SCORE, STAGES, FusedFrame
from .system import Fusion, UserError, crops_to_classify, darken

__all__ = ["DEFAULT_SCORE", "STAGES", "FusedFrame", "Fusion", "UserError", "crops_to_classify", "darken"]
