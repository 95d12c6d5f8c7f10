"""The inner loop (section V): design, certificate, the law (16)-(18), (24)-(26), spillover."""

from .certificate import Certificate, Check
from .design import DesignError, InnerDesign, design_inner, feedback_gain, lyapunov_matrix

__all__ = ["Certificate", "Check", "DesignError", "InnerDesign", "design_inner",
           "feedback_gain", "lyapunov_matrix"]
