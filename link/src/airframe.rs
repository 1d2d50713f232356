//! The vehicle description both processes load: geometry, mass properties, rotor model and the
//! motor order on the wire.
//!
//! # Motor order and spin directions (HIL_ACTUATOR_CONTROLS `controls[0..4]`)
//!
//! PX4's order for its quadrotor geometries, so a PX4-compatible simulator can sit on the other
//! end. Positions in the FRD body frame, spin seen from above:
//!
//! | index | `x` frame       | `+` frame (Qball-X4) | spin |
//! |-------|-----------------|----------------------|------|
//! | 0     | front right     | right                | CCW  |
//! | 1     | rear left       | left                 | CCW  |
//! | 2     | front left      | front                | CW   |
//! | 3     | rear right      | rear                 | CW   |
//!
//! Seed 1 says the Qball-X4's front and rear rotors turn clockwise and left and right
//! counter-clockwise, which is the `+` column. A rotor turning CCW (seen from above) pushes the
//! body the other way: a positive (clockwise from above, +z in FRD) yaw moment.
//!
//! # File format
//! A TOML or JSON document with `name`, `description`, an `[airframe]` table (this module) and
//! optional `[simulator]` and `[autopilot]` tables that each process parses for itself with
//! [`VehicleDoc::section`]. The three stock vehicles are embedded, so `--vehicle x500` needs no
//! file; anything else is read as a path.

use nalgebra::{Matrix4, Vector3, Vector4};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::validate::positive;

/// Number of rotors of every supported airframe.
pub const MOTOR_COUNT: usize = 4;

/// Arrangement of the four arms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrameType {
    /// Arms along the body axes (Qball-X4).
    Plus,
    /// Arms at 45 degrees to the body axes.
    X,
}

/// Rotor spin direction seen from above.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spin {
    Ccw,
    Cw,
}

impl Spin {
    /// Sign of the reaction yaw moment on the body (FRD z) per unit of rotor drag torque.
    pub fn yaw_sign(self) -> f64 {
        match self {
            Spin::Ccw => 1.0,
            Spin::Cw => -1.0,
        }
    }
}

/// Per-rotor actuator model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum RotorModel {
    /// Seed 1, eq. 1 and 10: thrust `F = K w/(s+w) u`, yaw torque `tau = K_y u`.
    FirstOrder {
        /// K, newtons of thrust per unit command.
        gain_n: f64,
        /// w, actuator bandwidth in rad/s.
        bandwidth_radps: f64,
        /// K_y, newton-metres of yaw torque per unit command.
        yaw_gain_nm: f64,
    },
    /// Rotor speed `w = u w_max` reached through a first-order motor lag; thrust `k w^2`,
    /// drag torque `k_m w^2` (rotorpy, PX4 Gazebo).
    RotorSpeed {
        thrust_coefficient_n_per_radps2: f64,
        torque_coefficient_nm_per_radps2: f64,
        max_speed_radps: f64,
        time_constant_up_s: f64,
        time_constant_down_s: f64,
    },
}

/// Geometry and mass properties shared by the simulator (to fly it) and the autopilot (to mix).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Airframe {
    pub frame: FrameType,
    pub mass_kg: f64,
    /// Principal moments of inertia about the FRD body axes, kg m^2.
    pub inertia_kgm2: [f64; 3],
    /// Distance from the centre of mass to each rotor hub, m.
    pub arm_length_m: f64,
    /// Radius of the sphere around the centre of mass that holds the whole vehicle (frame,
    /// propeller discs, guard or cage), m: what the simulator checks against a world's blocks
    /// and walls. At least the arm length. Files written before it existed get
    /// [`BODY_RADIUS_PER_ARM`] arm lengths ([`Airframe::collision_radius_m`]).
    #[serde(default = "Option::default", skip_serializing_if = "Option::is_none")]
    pub body_radius_m: Option<f64>,
    pub rotor: RotorModel,
}

