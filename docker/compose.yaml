# docker compose -f docker/compose.yaml up --build   (untested here: no Docker engine)
services:
  ontime:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      ONTIME_TOKEN: ${ONTIME_TOKEN:?set ONTIME_TOKEN: every route but /healthz needs a bearer token off loopback}
    ports:
      - "8000:8000"  # the API and the dashboard at /dashboard/ (viser stays on the container's loopback)
    volumes:
      - ontime-data:/data
    restart: unless-stopped
    stop_signal: SIGTERM
    stop_grace_period: 20s

volumes:
  ontime-data:
