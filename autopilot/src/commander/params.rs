//! Parameters a ground station may read and set (PARAM_* protocol), with PX4's names where a
//! PX4 parameter means the same thing. All are REAL32 on the wire. The table's order is the
//! stable `param_index`.

use std::collections::BTreeMap;

/// One parameter's definition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    pub name: &'static str,
    pub default: f32,
    pub min: f32,
    pub max: f32,
    /// Whole numbers only (an enum or a count).
    pub integer: bool,
    pub description: &'static str,
}

const fn real(name: &'static str, default: f32, min: f32, max: f32, d: &'static str) -> ParamDef {
    ParamDef {
        name,
        default,
        min,
        max,
        integer: false,
        description: d,
    }
}

const fn int(name: &'static str, default: f32, min: f32, max: f32, d: &'static str) -> ParamDef {
    ParamDef {
        name,
        default,
        min,
        max,
        integer: true,
        description: d,
    }
}

/// Every parameter, in `param_index` order.
pub const PARAMS: &[ParamDef] = &[
    real(
        "MIS_TAKEOFF_ALT",
        2.5,
        0.5,
        100.0,
        "Take-off altitude above home, m",
    ),
    real(
        "MPC_XY_CRUISE",
        5.0,
        0.5,
        12.0,
        "Cruise speed between waypoints, m/s",
    ),
    real("MPC_TKO_SPEED", 1.5, 0.3, 3.0, "Take-off climb speed, m/s"),
    real(
        "MPC_LAND_SPEED",
        0.7,
        0.2,
        2.0,
        "Landing descent speed, m/s",
    ),
    real(
        "MPC_Z_VEL_MAX_UP",
        3.0,
        0.5,
        6.0,
        "Largest climb speed in missions, m/s",
    ),
    real(
        "MPC_Z_VEL_MAX_DN",
        1.5,
        0.5,
        4.0,
        "Largest descent speed in missions, m/s",
    ),
    real(
        "NAV_ACC_RAD",
        1.0,
        0.1,
        50.0,
        "Default waypoint acceptance radius, m",
    ),
    real(
        "RTL_RETURN_ALT",
        15.0,
        2.0,
        150.0,
        "Return altitude above home, m",
    ),
    real(
        "RTL_LAND_DELAY",
        0.0,
        0.0,
        300.0,
        "Hover above home before landing, s",
    ),
    real(
        "COM_DISARM_LAND",
        2.0,
        0.1,
        20.0,
        "Disarm this long after landing, s",
    ),
    real(
        "COM_DISARM_PRFLT",
        10.0,
        0.0,
        60.0,
        "Disarm if no take-off this long after arming, s (0 = never)",
    ),
    real(
        "COM_DL_LOSS_T",
        10.0,
        5.0,
        300.0,
        "Ground-station silence that counts as link loss, s",
    ),
    int(
        "NAV_DLL_ACT",
        0.0,
        0.0,
        3.0,
        "Link-loss action: 0 none, 1 hold, 2 return, 3 land",
    ),
    int(
        "GF_ACTION",
        1.0,
        0.0,
        5.0,
        "Geofence breach action: 0 none, 1 warn, 2 hold, 3 return, 5 land",
    ),
    real(
        "GF_MAX_HOR_DIST",
        0.0,
        0.0,
        10_000.0,
        "Largest distance from home, m (0 = off)",
    ),
    real(
        "GF_MAX_VER_DIST",
        0.0,
        0.0,
        10_000.0,
        "Largest height above home, m (0 = off)",
    ),
    int(
        "MIS_YAW_MODE",
        1.0,
        0.0,
        1.0,
        "Mission yaw: 0 keep heading, 1 face the next waypoint",
    ),
    int(
        "NAV_WP_SWITCH",
        0.0,
        0.0,
        1.0,
        "Waypoint switching (seed 1, III-C): 0 fly-by, 1 fly-over",
    ),
    int(
        "NAV_TRAJ_TYPE",
        1.0,
        0.0,
        2.0,
        "Trajectory: 0 constant velocity, 1 minimum jerk, 2 steps (the setpoint jumps to each waypoint: step-response tuning)",
    ),
];

