"""Optimal model-based design of experiments (section 2.3): Fisher information, optimiser,
constraints.
"""
