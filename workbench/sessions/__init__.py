"""Captured and simulated sessions: folder format, frame sources, run loop, results files."""
