//! The autopilot's typed parameters, loaded once and validated once: each module's struct
//! (defaults beside it), overridden by the `[autopilot]` table of the vehicle file, and the
//! MAVLink parameter table ([`ParamStore`]) generated from the modules' definitions
//! ([`ControlParams::PARAMS`], [`EskfParams::PARAMS`], [`NavParams::PARAMS`],
//! [`CommanderParams::PARAMS`]): the vehicle file gives a parameter's default, a ground station
//! changes it by PARAM_SET, and the module that uses it gets the new struct.

use std::collections::BTreeMap;

use link::param::{ParamError, ParamKind, ParamMeta, ParamSpec};
use serde::{Deserialize, Serialize};

pub use crate::navigation::planning::route::RouteParams;

pub use crate::commander::params::CommanderParams;
pub use crate::control::params::ControlParams;
pub use crate::estimation::eskf::EskfParams;
pub use crate::navigation::NavParams;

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
    pub nav: NavParams,
    pub commander: CommanderParams,
    /// Planning around obstacles (`[autopilot.planning]`, PLN_*).
    pub planning: RouteParams,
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
        range("xy_thrust_margin", c.xy_thrust_margin, 0.0, 0.5)?;
        range("idle_thrust_fraction", c.idle_thrust_fraction, 0.0, 0.3)?;
        range("actuator_lead_gain", c.actuator_lead_gain, 0.0, 20.0)?;
        range("max_speed_xy_mps", c.max_speed_xy_mps, 0.1, 100.0)?;
        range("max_climb_mps", c.max_climb_mps, 0.1, 20.0)?;
        range("max_descent_mps", c.max_descent_mps, 0.1, 20.0)?;
        range("max_rate_roll_dps", c.max_rate_roll_dps, 10.0, 2000.0)?;
        range("max_rate_pitch_dps", c.max_rate_pitch_dps, 10.0, 2000.0)?;
        range("max_rate_yaw_dps", c.max_rate_yaw_dps, 10.0, 2000.0)?;
        range("drag_z_linear_per_s", c.drag_z_linear_per_s, 0.0, 100.0)?;
        range(
            "drag_z_quadratic_per_m",
            c.drag_z_quadratic_per_m,
            0.0,
            100.0,
        )?;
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
        let spec_error =
            |group: &str, e: ParamError| (format!("autopilot.{group}"), format!("{e}"));
        link::param::validate_specs(NavParams::PARAMS, &self.nav)
            .map_err(|e| spec_error("nav", e))?;
        link::param::validate_specs(CommanderParams::PARAMS, &self.commander)
            .map_err(|e| spec_error("commander", e))?;
        link::param::validate_specs(ControlParams::PARAMS, &self.control)
            .map_err(|e| spec_error("control", e))?;
        link::param::validate_specs(EskfParams::PARAMS, &self.eskf)
            .map_err(|e| spec_error("eskf", e))?;
        link::param::validate_specs(RouteParams::PARAMS, &self.planning)
            .map_err(|e| spec_error("planning", e))?;
        Ok(())
    }

    /// The navigation's parameters with the controller's climb and descent limits (one
    /// definition: MPC_Z_VEL_MAX_UP / _DN are the controller's).
    pub fn nav_params(&self) -> NavParams {
        NavParams {
            max_climb_mps: self.control.max_climb_mps,
            max_descent_mps: self.control.max_descent_mps,
            ..self.nav
        }
    }
}

/// Which module's list a MAVLink parameter comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Group {
    Nav,
    Commander,
    Control,
    Eskf,
    Planning,
}

const GROUPS: [Group; 5] = [
    Group::Nav,
    Group::Commander,
    Group::Control,
    Group::Eskf,
    Group::Planning,
];

