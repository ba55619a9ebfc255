"""Mechanism models: pure energy, constraint and output functions that the engine solves."""
