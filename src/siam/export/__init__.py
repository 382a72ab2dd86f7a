"""Export: the estimated model as a URDF with convex collision pieces, and its simulation check."""

from siam.export.stage import run
from siam.export.urdf import ExportConfig, ExportPart, ExportResult, export_urdf, joint_name
from siam.export.verify import (
    CheckRow,
    ReplaySpec,
    VerifyConfig,
    VerifyReport,
    read_replay,
    verify,
    write_replay,
)

__all__ = [
    "CheckRow",
    "ExportConfig",
    "ExportPart",
    "ExportResult",
    "ReplaySpec",
    "VerifyConfig",
    "VerifyReport",
    "export_urdf",
    "joint_name",
    "read_replay",
    "run",
    "verify",
    "write_replay",
]
