//! Seed 1, section III-B: dead reckoning (eq. 14) and IMU strapdown integration.
