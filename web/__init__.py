"""The production manager's 3D dashboard (the only package that imports viser)."""
