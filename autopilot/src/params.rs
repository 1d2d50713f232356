//! The autopilot's typed parameters, loaded once and validated once: defaults here, overridden
//! by the `[autopilot]` table of the vehicle file. Units are in the doc comments; gains are
//! normalised by mass and inertia (1/s, 1/s^2), so the defaults fit every stock airframe.

use serde::{Deserialize, Serialize};

use crate::control::ControllerKind;
use crate::estimation::eskf::EskfParams;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlParams {
    /// `cascade` (seed 1) or `se3` (seed 2).
    pub controller: ControllerKind,
    /// Largest tilt the position loop may ask for, degrees.
    pub max_tilt_deg: f64,
    /// Collective thrust ceiling as a multiple of the weight (also capped by the rotors).
    pub max_thrust_to_weight: f64,
    /// Collective thrust floor in flight as a multiple of the weight.
    pub min_thrust_to_weight: f64,
    /// Per-rotor idle thrust while armed, fraction of the rotor's maximum.
    pub idle_thrust_fraction: f64,
    /// Actuator-state feedback gain of the mixer's lag compensation (0 = off).
    pub actuator_lead_gain: f64,
    /// Horizontal speed limit of the position loop, m/s (PX4 MPC_XY_VEL_MAX).
    pub max_speed_xy_mps: f64,
    /// m/s (PX4 MPC_Z_VEL_MAX_UP).
    pub max_climb_mps: f64,
    /// m/s (PX4 MPC_Z_VEL_MAX_DN).
    pub max_descent_mps: f64,
    /// deg/s.
    pub max_rate_roll_pitch_dps: f64,
    /// deg/s.
    pub max_rate_yaw_dps: f64,

    // Cascade (seed 1): position P (1/s), velocity PID (1/s, 1/s^2, -), attitude P (1/s),
    // rate PID (1/s, 1/s^2, -), each [x/roll, y/pitch, z/yaw].
    pub pos_p: [f64; 3],
    pub vel_p: [f64; 3],
    pub vel_i: [f64; 3],
    pub vel_d: [f64; 3],
    pub att_p: [f64; 3],
    pub rate_p: [f64; 3],
    pub rate_i: [f64; 3],
    pub rate_d: [f64; 3],

    // SE(3) (seed 2, Table I form): K_p (1/s^2), K_d (1/s), K_i (1/s^3, our addition),
    // K_R (1/s^2), K_w (1/s).
    pub se3_kp: [f64; 3],
    pub se3_kd: [f64; 3],
    pub se3_ki: [f64; 3],
    pub se3_kr: [f64; 3],
    pub se3_kw: [f64; 3],
}

impl Default for ControlParams {
    fn default() -> Self {
        Self {
            controller: ControllerKind::Cascade,
            max_tilt_deg: 35.0,
            max_thrust_to_weight: 3.0,
            min_thrust_to_weight: 0.1,
            idle_thrust_fraction: 0.01,
            actuator_lead_gain: 3.0,
            max_speed_xy_mps: 8.0,
            max_climb_mps: 3.0,
            max_descent_mps: 1.5,
            max_rate_roll_pitch_dps: 220.0,
            max_rate_yaw_dps: 120.0,
            pos_p: [1.2, 1.2, 1.4],
            vel_p: [4.0, 4.0, 5.0],
            vel_i: [2.5, 2.5, 2.5],
            vel_d: [0.0, 0.0, 0.0],
            att_p: [8.0, 8.0, 4.0],
            rate_p: [25.0, 25.0, 12.0],
            rate_i: [5.0, 5.0, 2.0],
            rate_d: [0.0, 0.0, 0.0],
            se3_kp: [4.8, 4.8, 7.0],
            se3_kd: [4.0, 4.0, 5.0],
            se3_ki: [2.5, 2.5, 2.5],
            se3_kr: [150.0, 150.0, 30.0],
            se3_kw: [22.0, 22.0, 10.0],
        }
    }
}

