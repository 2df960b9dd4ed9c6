"""Figures (matplotlib) and PDF assembly (reportlab) for calibration and acceptance reports."""
