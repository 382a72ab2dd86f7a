"""Kinematic induction: joint type, axis and state from a part's motion (paper Eq. 5-12)."""
