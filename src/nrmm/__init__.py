"""nrmm."""
