"""Box geometry between the LiDAR frame, the rectified camera frame and image_2.

Camera boxes are KITTI's `[x, y, z, h, w, l, ry]` (bottom centre, rectified camera 0).
LiDAR boxes are `[x, y, z, l, w, h, yaw]` (geometric centre, Velodyne frame), the layout
the detector regresses (paper eq. 1.1-1.7).
"""
import numpy as np

NEAR_PLANE = 0.1  # metres in front of the camera; box edges are clipped here before projecting


def _rotation_y(ry):
    c, s = np.cos(ry), np.sin(ry)
    zeros, ones = np.zeros_like(ry), np.ones_like(ry)
    return np.stack([np.stack([c, zeros, s], -1),
                     np.stack([zeros, ones, zeros], -1),
                     np.stack([-s, zeros, c], -1)], -2)


def box3d_corners(boxes):
    """(N, 7) camera boxes -> (N, 8, 3) corners; 0-3 the bottom face, 4-7 the top, same order."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    h, w, l = boxes[:, 3:4], boxes[:, 4:5], boxes[:, 5:6]
    x = l / 2 * np.array([1, 1, -1, -1, 1, 1, -1, -1])
    y = -h * np.array([0, 0, 0, 0, 1, 1, 1, 1])
    z = w / 2 * np.array([1, -1, -1, 1, 1, -1, -1, 1])
    local = np.stack([x, y, z], -1)                                   # (N, 8, 3)
    return local @ np.swapaxes(_rotation_y(boxes[:, 6]), 1, 2) + boxes[:, None, :3]


BOX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                      [0, 4], [1, 5], [2, 6], [3, 7]])


def near_clipped_edges(corners):
    """The 12 edges of each box (N, 8, 3 camera corners) cut at the near plane: (N, 12, 2, 3)
    segment end points and (N, 12) whether any of the edge is in front of the plane."""
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 8, 3)
    a, b = corners[:, BOX_EDGES[:, 0]], corners[:, BOX_EDGES[:, 1]]   # (N, 12, 3)
    da, db = a[..., 2] - NEAR_PLANE, b[..., 2] - NEAR_PLANE
    t = np.where((da * db) < 0, da / np.where(da != db, da - db, 1), 0)
    cut = a + t[..., None] * (b - a)                                  # where the edge meets the plane
    a = np.where((da < 0)[..., None], cut, a)
    b = np.where((db < 0)[..., None], cut, b)
    return np.stack([a, b], 2), (da >= 0) | (db >= 0)


def projected_edges(corners, calib):
    """(N, 8, 3) camera corners -> the 12 edges in image_2, cut at the near plane first (so a box
    partly behind the camera projects correctly): (N, 12, 2, 2) pixel end points and (N, 12)
    whether any of the edge is in front of the plane."""
    segments, valid = near_clipped_edges(corners)
    uv = calib.rect_to_image(segments.reshape(-1, 3)).reshape(len(segments), 12, 2, 2)
    return uv, valid


def box2d_from_edges(uv, valid, image_shape):
    """Projected edges (`projected_edges`) -> (N, 4) x1, y1, x2, y2 clipped to the image. A box wholly
    behind the camera gives a row of NaN; a box wholly outside the image gives a degenerate box
    (x1 == x2 or y1 == y2) on the border."""
    height, width = image_shape[:2]
    keep = np.repeat(valid[..., None], 2, -1)[..., None]
    lo = np.where(keep, uv, np.inf).min((1, 2))
    hi = np.where(keep, uv, -np.inf).max((1, 2))
    box = np.concatenate([lo, hi], 1)
    limit = np.array([width - 1, height - 1, width - 1, height - 1], dtype=np.float64)
    box = np.clip(box, 0, limit)
    box[~valid.any(1)] = np.nan
    return box


def box2d_from_corners(corners, calib, image_shape):
    """(N, 8, 3) camera corners -> (N, 4) image-clipped 2D boxes (`box2d_from_edges`)."""
    return box2d_from_edges(*projected_edges(corners, calib), image_shape)


def crop_box(image, box2d):
    """The pixels of a 2D box (x1, y1, x2, y2), outward to whole pixels, inside the image;
    None when nothing is left."""
    h, w = image.shape[:2]
    x1, y1 = max(int(np.floor(box2d[0])), 0), max(int(np.floor(box2d[1])), 0)
    x2, y2 = min(int(np.ceil(box2d[2])), w), min(int(np.ceil(box2d[3])), h)
    if x2 - x1 < 1 or y2 - y1 < 1:
        return None
    return image[y1:y2, x1:x2]


def projected_box2d(obj, calib, image_shape):
    """The 2D box of the label's 3D box projected through the calibration (what the classifier
    sees at fusion time, where the boxes come from VoxelNet), instead of the labelled 2D box."""
    return tuple(box2d_from_corners(box3d_corners(np.array([obj.box3d])), calib, image_shape)[0])


def fov_mask(points, calib, image_shape):
    """bool (N,): LiDAR points in front of the camera whose projection lies inside image_2."""
    points = np.asarray(points)
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    uvw = calib.velo_to_image_homogeneous(points[:, :3])
    depth = uvw[:, 2]
    front = depth > NEAR_PLANE
    height, width = image_shape[:2]
    # in front, u = uw / w lies in [0, width) exactly when 0 <= uw < width * w (no division)
    return (front & (uvw[:, 0] >= 0) & (uvw[:, 0] < width * depth) & (uvw[:, 1] >= 0)
            & (uvw[:, 1] < height * depth))


def camera_to_lidar_boxes(boxes, calib):
    """(N, 7) camera [x, y, z, h, w, l, ry] -> (N, 7) LiDAR [x, y, z, l, w, h, yaw]."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    h, w, l, ry = boxes[:, 3], boxes[:, 4], boxes[:, 5], boxes[:, 6]
    centre = boxes[:, :3] - np.stack([np.zeros_like(h), h / 2, np.zeros_like(h)], 1)
    xyz = calib.rect_to_velo(centre)
    return np.column_stack([xyz, l, w, h, limit_angle(-ry - np.pi / 2)])


