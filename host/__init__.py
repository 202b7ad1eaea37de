"""Host tools for OVF planning of a free-floating planar manipulator: planner, upload, plotting."""

# The package version (pyproject.toml reads it from here; `host --version` prints it).
__version__ = "0.1.0"