impl Group {
    /// The group a ground station files the parameter under.
    fn title(self) -> &'static str {
        match self {
            Self::Nav => "Navigation",
            Self::Commander => "Commander",
            Self::Control => "Control",
            Self::Eskf => "Estimator",
            Self::Planning => "Planning",
        }
    }

    fn len(self) -> usize {
        match self {
            Self::Nav => NavParams::PARAMS.len(),
            Self::Commander => CommanderParams::PARAMS.len(),
            Self::Control => ControlParams::PARAMS.len(),
            Self::Eskf => EskfParams::PARAMS.len(),
            Self::Planning => RouteParams::PARAMS.len(),
        }
    }

    fn meta(self, k: usize) -> &'static ParamMeta {
        match self {
            Self::Nav => &NavParams::PARAMS[k].meta,
            Self::Commander => &CommanderParams::PARAMS[k].meta,
            Self::Control => &ControlParams::PARAMS[k].meta,
            Self::Eskf => &EskfParams::PARAMS[k].meta,
            Self::Planning => &RouteParams::PARAMS[k].meta,
        }
    }

    fn get(self, k: usize, p: &AutopilotParams) -> f64 {
        fn g<T>(s: &[ParamSpec<T>], k: usize, v: &T) -> f64 {
            (s[k].get)(v)
        }
        match self {
            Self::Nav => g(NavParams::PARAMS, k, &p.nav),
            Self::Commander => g(CommanderParams::PARAMS, k, &p.commander),
            Self::Control => g(ControlParams::PARAMS, k, &p.control),
            Self::Eskf => g(EskfParams::PARAMS, k, &p.eskf),
            Self::Planning => g(RouteParams::PARAMS, k, &p.planning),
        }
    }

    fn set(self, k: usize, p: &mut AutopilotParams, v: f64) {
        fn s<T>(s: &[ParamSpec<T>], k: usize, p: &mut T, v: f64) {
            (s[k].set)(p, v)
        }
        match self {
            Self::Nav => s(NavParams::PARAMS, k, &mut p.nav, v),
            Self::Commander => s(CommanderParams::PARAMS, k, &mut p.commander, v),
            Self::Control => s(ControlParams::PARAMS, k, &mut p.control, v),
            Self::Eskf => s(EskfParams::PARAMS, k, &mut p.eskf, v),
            Self::Planning => s(RouteParams::PARAMS, k, &mut p.planning, v),
        }
    }
}

/// The MAVLink parameter table over the typed parameters: every module's list in turn (the
/// stable `param_index`), the values in the typed structs, the vehicle's own values as the
/// defaults (what is saved is what differs from them).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamStore {
    values: AutopilotParams,
    defaults: AutopilotParams,
}

impl Default for ParamStore {
    fn default() -> Self {
        Self::new(AutopilotParams::default())
    }
}

/// Stored form: name -> value, so files stay readable and survive reordering.
pub type SavedParams = BTreeMap<String, f32>;

impl ParamStore {
    /// The table over `params`, which are also the defaults.
    pub fn new(params: AutopilotParams) -> Self {
        Self {
            defaults: params.clone(),
            values: params,
        }
    }

    fn entry(index: usize) -> Option<(Group, usize)> {
        let mut k = index;
        for g in GROUPS {
            if k < g.len() {
                return Some((g, k));
            }
            k -= g.len();
        }
        None
    }