def lidar_to_camera_boxes(boxes, calib):
    """(N, 7) LiDAR [x, y, z, l, w, h, yaw] -> (N, 7) camera [x, y, z, h, w, l, ry]."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    l, w, h, yaw = boxes[:, 3], boxes[:, 4], boxes[:, 5], boxes[:, 6]
    centre = calib.velo_to_rect(boxes[:, :3])
    bottom = centre + np.stack([np.zeros_like(h), h / 2, np.zeros_like(h)], 1)
    return np.column_stack([bottom, h, w, l, limit_angle(-yaw - np.pi / 2)])


def limit_angle(angle):
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def observation_angle(camera_boxes):
    """KITTI's alpha: rotation_y less the ray angle to the box centre."""
    boxes = np.asarray(camera_boxes, dtype=np.float64).reshape(-1, 7)
    return limit_angle(boxes[:, 6] - np.arctan2(boxes[:, 0], boxes[:, 2]))


def lidar_bev_rects(boxes):
    """LiDAR boxes -> BEV rectangles [cx, cy, length, width, angle]."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    return boxes[:, [0, 1, 3, 4, 6]]


def camera_bev_rects(boxes):
    """Camera boxes -> BEV rectangles in the (x, z) plane; -ry turns it the way the corners do."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    return np.column_stack([boxes[:, 0], boxes[:, 2], boxes[:, 5], boxes[:, 4], -boxes[:, 6]])


def points_in_lidar_boxes(points, boxes):
    """bool (N_points, N_boxes): point inside the LiDAR box (surface included)."""
    points = np.asarray(points)[:, :3]
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    d = points[:, None, :] - boxes[None, :, :3]
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    local_x = d[..., 0] * c + d[..., 1] * s
    local_y = -d[..., 0] * s + d[..., 1] * c
    return ((np.abs(local_x) <= boxes[:, 3] / 2) & (np.abs(local_y) <= boxes[:, 4] / 2)
            & (np.abs(d[..., 2]) <= boxes[:, 5] / 2))