/// The body radius of a vehicle file without `body_radius_m`, in arm lengths: the hub plus a
/// propeller of 0.65 arm lengths (the stock vehicles' propellers are 0.52 (x500, 10-inch on a
/// 0.246 m arm), 0.55 (CrazyFlie, 47 mm on 0.043 m) and 0.64 (Qball-X4, 10-inch on 0.2 m) arm
/// lengths in radius).
pub const BODY_RADIUS_PER_ARM: f64 = 1.65;

/// One rotor's place on the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor {
    /// Hub position in the FRD body frame, m.
    pub position_frd_m: Vector3<f64>,
    pub spin: Spin,
}

impl Airframe {
    /// Rotor positions and spins in wire order (see the module docs).
    pub fn motors(&self) -> [Motor; MOTOR_COUNT] {
        let l = self.arm_length_m;
        let (p, s) = match self.frame {
            FrameType::X => {
                let d = l * std::f64::consts::FRAC_1_SQRT_2;
                (
                    [(d, d), (-d, -d), (d, -d), (-d, d)],
                    [Spin::Ccw, Spin::Ccw, Spin::Cw, Spin::Cw],
                )
            }
            FrameType::Plus => (
                [(0.0, l), (0.0, -l), (l, 0.0), (-l, 0.0)],
                [Spin::Ccw, Spin::Ccw, Spin::Cw, Spin::Cw],
            ),
        };
        std::array::from_fn(|i| Motor {
            position_frd_m: Vector3::new(p[i].0, p[i].1, 0.0),
            spin: s[i],
        })
    }

    /// Steady-state thrust of one rotor at command `u` (0..1), N.
    pub fn thrust_at_command(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        match self.rotor {
            RotorModel::FirstOrder { gain_n, .. } => gain_n * u,
            RotorModel::RotorSpeed {
                thrust_coefficient_n_per_radps2: k,
                max_speed_radps: w,
                ..
            } => k * (u * w).powi(2),
        }
    }

    /// Command (0..1) whose steady-state thrust is `thrust_n`; the inverse of
    /// [`Self::thrust_at_command`], clamped to the actuator range.
    pub fn command_for_thrust(&self, thrust_n: f64) -> f64 {
        let t = thrust_n.max(0.0);
        let u = match self.rotor {
            RotorModel::FirstOrder { gain_n, .. } => t / gain_n,
            RotorModel::RotorSpeed {
                thrust_coefficient_n_per_radps2: k,
                max_speed_radps: w,
                ..
            } => (t / k).sqrt() / w,
        };
        u.clamp(0.0, 1.0)
    }

    /// Largest thrust one rotor can make, N.
    pub fn max_thrust_per_rotor_n(&self) -> f64 {
        self.thrust_at_command(1.0)
    }

    /// Rotor drag (yaw) torque per newton of thrust in steady state, m.
    pub fn yaw_moment_per_thrust_m(&self) -> f64 {
        match self.rotor {
            RotorModel::FirstOrder {
                gain_n,
                yaw_gain_nm,
                ..
            } => yaw_gain_nm / gain_n,
            RotorModel::RotorSpeed {
                thrust_coefficient_n_per_radps2: k,
                torque_coefficient_nm_per_radps2: km,
                ..
            } => km / k,
        }
    }

    /// Effectiveness matrix: `[roll, pitch, yaw torque (N m, FRD); collective thrust (N)] = B *
    /// per-rotor thrusts (N)`, in wire order.
    pub fn effectiveness(&self) -> Matrix4<f64> {
        let kappa = self.yaw_moment_per_thrust_m();
        let mut b = Matrix4::zeros();
        for (i, m) in self.motors().iter().enumerate() {
            // Torque of a thrust (0, 0, -T) at r: r x F = (-r_y T, r_x T, 0).
            b[(0, i)] = -m.position_frd_m.y;
            b[(1, i)] = m.position_frd_m.x;
            b[(2, i)] = m.spin.yaw_sign() * kappa;
            b[(3, i)] = 1.0;
        }
        b
    }

