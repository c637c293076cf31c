# ontime service image. Untested here (no Docker engine on the build machine): keep it in
# step with `ontime serve --help`.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin ontime \
    && mkdir -p /data && chown ontime:ontime /data

WORKDIR /app
COPY pyproject.toml README.md ./
COPY sim ./sim
COPY service ./service
COPY web ./web
COPY cli ./cli
RUN pip install .

USER ontime
VOLUME ["/data"]
EXPOSE 8000
# The dashboard is at /dashboard/ on 8000; viser itself listens on the loopback only.

# The service refuses a non-loopback --host without ONTIME_TOKEN: pass one at run time.
HEALTHCHECK --interval=15s --timeout=3s --start-period=20s --retries=3 \
    CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2).status == 200 else 1)"

ENTRYPOINT ["ontime", "serve"]
CMD ["--host", "0.0.0.0", "--port", "8000", "--viser-port", "8080", "--db", "/data/ontime.db", "--map", "paper"]
