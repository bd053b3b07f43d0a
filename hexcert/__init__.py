"""hexcert: certified worst-case error bounds for hexapods over their workspace."""

from . import designs
from .allocation import Allocation, AllocationOptions, allocate
from .bounds import BoxQP, Certificate, CertifyOptions, certify, presolve
from .budget import Budget, budget_table, pose_budget
from .designs import Design, GoughStewart, Guideway
from .errors import TARGETS, Tolerances, error_problem
from .exceptions import InputError, InputTypeError, UnassembledPoseError
from .kinematics import FKResult, IKResult, forward_kinematics, inverse_kinematics, jacobian
from .poses import PoseCertificates, certify_poses
from .region import RegionCertificate, RegionOptions, certify_region
from .rotations import euler_zyx, exp_so3, from_tool_axis, log_so3
from .statistics import PoseStatistics, StatisticsOptions, pose_statistics
from .tables import certify_workspace, compare, per_point, summarize
from .workspace import Workspace, WorkspaceOptions, workspace

__version__ = "0.1.0"

__all__ = [
    "BoxQP", "Certificate", "CertifyOptions", "Tolerances", "certify", "error_problem", "presolve",
    "Design", "FKResult", "GoughStewart", "Guideway", "TARGETS", "UnassembledPoseError",
    "InputError", "InputTypeError",
    "IKResult", "designs", "euler_zyx", "exp_so3",
    "forward_kinematics", "from_tool_axis", "inverse_kinematics", "jacobian", "log_so3",
    "PoseCertificates", "Workspace", "WorkspaceOptions", "certify_poses", "certify_workspace",
    "RegionCertificate", "RegionOptions", "certify_region",
    "compare", "per_point", "summarize", "workspace",
    "Allocation", "AllocationOptions", "allocate", "Budget", "budget_table", "pose_budget",
    "PoseStatistics", "StatisticsOptions", "pose_statistics",
]
