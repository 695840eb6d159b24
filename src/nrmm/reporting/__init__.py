"""Plots and tables for people (matplotlib is imported inside the plotting functions)."""
