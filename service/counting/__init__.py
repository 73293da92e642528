"""``model.detector: auto``: each camera counts with the teacher until SARM has learnt it and agrees
with the teacher there, then with SARM, audited by the teacher (``lifecycle``, ``agreement``)."""

from service.counting.agreement import AuditFrame, teacher_unreliable, window_agreement
from service.counting.lifecycle import CameraCounting, nearer_the_bar, passes
from service.counting.teacher import FloorTeacher

__all__ = [
    "AuditFrame",
    "CameraCounting",
    "FloorTeacher",
    "nearer_the_bar",
    "passes",
    "teacher_unreliable",
    "window_agreement",
]