    /// Per-rotor thrusts for a wrench, ignoring limits: `B^-1 [tau; T]`.
    pub fn allocate_unbounded(&self, torque_frd_nm: &Vector3<f64>, thrust_n: f64) -> Vector4<f64> {
        let inv = self
            .effectiveness()
            .try_inverse()
            .expect("validated airframes have an invertible effectiveness matrix");
        inv * Vector4::new(torque_frd_nm.x, torque_frd_nm.y, torque_frd_nm.z, thrust_n)
    }

    /// The body radius the simulator checks against a world, m: the file's `body_radius_m`,
    /// else [`BODY_RADIUS_PER_ARM`] arm lengths.
    pub fn collision_radius_m(&self) -> f64 {
        self.body_radius_m
            .unwrap_or(BODY_RADIUS_PER_ARM * self.arm_length_m)
    }

    pub fn weight_n(&self) -> f64 {
        self.mass_kg * crate::GRAVITY_MPS2
    }

    /// Checks every field is physical; the error names the field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        positive("airframe.mass_kg", self.mass_kg)?;
        for (i, j) in self.inertia_kgm2.iter().enumerate() {
            positive(format_args!("airframe.inertia_kgm2[{i}]"), *j)?;
        }
        positive("airframe.arm_length_m", self.arm_length_m)?;
        if let Some(r) = self.body_radius_m {
            positive("airframe.body_radius_m", r)?;
            if r < self.arm_length_m {
                return Err((
                    "airframe.body_radius_m".into(),
                    format!(
                        "{r} m is less than the arm length ({} m): the body must hold the rotors",
                        self.arm_length_m
                    ),
                ));
            }
        }
        match self.rotor {
            RotorModel::FirstOrder {
                gain_n,
                bandwidth_radps,
                yaw_gain_nm,
            } => {
                positive("airframe.rotor.gain_n", gain_n)?;
                positive("airframe.rotor.bandwidth_radps", bandwidth_radps)?;
                positive("airframe.rotor.yaw_gain_nm", yaw_gain_nm)?;
            }
            RotorModel::RotorSpeed {
                thrust_coefficient_n_per_radps2,
                torque_coefficient_nm_per_radps2,
                max_speed_radps,
                time_constant_up_s,
                time_constant_down_s,
            } => {
                positive(
                    "airframe.rotor.thrust_coefficient_n_per_radps2",
                    thrust_coefficient_n_per_radps2,
                )?;
                positive(
                    "airframe.rotor.torque_coefficient_nm_per_radps2",
                    torque_coefficient_nm_per_radps2,
                )?;
                positive("airframe.rotor.max_speed_radps", max_speed_radps)?;
                positive("airframe.rotor.time_constant_up_s", time_constant_up_s)?;
                positive("airframe.rotor.time_constant_down_s", time_constant_down_s)?;
            }
        }
        let per_rotor = self.max_thrust_per_rotor_n();
        let max_total = MOTOR_COUNT as f64 * per_rotor;
        if max_total < 1.2 * self.weight_n() {
            let (field, lever) = match self.rotor {
                RotorModel::FirstOrder { .. } => ("airframe.rotor.gain_n", "gain_n"),
                RotorModel::RotorSpeed { .. } => (
                    "airframe.rotor",
                    "thrust_coefficient_n_per_radps2 or max_speed_radps",
                ),
            };
            return Err((
                field.into(),
                format!(
                    "the four rotors make {} N at full command ({} N each), but hovering needs \
                     {} N (the weight: {} kg x {} m/s^2) and control at least 1.2 x that, {} N: \
                     the vehicle cannot fly; raise {lever} or lower mass_kg",
                    sig(max_total),
                    sig(per_rotor),
                    sig(self.weight_n()),
                    sig(self.mass_kg),
                    crate::GRAVITY_MPS2,
                    sig(1.2 * self.weight_n()),
                ),
            ));
        }
        Ok(())
    }
}

