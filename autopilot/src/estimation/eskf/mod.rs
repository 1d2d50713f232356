//! Seed 2, section VI: the error-state EKF.
