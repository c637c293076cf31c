"""The ontime fleet supervision service: REST and WebSocket API, workers, alerts, history."""
