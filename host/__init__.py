"""Host tools for OVF planning of a free-floating planar manipulator: planner, upload, plotting."""
