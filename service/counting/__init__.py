"""``model.detector: auto``: each camera counts with the teacher until SARM has learnt it and agrees
with the teacher there, then with SARM, audited by the teacher (``lifecycle``, ``agreement``)."""

from service.counting.agreement import AuditFrame, teacher_unreliable, window_agreement
from service.counting.lifecycle import CameraCounting, passes
from service.counting.teacher import FloorTeacher

__all__ = ["AuditFrame", "CameraCounting", "FloorTeacher", "passes", "teacher_unreliable", "window_agreement"]
