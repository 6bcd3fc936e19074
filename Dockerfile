# hilstab service image: the API on port 8000, the embedded SQLite database in /data
# (a volume), or PostgreSQL when HILSTAB_DATABASE_URL names one.
#   docker build -t hilstab .
#   docker run --rm -p 8000:8000 -v hilstab-data:/data hilstab
# Dependencies come from the lock requirements/runtime.txt (hashes checked), the same
# versions the tests ran with; refresh it with `bash scripts/lock.sh`.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    HILSTAB_DATA_DIR=/data

WORKDIR /srv/hilstab
# dependencies first: a layer that survives code changes
COPY requirements/runtime.txt requirements/runtime.txt
RUN pip install --require-hashes -r requirements/runtime.txt
COPY pyproject.toml README.md alembic.ini ./
COPY app ./app
COPY benchmarks ./benchmarks
COPY migrations ./migrations
# editable, without dependencies (all locked above) and with the locked setuptools: the
# migrations directory stays beside the package, where app.db.migrate finds it
RUN pip install --no-deps --no-build-isolation -e . \
    && useradd --create-home --uid 10001 hilstab \
    && mkdir -p /data && chown hilstab /data

USER hilstab
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"
CMD ["sh", "-c", "hilstab db upgrade && exec hilstab serve --host 0.0.0.0 --port 8000"]