/// Why a PARAM_SET was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("no parameter named {0:?}")]
    Unknown(String),
    #[error("{name} = {value} is out of range [{min}, {max}]")]
    OutOfRange {
        name: &'static str,
        value: f32,
        min: f32,
        max: f32,
    },
    #[error("{name} must be a whole number (got {value})")]
    NotInteger { name: &'static str, value: f32 },
    #[error("{name} = {value} is not a number")]
    NotFinite { name: &'static str, value: f32 },
}

/// The current values, by index into [`PARAMS`].
#[derive(Debug, Clone, PartialEq)]
pub struct ParamStore {
    values: Vec<f32>,
}

impl Default for ParamStore {
    fn default() -> Self {
        Self {
            values: PARAMS.iter().map(|p| p.default).collect(),
        }
    }
}

/// Stored form: name -> value, so files stay readable and survive reordering.
pub type SavedParams = BTreeMap<String, f32>;

impl ParamStore {
    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    pub fn index_of(name: &str) -> Option<usize> {
        PARAMS.iter().position(|p| p.name == name)
    }

    pub fn def(index: usize) -> Option<&'static ParamDef> {
        PARAMS.get(index)
    }

    pub fn value(&self, index: usize) -> Option<f32> {
        self.values.get(index).copied()
    }

    /// The value of a parameter this module defines (panics on a name not in [`PARAMS`]).
    pub fn get(&self, name: &str) -> f64 {
        let i = Self::index_of(name).unwrap_or_else(|| panic!("parameter {name} is defined"));
        f64::from(self.values[i])
    }

    /// Sets a value after checking it; returns the index.
    pub fn set(&mut self, name: &str, value: f32) -> Result<usize, ParamError> {
        let i = Self::index_of(name).ok_or_else(|| ParamError::Unknown(name.to_string()))?;
        let d = &PARAMS[i];
        if !value.is_finite() {
            return Err(ParamError::NotFinite {
                name: d.name,
                value,
            });
        }
        if value < d.min || value > d.max {
            return Err(ParamError::OutOfRange {
                name: d.name,
                value,
                min: d.min,
                max: d.max,
            });
        }
        if d.integer && value.fract() != 0.0 {
            return Err(ParamError::NotInteger {
                name: d.name,
                value,
            });
        }
        self.values[i] = value;
        Ok(i)
    }

    /// The values that differ from the defaults.
    pub fn saved(&self) -> SavedParams {
        PARAMS
            .iter()
            .zip(&self.values)
            .filter(|(d, v)| d.default.to_bits() != v.to_bits())
            .map(|(d, v)| (d.name.to_string(), *v))
            .collect()
    }

    /// Applies stored values; returns one message per value that could not be applied (an
    /// unknown name from an older version, a value now out of range). The rest still apply.
    pub fn load(&mut self, saved: &SavedParams) -> Vec<String> {
        saved
            .iter()
            .filter_map(|(k, v)| self.set(k, *v).err().map(|e| e.to_string()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_fit_the_wire_and_defaults_are_in_range() {
        for (i, d) in PARAMS.iter().enumerate() {
            assert!(d.name.len() <= 16, "{}", d.name);
            assert!(d.min <= d.default && d.default <= d.max, "{}", d.name);
            assert_eq!(
                ParamStore::index_of(d.name),
                Some(i),
                "duplicate {}",
                d.name
            );
        }
    }

    #[test]
    fn set_checks_range_type_and_name_and_keeps_the_old_value() {
        let mut s = ParamStore::default();
        assert!(s.set("MIS_TAKEOFF_ALT", 5.0).is_ok());
        assert_eq!(s.get("MIS_TAKEOFF_ALT"), 5.0);
        assert!(matches!(
            s.set("MIS_TAKEOFF_ALT", 1000.0),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            s.set("MIS_TAKEOFF_ALT", f32::NAN),
            Err(ParamError::NotFinite { .. })
        ));
        assert!(matches!(
            s.set("GF_ACTION", 1.5),
            Err(ParamError::NotInteger { .. })
        ));
        assert!(matches!(s.set("NOPE", 1.0), Err(ParamError::Unknown(_))));
        assert_eq!(s.get("MIS_TAKEOFF_ALT"), 5.0);
    }

    #[test]
    fn saved_values_load_back_and_bad_ones_are_reported() {
        let mut s = ParamStore::default();
        s.set("MPC_XY_CRUISE", 7.5).unwrap();
        let mut saved = s.saved();
        assert_eq!(saved.len(), 1);
        saved.insert("GONE_PARAM".into(), 1.0);
        let mut t = ParamStore::default();
        let errors = t.load(&saved);
        assert_eq!(errors.len(), 1, "{errors:?}");
        assert_eq!(t.get("MPC_XY_CRUISE"), 7.5);
    }
}
