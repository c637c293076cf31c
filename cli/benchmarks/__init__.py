"""Benchmarks behind `ontime bench`: the sim, the service and the dashboard, as figures."""
