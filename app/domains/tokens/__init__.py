"""Scoped API tokens (issue 15): random tokens shown once, stored as SHA-256 hashes."""
