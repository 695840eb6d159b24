"""State-of-charge estimation: the LMN fuzzy observer, the EKF on the 2-RC model, coulomb counting."""
