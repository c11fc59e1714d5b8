"""Test instruments for the executive: objects placed in the twin, and detectors that propose
scripted grasps (the network is tested on its own; these let a test choose the grasp)."""
import numpy as np

from twin.grasp_geometry import table_to_image_grasp


def placed_top(w, spec, xy, yaw):
    """Place ``spec`` at ``xy`` (m) with ``yaw`` (rad), let it settle, and return the centre of its
    top face (base frame, m)."""
    w.add_object(spec, xy, yaw)
    w.settle()
    T = w.object_pose(spec.name)
    _, hi = w.client.getAABB(w.objects[spec.name].body)
    return np.array([T[0, 3], T[1, 3], hi[2] - w.T_world_base[2, 3]])


class ScriptedDetector:
    """Proposes one fixed grasp, given in the base frame, whatever the frame shows."""

    name, k, bf16, object_side = "scripted", None, False, None

    def __init__(self, centre, yaw, opening):
        self.centre, self.yaw, self.opening = np.asarray(centre, float), yaw, opening
        self.calls = 0

    def detect(self, frame, support=None):
        from twin.perception.preprocess import CropBox
        from twin.perception.detector import Detection

        self.calls += 1
        rect = table_to_image_grasp(self.centre, self.yaw, self.opening, frame.intrinsics,
                                    frame.T_base_camera).with_quality(0.9)
        box = CropBox(0, 0, min(frame.rgb.shape[:2]))
        return Detection([rect], [rect], np.zeros((4, 224, 224), np.float32), box, np.eye(3),
                         {"preprocess": 0.0, "network": 0.0, "decode": 0.0, "total": 0.0})


class PoseDetector:
    """Proposes grasps about an object's true pose in the twin, read at each frame: on the first
    frame ``first`` and on later ones ``later``, each (dx, dy, yaw, opening) from the centre of
    the object's top (m, rad), where the image shows it: projected through ``T_true``, the
    camera's true pose, where the executive's calibration is off.  A test instrument: what it
    proposes follows the object, so a fresh look finds an object that was pushed."""

    name, k, bf16, object_side = "pose", None, False, None

    def __init__(self, world, obj, first, later=None, T_true=None):
        self.w, self.obj, self.first, self.later = world, obj, list(first), list(later or first)
        self.T_true = T_true          # where the camera really is (default: where the frame says)
        self.calls = 0

    def top(self):
        """The centre of the object's top face now (base frame, m)."""
        T = self.w.object_pose(self.obj)
        _, hi = self.w.client.getAABB(self.w.objects[self.obj].body)
        return np.array([T[0, 3], T[1, 3], hi[2] - self.w.T_world_base[2, 3]])

    def detect(self, frame, support=None):
        from twin.perception.detector import Detection
        from twin.perception.preprocess import CropBox

        self.calls += 1
        top = self.top()
        T = frame.T_base_camera if self.T_true is None else self.T_true
        rects = [table_to_image_grasp(top + [dx, dy, 0.0], yaw, opening, frame.intrinsics, T).with_quality(0.9 - 0.1 * i)
                 for i, (dx, dy, yaw, opening) in enumerate(self.first if self.calls == 1 else self.later)]
        box = CropBox(0, 0, min(frame.rgb.shape[:2]))
        return Detection(rects, rects, np.zeros((4, 224, 224), np.float32), box, np.eye(3),
                         {"preprocess": 0.0, "network": 0.0, "decode": 0.0, "total": 0.0})
