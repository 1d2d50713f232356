//! The ES-EKF's parameters a ground station may tune, as PX4's EKF2 names them
//! ([`EskfParams::PARAMS`]); the rest (alignment, gaps, the drag model) come from the vehicle
//! file only. Units are this filter's (noise densities, where EKF2 takes some as standard
//! deviations per sample), except EKF2_MAG_DECL (degrees) and EKF2_NOAID_TOUT (microseconds),
//! which keep PX4's.

use link::param::{choice, integer, real, ParamSpec};

use super::{EskfParams, MagFusion};

impl EskfParams {
    pub const PARAMS: &'static [ParamSpec<Self>] = &[
        real(
            "EKF2_ACC_NOISE",
            "m/s^2/sqrt(Hz)",
            1e-5,
            1.0,
            "Accelerometer white noise density",
            |p| p.accel_noise_mps2_per_rthz,
            |p, v| p.accel_noise_mps2_per_rthz = v,
        ),
        real(
            "EKF2_GYR_NOISE",
            "rad/s/sqrt(Hz)",
            1e-6,
            0.1,
            "Gyro white noise density",
            |p| p.gyro_noise_radps_per_rthz,
            |p, v| p.gyro_noise_radps_per_rthz = v,
        ),
        real(
            "EKF2_ACC_B_NOISE",
            "m/s^3/sqrt(Hz)",
            1e-7,
            0.1,
            "Accelerometer bias random walk",
            |p| p.accel_bias_random_walk_mps3_per_rthz,
            |p, v| p.accel_bias_random_walk_mps3_per_rthz = v,
        ),
        real(
            "EKF2_GYR_B_NOISE",
            "rad/s^2/sqrt(Hz)",
            1e-8,
            0.01,
            "Gyro bias random walk",
            |p| p.gyro_bias_random_walk_radps2_per_rthz,
            |p, v| p.gyro_bias_random_walk_radps2_per_rthz = v,
        ),
        real(
            "EKF2_WIND_NSD",
            "m/s^2/sqrt(Hz)",
            1e-4,
            2.0,
            "Horizontal wind random walk",
            |p| p.wind_random_walk_mps2_per_rthz,
            |p, v| p.wind_random_walk_mps2_per_rthz = v,
        ),
        real(
            "EKF2_GPS_P_NOISE",
            "m",
            0.01,
            10.0,
            "Floor on the GPS position noise (the fix's accuracy is used when larger)",
            |p| p.gps_pos_noise_min_m,
            |p, v| p.gps_pos_noise_min_m = v,
        ),
        real(
            "EKF2_GPS_V_NOISE",
            "m/s",
            0.01,
            5.0,
            "GPS velocity noise per axis",
            |p| p.gps_vel_noise_mps,
            |p, v| p.gps_vel_noise_mps = v,
        ),
        real(
            "EKF2_BARO_NOISE",
            "m",
            0.01,
            15.0,
            "Barometric altitude noise",
            |p| p.baro_noise_m,
            |p, v| p.baro_noise_m = v,
        ),
        real(
            "EKF2_MAG_NOISE",
            "gauss",
            1e-4,
            0.5,
            "Magnetometer noise per axis",
            |p| p.mag_noise_gauss,
            |p, v| p.mag_noise_gauss = v,
        ),
        real(
            "EKF2_GPS_P_GATE",
            "",
            1.0,
            100.0,
            "GPS position innovation gate, standard deviations",
            |p| p.gps_pos_gate_sigma,
            |p, v| p.gps_pos_gate_sigma = v,
        ),
        real(
            "EKF2_GPS_V_GATE",
            "",
            1.0,
            100.0,
            "GPS velocity innovation gate, standard deviations",
            |p| p.gps_vel_gate_sigma,
            |p, v| p.gps_vel_gate_sigma = v,
        ),
        real(
            "EKF2_BARO_GATE",
            "",
            1.0,
            100.0,
            "Barometer innovation gate, standard deviations",
            |p| p.baro_gate_sigma,
            |p, v| p.baro_gate_sigma = v,
        ),
        real(
            "EKF2_MAG_GATE",
            "",
            1.0,
            100.0,
            "Magnetometer innovation gate, standard deviations",
            |p| p.mag_gate_sigma,
            |p, v| p.mag_gate_sigma = v,
        ),
        real(
            "EKF2_DRAG_GATE",
            "",
            1.0,
            100.0,
            "Drag (specific force) innovation gate, standard deviations",
            |p| p.drag_gate_sigma,
            |p, v| p.drag_gate_sigma = v,
        ),
        real(
            "EKF2_DRAG_NOISE",
            "m/s^2",
            0.001,
            5.0,
            "Noise of the averaged horizontal specific force per axis",
            |p| p.drag_noise_mps2,
            |p, v| p.drag_noise_mps2 = v,
        ),
        real(
            "EKF2_REQ_EPH",
            "m",
            0.5,
            100.0,
            "GPS fixes with a worse horizontal accuracy are not used",
            |p| p.gps_max_eph_m,
            |p, v| p.gps_max_eph_m = v,
        ),
        real(
            "EKF2_MAG_DECL",
            "deg",
            -180.0,
            180.0,
            "Magnetic declination (true heading = magnetic heading + declination)",
            |p| p.mag_declination_rad.to_degrees(),
            |p, v| p.mag_declination_rad = v.to_radians(),
        ),
        choice(
            "EKF2_MAG_TYPE",
            &[(1, "heading"), (2, "3-axis field")],
            "Magnetometer fusion",
            |p| match p.mag_fusion {
                MagFusion::Heading => 1.0,
                MagFusion::Field => 2.0,
            },
            |p, v| {
                p.mag_fusion = if v == 1.0 {
                    MagFusion::Heading
                } else {
                    MagFusion::Field
                }
            },
        ),
        integer(
            "EKF2_REQ_NSATS",
            4.0,
            20.0,
            "GPS fixes with fewer satellites are not used",
            |p| f64::from(p.gps_min_satellites),
            |p, v| p.gps_min_satellites = v as u8,
        ),
        real(
            "EKF2_NOAID_TOUT",
            "us",
            1e6,
            6e7,
            "The estimate stays valid this long without an accepted GPS position",
            |p| p.dead_reckoning_timeout_s * 1e6,
            |p, v| p.dead_reckoning_timeout_s = v * 1e-6,
        ),
    ];
}
