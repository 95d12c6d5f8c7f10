"""The explicit law (29): the public names of its modules (the law and its file, the builders, the point location)."""

from .law import (BASE_INDEX, FORMAT_VERSION, ExplicitLaw, LawFileError, Region,
                  base_limits_hold, check_law_matches, law_dependencies)
from .mpqp import plan_tails
from .sampled import build_explicit_law
from .search_tree import locate_python

__all__ = ["Region", "ExplicitLaw", "build_explicit_law", "FORMAT_VERSION", "locate_python",
           "LawFileError", "law_dependencies", "check_law_matches", "plan_tails",
           "base_limits_hold", "BASE_INDEX"]