    /// How many parameters the table has.
    pub fn len(&self) -> usize {
        GROUPS.iter().map(|g| g.len()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn index_of(name: &str) -> Option<usize> {
        let mut base = 0;
        for g in GROUPS {
            if let Some(k) = (0..g.len()).find(|&k| g.meta(k).name == name) {
                return Some(base + k);
            }
            base += g.len();
        }
        None
    }

    /// The definition of parameter `index`.
    pub fn def(index: usize) -> Option<&'static ParamMeta> {
        Self::entry(index).map(|(g, k)| g.meta(k))
    }

    /// Its value as sent (REAL32).
    pub fn value(&self, index: usize) -> Option<f32> {
        Self::entry(index).map(|(g, k)| g.get(k, &self.values) as f32)
    }

    /// The value of a parameter by name.
    pub fn get(&self, name: &str) -> Option<f64> {
        let (g, k) = Self::entry(Self::index_of(name)?)?;
        Some(g.get(k, &self.values))
    }

    /// Sets a value after checking it; returns the index.
    pub fn set(&mut self, name: &str, value: f32) -> Result<usize, ParamError> {
        let i = Self::index_of(name).ok_or_else(|| ParamError::Unknown(name.to_string()))?;
        let (g, k) = Self::entry(i).expect("indexed");
        let v = f64::from(value);
        g.meta(k).check(v)?;
        g.set(k, &mut self.values, v);
        Ok(i)
    }

    /// The typed parameters with every change applied.
    pub fn params(&self) -> &AutopilotParams {
        &self.values
    }

    /// The values that differ from the defaults.
    pub fn saved(&self) -> SavedParams {
        (0..self.len())
            .filter_map(|i| {
                let (g, k) = Self::entry(i)?;
                let (v, d) = (g.get(k, &self.values), g.get(k, &self.defaults));
                (v.to_bits() != d.to_bits()).then(|| (g.meta(k).name.to_string(), v as f32))
            })
            .collect()
    }

    /// The table as text: name, value, unit, range, description; `markdown` for a Markdown
    /// table (docs/PARAMETERS.md is this for the stock vehicle), else aligned columns.
    pub fn table(&self, markdown: bool) -> String {
        let rows: Vec<[String; 4]> = (0..self.len())
            .filter_map(|i| {
                let d = Self::def(i)?;
                let v = self.value(i)?;
                let range = match d.kind {
                    ParamKind::Enum(_) | ParamKind::Bool => String::new(),
                    _ => format!("{} .. {}", d.min, d.max),
                };
                Some([d.name.to_string(), format!("{v}"), range, d.help()])
            })
            .collect();
        let mut out = String::new();
        if markdown {
            out.push_str("| Name | Value | Range | Description |\n|---|---|---|---|\n");
            for [n, v, r, h] in &rows {
                out.push_str(&format!(
                    "| `{n}` | {v} | {r} | {} |\n",
                    h.replace('|', "\\|")
                ));
            }
        } else {
            for [n, v, r, h] in &rows {
                out.push_str(&format!("{n:<16} {v:>10}  {r:<16} {h}\n"));
            }
        }
        out
    }

    /// The parameter metadata as PX4 publishes it (`parameters.json`, version 1, what MAVSDK's
    /// ComponentMetadata and QGC's parameter editor read): every parameter as a Float (each is
    /// sent as REAL32), the vehicle's default, its unit, range, group and description;
    /// whole-number kinds with no decimals, enumerations and booleans with their values.
    pub fn metadata_json(&self) -> Vec<u8> {
        let params: Vec<serde_json::Value> = (0..self.len())
            .filter_map(|i| {
                let (g, k) = Self::entry(i)?;
                let d = Self::def(i)?;
                let mut p = serde_json::json!({
                    "name": d.name,
                    "type": "Float",
                    "default": g.get(k, &self.defaults) as f32,
                    "group": g.title(),
                    "category": "Standard",
                    "shortDesc": d.description,
                    "rebootRequired": d.reboot_required,
                });
                let o = p.as_object_mut().expect("an object");
                if !d.unit.is_empty() {
                    o.insert("units".into(), d.unit.into());
                }
                match d.kind {
                    ParamKind::Real => {
                        o.insert("min".into(), d.min.into());
                        o.insert("max".into(), d.max.into());
                    }
                    ParamKind::Integer => {
                        o.insert("min".into(), d.min.into());
                        o.insert("max".into(), d.max.into());
                        o.insert("decimalPlaces".into(), 0.into());
                    }
                    ParamKind::Bool => {
                        o.insert("decimalPlaces".into(), 0.into());
                        o.insert(
                            "values".into(),
                            serde_json::json!([
                                {"value": 0, "description": "Disabled"},
                                {"value": 1, "description": "Enabled"},
                            ]),
                        );
                    }
                    ParamKind::Enum(choices) => {
                        o.insert("decimalPlaces".into(), 0.into());
                        let values: Vec<serde_json::Value> = choices
                            .iter()
                            .map(|(v, m)| serde_json::json!({"value": v, "description": m}))
                            .collect();
                        o.insert("values".into(), values.into());
                    }
                }
                if d.read_only {
                    o.insert("readOnly".into(), true.into());
                }
                Some(p)
            })
            .collect();
        let doc = serde_json::json!({"version": 1, "parameters": params});
        serde_json::to_vec(&doc).expect("metadata serializes")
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
    fn the_table_covers_every_module_with_unique_names_and_in_range_defaults() {
        let store = ParamStore::default();
        let n = store.len();
        assert_eq!(
            n,
            NavParams::PARAMS.len()
                + CommanderParams::PARAMS.len()
                + ControlParams::PARAMS.len()
                + EskfParams::PARAMS.len()
                + RouteParams::PARAMS.len()
        );
        for i in 0..n {
            let d = ParamStore::def(i).unwrap();
            assert!(d.name.len() <= 16, "{}", d.name);
            assert_eq!(
                ParamStore::index_of(d.name),
                Some(i),
                "duplicate {}",
                d.name
            );
            d.check(f64::from(store.value(i).unwrap()))
                .unwrap_or_else(|e| panic!("default of {}: {e}", d.name));
        }
        assert!(ParamStore::def(n).is_none());
        for name in [
            "MPC_Z_VEL_MAX_UP",
            "MPC_XY_P",
            "MC_ROLLRATE_P",
            "EKF2_GPS_P_GATE",
            "GF_ACTION",
        ] {
            assert!(ParamStore::index_of(name).is_some(), "{name}");
        }
    }

    #[test]
    fn set_checks_range_kind_and_name_and_keeps_the_old_value() {
        let mut s = ParamStore::default();
        assert!(s.set("MIS_TAKEOFF_ALT", 5.0).is_ok());
        assert_eq!(s.get("MIS_TAKEOFF_ALT"), Some(5.0));
        assert_eq!(s.params().nav.takeoff_alt_m, 5.0, "the typed struct has it");
        assert!(matches!(
            s.set("MIS_TAKEOFF_ALT", 1000.0),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            s.set("MIS_TAKEOFF_ALT", f32::NAN),
            Err(ParamError::NotFinite { .. })
        ));
        assert!(matches!(
            s.set("GF_ACTION", 4.0),
            Err(ParamError::NotAChoice { .. })
        ));
        assert!(matches!(s.set("NOPE", 1.0), Err(ParamError::Unknown(_))));
        assert_eq!(s.get("MIS_TAKEOFF_ALT"), Some(5.0));
        // An action is typed in the struct, a code on the wire.
        s.set("GF_ACTION", 3.0).unwrap();
        assert_eq!(
            s.params().commander.fence_action,
            crate::vehicle::FailsafeAction::Return
        );
        assert_eq!(s.get("GF_ACTION"), Some(3.0));
    }

    #[test]
    fn saved_values_are_the_changed_ones_and_load_back_with_bad_ones_reported() {
        let mut s = ParamStore::default();
        s.set("MPC_XY_CRUISE", 7.5).unwrap();
        s.set("MC_ROLLRATE_P", 30.0).unwrap();
        let mut saved = s.saved();
        assert_eq!(saved.len(), 2, "{saved:?}");
        saved.insert("GONE_PARAM".into(), 1.0);
        let mut t = ParamStore::default();
        let errors = t.load(&saved);
        assert_eq!(errors.len(), 1, "{errors:?}");
        assert_eq!(t.get("MPC_XY_CRUISE"), Some(7.5));
        assert_eq!(t.params().control.rate_p[0], 30.0);
    }

    #[test]
    fn a_vehicle_files_values_are_the_defaults_a_ground_station_reads() {
        let doc = VehicleDoc::load("qball-x4").unwrap();
        let p: AutopilotParams = doc.section("autopilot").unwrap();
        let s = ParamStore::new(p);
        assert_eq!(s.get("MC_TWR_MAX"), Some(2.0));
        assert!(s.saved().is_empty());
    }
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
