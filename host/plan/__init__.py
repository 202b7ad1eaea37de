"""The OVF trajectory planner (Rybus et al., sections 3-4): scenario loading, planning, smoothing, output."""