/// Error loading a vehicle file; every variant names the file, and field errors the field.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    #[error("vehicle {source_name}: cannot read the file: {message}")]
    Read {
        source_name: String,
        message: String,
    },
    #[error("vehicle {source_name}: not valid {format}: {message}")]
    Syntax {
        source_name: String,
        format: &'static str,
        message: String,
    },
    #[error("vehicle {source_name}: field `{field}`: {message}")]
    Field {
        source_name: String,
        field: String,
        message: String,
    },
}

/// The stock vehicles, compiled in.
pub const EMBEDDED_VEHICLES: [(&str, &str); 4] = [
    ("x500", include_str!("../vehicles/x500.toml")),
    ("qball-x4", include_str!("../vehicles/qball-x4.toml")),
    ("crazyflie", include_str!("../vehicles/crazyflie.toml")),
    (
        "jmavsim-quad",
        include_str!("../vehicles/jmavsim-quad.toml"),
    ),
];

/// The vehicle used when none is named.
pub const DEFAULT_VEHICLE: &str = "x500";

/// A loaded, validated vehicle file.
#[derive(Debug, Clone)]
pub struct VehicleDoc {
    pub name: String,
    pub description: String,
    /// Where it came from: `embedded:NAME` or the file path.
    pub source_name: String,
    pub airframe: Airframe,
    doc: serde_json::Map<String, serde_json::Value>,
}

/// `camera`: the stereo camera's intrinsics and mounting ([`crate::vision::StereoCamera`]),
/// which both processes read.
const TOP_LEVEL_KEYS: [&str; 6] = [
    "name",
    "description",
    "airframe",
    "camera",
    "simulator",
    "autopilot",
];

impl VehicleDoc {
    /// Loads a stock vehicle by name, or a `.toml` / `.json` file by path.
    pub fn load(spec: &str) -> Result<Self, VehicleError> {
        if let Some((_, text)) = EMBEDDED_VEHICLES.iter().find(|(n, _)| *n == spec) {
            return Self::parse(&format!("embedded:{spec}"), text, false);
        }
        let text = std::fs::read_to_string(spec).map_err(|e| VehicleError::Read {
            source_name: spec.to_string(),
            message: format!(
                "{e} (stock vehicles: {})",
                EMBEDDED_VEHICLES.map(|(n, _)| n).join(", ")
            ),
        })?;
        Self::parse(spec, &text, spec.ends_with(".json"))
    }

    /// Parses a vehicle document from text.
    pub fn parse(source_name: &str, text: &str, json: bool) -> Result<Self, VehicleError> {
        let value: serde_json::Value = if json {
            serde_json::from_str(text).map_err(|e| VehicleError::Syntax {
                source_name: source_name.into(),
                format: "JSON",
                message: e.to_string(),
            })?
        } else {
            toml::from_str(text).map_err(|e| VehicleError::Syntax {
                source_name: source_name.into(),
                format: "TOML",
                message: e.to_string(),
            })?
        };
        let field_err = |field: &str, message: String| VehicleError::Field {
            source_name: source_name.into(),
            field: field.into(),
            message,
        };
        let serde_json::Value::Object(doc) = value else {
            return Err(field_err("(top level)", "must be a table/object".into()));
        };
        for key in doc.keys() {
            if !TOP_LEVEL_KEYS.contains(&key.as_str()) {
                return Err(field_err(
                    key,
                    format!(
                        "unknown section; expected one of {}",
                        TOP_LEVEL_KEYS.join(", ")
                    ),
                ));
            }
        }
        let name = match doc.get("name") {
            Some(serde_json::Value::String(s)) if !s.is_empty() => s.clone(),
            _ => return Err(field_err("name", "a non-empty string is required".into())),
        };
        let description = doc
            .get("description")
            .and_then(|d| d.as_str())
            .unwrap_or_default()
            .to_string();
        let airframe_value = doc
            .get("airframe")
            .cloned()
            .ok_or_else(|| field_err("airframe", "the [airframe] table is required".into()))?;
        // TOML's `nan` arrives as null in the JSON value: for the optional body radius that
        // would read as "not given" instead of a bad value.
        if airframe_value.get("body_radius_m") == Some(&serde_json::Value::Null) {
            return Err(field_err(
                "airframe.body_radius_m",
                "must be a finite number, positive (not NaN or null)".into(),
            ));
        }
        let airframe: Airframe = deserialize_at(source_name, "airframe", airframe_value)?;
        airframe
            .validate()
            .map_err(|(field, message)| field_err(&field, message))?;
        Ok(Self {
            name,
            description,
            source_name: source_name.into(),
            airframe,
            doc,
        })
    }

