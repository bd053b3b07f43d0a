"""Bounds on ``max ‖G x‖`` over a box: the problem, presolve, corner search, SDP, exact solvers,
and the certification core that chooses between them."""

from .certify import Certificate, certify
from .core import METHODS, CertifyOptions, Widening, register_method, solve
from .corners import CornerSearchOptions, corner_search, corner_search_batch
from .presolve import BatchReduction, PresolveOptions, Reduction, presolve
from .problem import BoxQP
from .relaxation import RelaxationOptions, sdp_bound, sdp_bound_batch

__all__ = [
    "METHODS", "BatchReduction", "BoxQP", "Certificate", "CertifyOptions", "CornerSearchOptions",
    "PresolveOptions", "RelaxationOptions", "Reduction", "Widening", "certify", "corner_search",
    "corner_search_batch", "presolve", "register_method", "sdp_bound", "sdp_bound_batch", "solve",
]
