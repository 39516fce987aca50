"""Vision service: text- and point-prompted segmentation, detection, Set-of-Marks rendering and the result cache."""

__version__ = "0.1.0"
