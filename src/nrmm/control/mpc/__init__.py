"""The cascaded MPC: slave (eq. 4.35-4.47), master (eq. 4.48-4.59), structured constraints, QP
adapter.
"""
