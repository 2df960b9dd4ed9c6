"""Pose of the marker: EPnP/IPPE initial pose, LM refinement, uncertainty, Euler angles."""
