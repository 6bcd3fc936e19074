"""Long work as jobs: the Dask executor, the job kinds and the runner (no web, no database)."""