    /// Deserializes an optional section (`simulator`, `autopilot`) into a process's own typed
    /// parameters; a missing section gives the defaults, an unknown or mistyped field an error
    /// that names it.
    pub fn section<T: DeserializeOwned + Default>(&self, key: &str) -> Result<T, VehicleError> {
        match self.doc.get(key) {
            None => Ok(T::default()),
            Some(v) => deserialize_at(&self.source_name, key, v.clone()),
        }
    }

    /// A [`VehicleError::Field`] for this file, for a process validating its own section.
    pub fn field_error(&self, field: &str, message: impl Into<String>) -> VehicleError {
        VehicleError::Field {
            source_name: self.source_name.clone(),
            field: field.into(),
            message: message.into(),
        }
    }
}

/// A value with 4 significant digits, in scientific notation when very small or large (a
/// thrust of 4e-6 N is not "0.000 N").
fn sig(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-3..1e6).contains(&v.abs()) {
        format!("{v:.3e}")
    } else {
        let digits = if v == 0.0 {
            0
        } else {
            (3 - v.abs().log10().floor() as i32).max(0) as usize
        };
        format!("{v:.digits$}")
    }
}

fn deserialize_at<T: DeserializeOwned>(
    source_name: &str,
    prefix: &str,
    value: serde_json::Value,
) -> Result<T, VehicleError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        VehicleError::Field {
            source_name: source_name.into(),
            field: if path == "." {
                prefix.to_string()
            } else {
                format!("{prefix}.{path}")
            },
            message: {
                let inner = e.into_inner().to_string();
                // TOML's `nan` and `inf` (and JSON's null) arrive as null: say what is wrong
                // with the value, not serde's "invalid type: null, expected f64".
                if inner.starts_with("invalid type: null") {
                    "must be a finite number (NaN, infinities and null are not accepted)"
                        .to_string()
                } else {
                    inner
                }
            },
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stock(name: &str) -> Airframe {
        VehicleDoc::load(name).unwrap().airframe
    }

    #[test]
    fn every_stock_vehicle_loads_and_validates() {
        for (name, text) in EMBEDDED_VEHICLES {
            let v = VehicleDoc::load(name).unwrap();
            assert_eq!(v.name, name);
            // Each gives its stereo camera, valid.
            assert!(text.contains("\n[camera]\n"), "{name}");
            let c: crate::vision::StereoCamera = v.section("camera").unwrap();
            c.validate().unwrap();
        }
        // The crazyflie's looks forward (seed 2's course camera: the defaults, tracking from
        // 0.5 m instead of 1 m), the others' down.
        let camera = |name| -> crate::vision::StereoCamera {
            VehicleDoc::load(name).unwrap().section("camera").unwrap()
        };
        assert_eq!(
            camera("crazyflie"),
            crate::vision::StereoCamera {
                min_range_m: 0.5,
                ..crate::vision::StereoCamera::default()
            }
        );
        for name in ["x500", "qball-x4"] {
            let c = camera(name);
            assert_eq!(
                (c.pitch_down_deg, c.min_range_m, c.max_range_m),
                (90.0, 0.3, 30.0)
            );
            assert!(c.position_frd_m[2] > 0.0, "{name}: below the centre");
        }
        // An unknown camera field is named.
        let text = include_str!("../vehicles/x500.toml").replace("focal_px", "focal_length_px");
        let e = VehicleDoc::parse("c.toml", &text, false)
            .unwrap()
            .section::<crate::vision::StereoCamera>("camera")
            .unwrap_err()
            .to_string();
        assert!(e.contains("camera.focal_length_px"), "{e}");
    }

    /// Pins the wire order and spin directions: changing them breaks compatibility with PX4
    /// simulators and with the simulator binary of another version.
    #[test]
    fn motor_order_and_spin_are_px4s() {
        let x = stock("x500").motors();
        let sign = |v: f64| v.signum() as i32;
        let quadrant: Vec<(i32, i32, Spin)> = x
            .iter()
            .map(|m| (sign(m.position_frd_m.x), sign(m.position_frd_m.y), m.spin))
            .collect();
        assert_eq!(
            quadrant,
            vec![
                (1, 1, Spin::Ccw),
                (-1, -1, Spin::Ccw),
                (1, -1, Spin::Cw),
                (-1, 1, Spin::Cw)
            ]
        );
        let plus = stock("qball-x4").motors();
        // Seed 1: front and rear clockwise, left and right counter-clockwise.
        assert!(plus[0].position_frd_m.y > 0.0 && plus[0].spin == Spin::Ccw); // right
        assert!(plus[1].position_frd_m.y < 0.0 && plus[1].spin == Spin::Ccw); // left
        assert!(plus[2].position_frd_m.x > 0.0 && plus[2].spin == Spin::Cw); // front
        assert!(plus[3].position_frd_m.x < 0.0 && plus[3].spin == Spin::Cw); // rear
    }

    #[test]
    fn more_thrust_on_the_right_rolls_left_and_more_in_front_pitches_up() {
        let b = stock("x500").effectiveness();
        // Motor 0 is front right.
        assert!(
            b[(0, 0)] < 0.0,
            "right motor must give negative roll torque"
        );
        assert!(
            b[(1, 0)] > 0.0,
            "front motor must give positive (nose-up) pitch torque"
        );
        assert!(
            b[(2, 0)] > 0.0,
            "a CCW rotor must give a positive yaw torque"
        );
    }

    #[test]
    fn command_and_thrust_are_inverse() {
        for name in ["x500", "qball-x4", "crazyflie"] {
            let a = stock(name);
            for u in [0.0, 0.1, 0.37, 0.8, 1.0] {
                let t = a.thrust_at_command(u);
                assert!((a.command_for_thrust(t) - u).abs() < 1e-12, "{name} {u}");
            }
        }
    }

    #[test]
    fn allocation_reproduces_the_wrench() {
        let a = stock("crazyflie");
        let tau = Vector3::new(1e-4, -2e-4, 3e-6);
        let t = a.allocate_unbounded(&tau, 0.3);
        let w = a.effectiveness() * t;
        assert!((w - Vector4::new(tau.x, tau.y, tau.z, 0.3)).norm() < 1e-12);
    }

    #[test]
    fn bad_files_name_the_file_and_field() {
        let text = include_str!("../vehicles/x500.toml").replace("mass_kg = 2.064", "mass_kg = -1");
        let e = VehicleDoc::parse("my.toml", &text, false)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("my.toml") && e.contains("airframe.mass_kg"),
            "{e}"
        );

        let text = include_str!("../vehicles/x500.toml").replace("arm_length_m", "arm_lenght_m");
        let e = VehicleDoc::parse("my.toml", &text, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("arm_lenght_m"), "{e}");

        let text = include_str!("../vehicles/x500.toml")
            .replace("model = \"rotor_speed\"", "model = \"jet\"");
        let e = VehicleDoc::parse("my.toml", &text, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("airframe.rotor") && e.contains("jet"), "{e}");

        let e = VehicleDoc::parse("my.toml", "name = \"a\"\n[airframe\n", false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("my.toml") && e.contains("TOML"), "{e}");

        let e = VehicleDoc::load("/nonexistent/v.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/nonexistent/v.toml") && e.contains("x500"),
            "{e}"
        );

        let text = include_str!("../vehicles/x500.toml")
            .replace("max_speed_radps = 1000.0", "max_speed_radps = 100.0");
        let e = VehicleDoc::parse("weak.toml", &text, false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot fly"), "{e}");
    }

    /// Issue 18: `mass_kg = nan` said "invalid type: null, expected f64", and a vehicle that
    /// cannot lift itself "at most 0.000 N".
    #[test]
    fn a_nan_field_and_an_underpowered_vehicle_are_explained() {
        for bad in ["nan", "inf", "-inf"] {
            let text = include_str!("../vehicles/x500.toml")
                .replace("mass_kg = 2.064", &format!("mass_kg = {bad}"));
            let e = VehicleDoc::parse("n.toml", &text, false)
                .unwrap_err()
                .to_string();
            assert_eq!(
                e,
                "vehicle n.toml: field `airframe.mass_kg`: must be a finite number (NaN, infinities and null are not accepted)",
                "{bad}"
            );
        }
        // A rotor a million times too weak: the numbers are shown, not rounded to zero.
        let text = include_str!("../vehicles/x500.toml").replace(
            "thrust_coefficient_n_per_radps2 = 8.54858e-6",
            "thrust_coefficient_n_per_radps2 = 8.54858e-12",
        );
        let e = VehicleDoc::parse("weak.toml", &text, false)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("the four rotors make 3.419e-5 N at full command (8.549e-6 N each)")
                && e.contains("hovering needs 20.24 N (the weight: 2.064 kg")
                && e.contains("at least 1.2 x that, 24.29 N")
                && e.contains("raise thrust_coefficient_n_per_radps2 or max_speed_radps"),
            "{e}"
        );
        assert!(!e.contains("0.000"), "{e}");
        let text =
            include_str!("../vehicles/qball-x4.toml").replace("gain_n = 120.0", "gain_n = 4.0");
        let e = VehicleDoc::parse("q.toml", &text, false)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("field `airframe.rotor.gain_n`") && e.contains("make 16.00 N"),
            "{e}"
        );
    }

    #[test]
    fn body_radius_is_read_checked_and_defaulted_for_older_files() {
        // The stock files give theirs (rotor hubs plus propellers, or the cage).
        assert_eq!(stock("x500").collision_radius_m(), 0.37);
        assert_eq!(stock("qball-x4").collision_radius_m(), 0.35);
        assert_eq!(stock("crazyflie").collision_radius_m(), 0.1);
        for name in ["x500", "qball-x4", "crazyflie"] {
            let a = stock(name);
            assert!(a.collision_radius_m() > a.arm_length_m, "{name}");
        }
        // A file from before the field existed: BODY_RADIUS_PER_ARM arm lengths.
        let text = include_str!("../vehicles/x500.toml").replace("body_radius_m = 0.37", "");
        let old = VehicleDoc::parse("old.toml", &text, false)
            .unwrap()
            .airframe;
        assert_eq!(old.body_radius_m, None);
        assert!((old.collision_radius_m() - 1.65 * 0.246).abs() < 1e-12);
        // Refused: not positive, not finite, smaller than the arm.
        for (bad, why) in [
            ("-0.1", "positive"),
            ("0.0", "positive"),
            ("nan", "positive"),
            ("0.2", "less than the arm length"),
        ] {
            let text = include_str!("../vehicles/x500.toml")
                .replace("body_radius_m = 0.37", &format!("body_radius_m = {bad}"));
            let e = VehicleDoc::parse("r.toml", &text, false)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("r.toml") && e.contains("airframe.body_radius_m") && e.contains(why),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn json_vehicle_files_load_too() {
        let v: serde_json::Value =
            toml::from_str(include_str!("../vehicles/crazyflie.toml")).unwrap();
        let doc = VehicleDoc::parse("cf.json", &v.to_string(), true).unwrap();
        assert_eq!(doc.airframe, stock("crazyflie"));
    }
}
