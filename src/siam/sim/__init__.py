"""MuJoCo simulation: the scene (object + xArm6 + wrist camera), rendering and the interaction."""
