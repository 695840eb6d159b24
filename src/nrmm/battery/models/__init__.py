"""Cell and module models: local model networks (LOLIMOT), the 2-RC baseline, thermal and module
models.
"""
