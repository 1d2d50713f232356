//! Estimation: seed 1's dead reckoning and discrete linear Kalman filter, and seed 2's
//! error-state EKF. Each estimator is a pure module: `predict` plus one fusion per sensor,
//! each returning its innovation, innovation variance and test ratio.

pub mod dead_reckoning;
pub mod eskf;
pub mod linear_kf;
