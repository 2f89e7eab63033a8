"""KITTI I/O, calibration, geometry and evaluation (numpy and OpenCV only)."""
from .errors import KittiFormatError
from .io import Object3D, check_frame_id, read_image, read_labels, read_velodyne, write_labels
from .calib import Calibration
from .geometry import (box2d_from_corners, box3d_corners, camera_to_lidar_boxes, fov_mask,
                       lidar_to_camera_boxes, observation_angle, points_in_lidar_boxes)
from .iou import bev_iou
from .dataset import Dataset
from .detections import Detections

__all__ = ["KittiFormatError", "Object3D", "check_frame_id", "read_image", "read_labels",
           "read_velodyne", "write_labels", "Calibration", "box2d_from_corners", "box3d_corners",
           "camera_to_lidar_boxes", "fov_mask", "lidar_to_camera_boxes", "observation_angle",
           "points_in_lidar_boxes", "bev_iou", "Dataset", "Detections"]