/// Where the controllers' state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateSourceKind {
    /// The error-state EKF on the simulated sensors (the default).
    #[default]
    Eskf,
    /// Debug only: the simulator's ground truth (HIL_STATE_QUATERNION). Flights on truth say so
    /// in their summary (`"estimator": "truth"`).
    Truth,
}

impl std::str::FromStr for StateSourceKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "eskf" => Ok(Self::Eskf),
            "truth" => Ok(Self::Truth),
            _ => Err(format!(
                "state source must be `eskf` or `truth` (debug), got {s:?}"
            )),
        }
    }
}

impl StateSourceKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::Eskf => "eskf",
            Self::Truth => "truth",
        }
    }
}

/// Everything of the `[autopilot]` table.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutopilotParams {
    /// `eskf` (default) or `truth` (debug).
    pub state_source: StateSourceKind,
    pub control: ControlParams,
    pub eskf: EskfParams,
}

impl AutopilotParams {
    /// Checks every value; the error is `(field, message)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let c = &self.control;
        let range = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err((
                    format!("autopilot.{name}"),
                    format!("must be within {lo}..{hi}, got {v}"),
                ))
            }
        };
        range("max_tilt_deg", c.max_tilt_deg, 5.0, 80.0)?;
        range("max_thrust_to_weight", c.max_thrust_to_weight, 1.05, 10.0)?;
        range("min_thrust_to_weight", c.min_thrust_to_weight, 0.0, 0.9)?;
        range("idle_thrust_fraction", c.idle_thrust_fraction, 0.0, 0.3)?;
        range("actuator_lead_gain", c.actuator_lead_gain, 0.0, 20.0)?;
        range("max_speed_xy_mps", c.max_speed_xy_mps, 0.1, 100.0)?;
        range("max_climb_mps", c.max_climb_mps, 0.1, 20.0)?;
        range("max_descent_mps", c.max_descent_mps, 0.1, 20.0)?;
        range(
            "max_rate_roll_pitch_dps",
            c.max_rate_roll_pitch_dps,
            10.0,
            2000.0,
        )?;
        range("max_rate_yaw_dps", c.max_rate_yaw_dps, 10.0, 2000.0)?;
        for (name, v) in [
            ("pos_p", c.pos_p),
            ("vel_p", c.vel_p),
            ("vel_i", c.vel_i),
            ("vel_d", c.vel_d),
            ("att_p", c.att_p),
            ("rate_p", c.rate_p),
            ("rate_i", c.rate_i),
            ("rate_d", c.rate_d),
            ("se3_kp", c.se3_kp),
            ("se3_kd", c.se3_kd),
            ("se3_ki", c.se3_ki),
            ("se3_kr", c.se3_kr),
            ("se3_kw", c.se3_kw),
        ] {
            for (i, g) in v.iter().enumerate() {
                range(&format!("{name}[{i}]"), *g, 0.0, 1e5)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::airframe::VehicleDoc;

    #[test]
    fn defaults_validate_and_vehicle_overrides_apply() {
        AutopilotParams::default().validate().unwrap();
        let doc = VehicleDoc::load("qball-x4").unwrap();
        let p: AutopilotParams = doc.section("autopilot").unwrap();
        assert_eq!(p.control.max_thrust_to_weight, 2.0);
        assert_eq!(p.control.vel_p, ControlParams::default().vel_p);
    }

    #[test]
    fn unknown_and_out_of_range_fields_are_named() {
        let text = include_str!("../../link/vehicles/x500.toml").to_string()
            + "\n[autopilot.control]\nmax_tilt = 3\n";
        let doc = VehicleDoc::parse("v.toml", &text, false).unwrap();
        let e = doc
            .section::<AutopilotParams>("autopilot")
            .unwrap_err()
            .to_string();
        assert!(e.contains("max_tilt") && e.contains("v.toml"), "{e}");
        let p = AutopilotParams {
            control: ControlParams {
                max_tilt_deg: 90.0,
                ..ControlParams::default()
            },
            ..AutopilotParams::default()
        };
        assert_eq!(p.validate().unwrap_err().0, "autopilot.max_tilt_deg");
    }
}
