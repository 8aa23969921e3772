# The Roombots supervisor: HTTP API on 8000, viewer on 8080.
#   docker build -t roombots . && docker run -p 8000:8000 -p 8080:8080 roombots
# The commands are the README's and CI's: `pip install -e .`, `roombots build-db`, `roombots serve`.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/app/.numba-cache \
    MPLCONFIGDIR=/app/.mpl-cache \
    ROOMBOTS_DB=/app/db/roombots.sqlite

RUN useradd --create-home --uid 10001 roombots
WORKDIR /app

# Dependencies first (cached while only the sources change).
COPY pyproject.toml README.md ./
COPY roombots ./roombots
COPY db ./db
COPY server ./server
COPY viewer ./viewer
COPY cli ./cli
RUN pip install -e . && mkdir -p /app/db /app/.numba-cache /app/.mpl-cache \
    && chown -R roombots:roombots /app

USER roombots
# The default database, built at image build time with the same command as CI.
# Progress as plain lines in the build log (stderr is not a terminal there).
RUN roombots build-db --out /app/db/roombots.sqlite

EXPOSE 8000 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD python -c "import urllib.request, sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"

ENTRYPOINT ["roombots", "serve", "--host", "0.0.0.0"]
CMD ["--port", "8000", "--viewer-port", "8080"]
