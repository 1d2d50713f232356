//! Parameters as typed definitions (PX4's `module.yaml`, ArduPilot's `@Range`/`@Units`): each
//! module declares, beside its parameter struct, one [`ParamSpec`] per setting a ground station
//! may read and change — the MAVLink name (PX4's where a PX4 parameter means the same thing),
//! unit, range, kind, whether it needs a restart — with the accessors into the struct. The
//! MAVLink parameter table is generated from these lists; no name, range or default is written
//! twice. Values are REAL32 on the wire.

/// What values a parameter takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamKind {
    Real,
    /// Whole numbers (a count).
    Integer,
    /// 0 or 1.
    Bool,
    /// One of these codes, each with what it means.
    Enum(&'static [(i32, &'static str)]),
}

/// A parameter's description, without its accessors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamMeta {
    /// The MAVLink name (at most 16 characters).
    pub name: &'static str,
    /// SI unit of the value as sent ("" for a number without one).
    pub unit: &'static str,
    pub min: f64,
    pub max: f64,
    pub kind: ParamKind,
    /// A change takes effect at the next start only.
    pub reboot_required: bool,
    /// It describes the vehicle and cannot be changed ([`fixed`]).
    pub read_only: bool,
    pub description: &'static str,
}

/// One parameter of a module's parameter struct `T`.
#[derive(Debug)]
pub struct ParamSpec<T> {
    pub meta: ParamMeta,
    /// The value in the struct, as sent.
    pub get: fn(&T) -> f64,
    /// Puts a value (already checked with [`ParamMeta::check`]) into the struct.
    pub set: fn(&mut T, f64),
}

/// A parameter of `kind` that takes effect at once.
#[allow(clippy::too_many_arguments)]
const fn spec<T>(
    name: &'static str,
    unit: &'static str,
    min: f64,
    max: f64,
    kind: ParamKind,
    description: &'static str,
    get: fn(&T) -> f64,
    set: fn(&mut T, f64),
) -> ParamSpec<T> {
    ParamSpec {
        meta: ParamMeta {
            name,
            unit,
            min,
            max,
            kind,
            reboot_required: false,
            read_only: false,
            description,
        },
        get,
        set,
    }
}

/// A whole number that describes the vehicle and cannot be changed (a PX4 parameter ground
/// stations read, such as SYS_AUTOSTART): always `value`; setting it to anything else is
/// refused, to `value` is a no-op.
pub const fn fixed<T>(
    name: &'static str,
    value: f64,
    description: &'static str,
    get: fn(&T) -> f64,
) -> ParamSpec<T> {
    let mut s = spec(
        name,
        "",
        value,
        value,
        ParamKind::Integer,
        description,
        get,
        |_, _| {},
    );
    s.meta.read_only = true;
    s
}

/// A real number in `min..=max`.
pub const fn real<T>(
    name: &'static str,
    unit: &'static str,
    min: f64,
    max: f64,
    description: &'static str,
    get: fn(&T) -> f64,
    set: fn(&mut T, f64),
) -> ParamSpec<T> {
    spec(name, unit, min, max, ParamKind::Real, description, get, set)
}

/// A whole number in `min..=max`.
pub const fn integer<T>(
    name: &'static str,
    min: f64,
    max: f64,
    description: &'static str,
    get: fn(&T) -> f64,
    set: fn(&mut T, f64),
) -> ParamSpec<T> {
    spec(
        name,
        "",
        min,
        max,
        ParamKind::Integer,
        description,
        get,
        set,
    )
}

/// One of `choices` (code, meaning).
pub const fn choice<T>(
    name: &'static str,
    choices: &'static [(i32, &'static str)],
    description: &'static str,
    get: fn(&T) -> f64,
    set: fn(&mut T, f64),
) -> ParamSpec<T> {
    let (mut min, mut max, mut i) = (i32::MAX, i32::MIN, 0);
    while i < choices.len() {
        let c = choices[i].0;
        if c < min {
            min = c;
        }
        if c > max {
            max = c;
        }
        i += 1;
    }
    let kind = ParamKind::Enum(choices);
    spec(
        name,
        "",
        min as f64,
        max as f64,
        kind,
        description,
        get,
        set,
    )
}

/// 0 (off) or 1 (on).
pub const fn flag<T>(
    name: &'static str,
    description: &'static str,
    get: fn(&T) -> f64,
    set: fn(&mut T, f64),
) -> ParamSpec<T> {
    spec(name, "", 0.0, 1.0, ParamKind::Bool, description, get, set)
}

