"""Browser design sessions (stored workspaces, read-only share links) and the design sweep."""
