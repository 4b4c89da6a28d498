"""Viewers read run records and landscapes, and never train.

``viewer.static``: a picture per landscape (fitness heatmap with every run's mean trajectory).
"""
