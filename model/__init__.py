"""What computes grasps: sampling, crops, approach geometry, the CNN. Imports only ``store``."""
