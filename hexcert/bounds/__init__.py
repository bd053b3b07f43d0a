"""Bounds on ``max ‖G x‖`` over a box: the problem, presolve, corner search, SDP, exact solvers."""

from .certify import Certificate, CertifyOptions, certify
from .corners import CornerSearchOptions, corner_search
from .presolve import PresolveOptions, Reduction, presolve
from .problem import BoxQP
from .relaxation import RelaxationOptions, sdp_bound

__all__ = [
    "BoxQP", "Certificate", "CertifyOptions", "CornerSearchOptions", "PresolveOptions",
    "RelaxationOptions", "Reduction", "certify", "corner_search", "presolve", "sdp_bound",
]