/// Why a value was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("no parameter named {0:?}")]
    Unknown(String),
    #[error("{name} is read-only: it describes the simulated vehicle")]
    ReadOnly { name: &'static str },
    #[error("{name} = {value} is out of range [{min}, {max}]")]
    OutOfRange {
        name: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("{name} must be a whole number (got {value})")]
    NotInteger { name: &'static str, value: f64 },
    #[error("{name} = {value} is not a number")]
    NotFinite { name: &'static str, value: f64 },
    /// -0 or a subnormal REAL32 (below 1.2e-38): the bit patterns of the integers i32::MIN and
    /// 1..8388607 sent bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), never a
    /// setting anyone means; refused for every parameter, real or whole.
    #[error("{name} = {shown} is not a usable value ({why}); send a whole-numbered parameter typed INT32 with the integer's bytes (as PX4 takes it) or typed REAL32 as a plain number")]
    NotPlain {
        name: &'static str,
        value: f64,
        shown: String,
        why: &'static str,
    },
    #[error("{name} = {value} is not one of {choices}")]
    NotAChoice {
        name: &'static str,
        value: f64,
        choices: String,
    },
}

impl ParamMeta {
    /// Whether `value` may be set.
    pub fn check(&self, value: f64) -> Result<(), ParamError> {
        let name = self.name;
        if !value.is_finite() {
            return Err(ParamError::NotFinite { name, value });
        }
        let why = if value == 0.0 && value.is_sign_negative() {
            Some("negative zero")
        } else if value != 0.0 && value.abs() < f64::from(f32::MIN_POSITIVE) {
            Some("a subnormal number, below 1.2e-38")
        } else {
            None
        };
        if let Some(why) = why {
            return Err(ParamError::NotPlain {
                name,
                value,
                shown: format!("{:e}", value as f32),
                why,
            });
        }
        if self.read_only && value != self.min {
            return Err(ParamError::ReadOnly { name });
        }
        if value < self.min || value > self.max {
            return Err(ParamError::OutOfRange {
                name,
                value,
                min: self.min,
                max: self.max,
            });
        }
        match self.kind {
            ParamKind::Real => Ok(()),
            ParamKind::Integer | ParamKind::Bool if value.fract() != 0.0 => {
                Err(ParamError::NotInteger { name, value })
            }
            ParamKind::Integer | ParamKind::Bool => Ok(()),
            ParamKind::Enum(choices) => {
                if choices.iter().any(|(c, _)| f64::from(*c) == value) {
                    Ok(())
                } else {
                    let list: Vec<String> =
                        choices.iter().map(|(c, m)| format!("{c} {m}")).collect();
                    Err(ParamError::NotAChoice {
                        name,
                        value,
                        choices: list.join(", "),
                    })
                }
            }
        }
    }

    /// The description with the unit and, for a choice, what each code means.
    pub fn help(&self) -> String {
        let mut s = self.description.to_string();
        if !self.unit.is_empty() {
            s.push_str(&format!(", {}", self.unit));
        }
        if let ParamKind::Enum(choices) = self.kind {
            let list: Vec<String> = choices.iter().map(|(c, m)| format!("{c} {m}")).collect();
            s.push_str(&format!(" ({})", list.join(", ")));
        }
        if self.reboot_required {
            s.push_str(" [restart to apply]");
        }
        if self.read_only {
            s.push_str(" [read-only]");
        }
        s
    }
}

/// Checks a module's list: names fit MAVLink and are unique, the struct's values are in range.
pub fn validate_specs<T>(specs: &[ParamSpec<T>], values: &T) -> Result<(), ParamError> {
    for (i, s) in specs.iter().enumerate() {
        assert!(
            s.meta.name.len() <= 16,
            "parameter name {} is longer than MAVLink's 16 characters",
            s.meta.name
        );
        assert!(
            specs[..i].iter().all(|o| o.meta.name != s.meta.name),
            "parameter {} is defined twice",
            s.meta.name
        );
        s.meta.check((s.get)(values))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Default)]
    struct P {
        speed: f64,
        count: u8,
        mode: u8,
    }

    const SPECS: &[ParamSpec<P>] = &[
        real(
            "SPEED",
            "m/s",
            0.5,
            10.0,
            "Cruise speed",
            |p| p.speed,
            |p, v| p.speed = v,
        ),
        integer(
            "COUNT",
            0.0,
            9.0,
            "Count",
            |p| f64::from(p.count),
            |p, v| p.count = v as u8,
        ),
        choice(
            "MODE",
            &[(0, "off"), (1, "warn"), (5, "land")],
            "Action",
            |p| f64::from(p.mode),
            |p, v| p.mode = v as u8,
        ),
    ];

    #[test]
    fn values_are_checked_against_range_kind_and_choices() {
        let [speed, count, mode] = [&SPECS[0].meta, &SPECS[1].meta, &SPECS[2].meta];
        assert!(speed.check(5.0).is_ok());
        assert!(matches!(
            speed.check(11.0),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            speed.check(f64::NAN),
            Err(ParamError::NotFinite { .. })
        ));
        assert!(matches!(
            count.check(1.5),
            Err(ParamError::NotInteger { .. })
        ));
        // -0 and subnormals are integers sent bytewise (i32::MIN, 1, ...), whatever the kind.
        for meta in [speed, count, mode] {
            for v in [-0.0, f64::from(f32::from_bits(1)), -1e-40] {
                let e = meta.check(v).unwrap_err();
                assert!(matches!(e, ParamError::NotPlain { .. }), "{v}: {e}");
            }
        }
        let e = count
            .check(f64::from(f32::from_bits(1)))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("COUNT = 1e-45") && e.contains("subnormal"),
            "{e}"
        );
        assert!(mode
            .check(-0.0)
            .unwrap_err()
            .to_string()
            .contains("negative zero"));
        assert!(count.check(0.0).is_ok() && mode.check(0.0).is_ok());
        assert!(speed.check(f64::from(f32::MIN_POSITIVE) + 0.5).is_ok());
        assert_eq!((mode.min, mode.max), (0.0, 5.0));
        let e = mode.check(3.0).unwrap_err();
        assert!(e.to_string().contains("0 off, 1 warn, 5 land"), "{e}");
        assert!(mode.check(5.0).is_ok());
        assert!(mode.help().contains("5 land"));
        assert!(speed.help().ends_with("m/s"));
    }

    #[test]
    fn accessors_reach_the_struct_and_validation_reads_through_them() {
        let mut p = P::default();
        assert!(matches!(
            validate_specs(SPECS, &p),
            Err(ParamError::OutOfRange { name: "SPEED", .. })
        ));
        (SPECS[0].set)(&mut p, 7.5);
        assert_eq!((SPECS[0].get)(&p), 7.5);
        assert_eq!(validate_specs(SPECS, &p), Ok(()));
        p.mode = 2;
        assert!(matches!(
            validate_specs(SPECS, &p),
            Err(ParamError::NotAChoice { name: "MODE", .. })
        ));
    }
}
