"""Energy-management strategies: conventional, hybrid-rule, ECMS, cascaded MPC, the DP optimum
replayed.
"""
