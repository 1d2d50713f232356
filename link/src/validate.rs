//! Range checks of configuration values (vehicle files, `[autopilot]` and `[simulator]`
//! tables), with the `(field, message)` error their `validate` functions return.

use std::fmt::Display;

/// `v` is a finite number > 0.
pub fn positive(field: impl Display, v: f64) -> Result<(), (String, String)> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((
            field.to_string(),
            format!("must be a finite positive number, got {v}"),
        ))
    }
}

/// `v` is a finite number >= 0.
pub fn non_negative(field: impl Display, v: f64) -> Result<(), (String, String)> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err((
            field.to_string(),
            format!("must be a finite number >= 0, got {v}"),
        ))
    }
}
