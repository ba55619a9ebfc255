"""Figures: the paper's plots and the 3D drawings of structures (matplotlib)."""
