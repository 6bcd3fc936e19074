"""CI model approval: a policy of checks, their evaluation and the reports (issue 12).

:mod:`.policy` reads and validates the TOML policy (errors name the TOML path),
:mod:`.checks` runs each check kind on the engine's analyses, :mod:`.modes` decides
which pole pair a named mode is, :mod:`.report` renders the table, JUnit XML and
Markdown from the approval's JSON dict.
"""

from app.engine.approval.checks import (
    ApprovalResult,
    CheckResult,
    ControllerSpec,
    Subject,
    bind,
    evaluate,
)
from app.engine.approval.policy import (
    CHECK_KINDS,
    Policy,
    PolicyError,
    parse_policy,
    parse_policy_toml,
)

__all__ = [
    "CHECK_KINDS", "ApprovalResult", "CheckResult", "ControllerSpec", "Policy", "PolicyError", "Subject", "bind",
    "evaluate", "parse_policy", "parse_policy_toml",
]
