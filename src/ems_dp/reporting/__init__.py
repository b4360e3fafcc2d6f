"""Figures and the HTML page of a drive, its plans, strategies and a closed loop (figures)."""
