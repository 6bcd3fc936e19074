"""What every domain shares: the generic repository (get or 404, names, pages, dependants,
guarded deletes), unique names, LIKE escaping and page limits.

A domain declares its repository once (``MODELS = Repository(Model, "model", ...)``) and
keeps only the queries that are its own (filters, versions) in its ``repository.py``.
"""
