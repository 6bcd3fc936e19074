"""Approvals: CI model-approval verdicts, stored append-only (issue 12)."""
