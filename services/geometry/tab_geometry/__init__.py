"""Geometry service: back-projection, fusion, cleaning, multi-view visibility and boxes (the paper's Build step)."""

__version__ = "0.1.0"
