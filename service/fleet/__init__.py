"""The fleet: robots, missions and obstacles in the API process, fed by the workers."""
