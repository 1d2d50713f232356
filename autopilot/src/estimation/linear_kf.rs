//! Seed 1, section III-D: the discrete linear Kalman filter (eqs. 16-18).
