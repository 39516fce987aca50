"""Segmentation and detection backends behind one Protocol per kind, and the registry that loads them."""
