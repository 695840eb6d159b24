"""Load forecasting for the master MPC: the forecaster protocol, Bayesian prediction, cycle
detection.
"""
