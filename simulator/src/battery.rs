//! The battery (`[simulator.battery]` in the vehicle file): a LiPo pack whose charge the rotors
//! draw, read by the autopilot as BATTERY_STATUS ([`link::battery`]).
//!
//! * **Current.** Each rotor draws `hover_current_a / 4 * (T / T_hover)^1.5`, `T_hover` a
//!   quarter of the weight: the induced power of momentum theory (`P ~ T^1.5`) at a constant
//!   voltage, scaled to the pack's measured hover current, the rotors together at most
//!   `max_current_a` (the motors' and ESCs' limit: a rotor model whose full command is many
//!   times the hover thrust, seed 1's qball-x4, would otherwise draw kiloamperes), plus
//!   `avionics_current_a` always.
//! * **Voltage.** Per cell, the open-circuit voltage of a LiPo cell at the state of charge
//!   (a piecewise-linear discharge curve, [`OPEN_CIRCUIT_V`]), times the cells, less the
//!   current through the pack's internal resistance (the sag a climb shows).
//! * **Empty.** At no charge left, or a loaded cell below `cutoff_cell_v` for
//!   [`CUTOFF_DELAY_S`] (an ESC's low-voltage cut-off is filtered: a burst of full throttle
//!   sags a pack for a moment without cutting it), the ESCs lose power:
//!   the motors stop (the vehicle falls; that is the failure the autopilot's battery
//!   failsafe must avoid). Above that the voltage does not change the thrust (PX4 compensates
//!   the thrust for the voltage; the rotor model is at its nominal voltage).
//!
//! Deterministic (no noise): the same flight draws the same charge.

use link::battery::BatteryReading;
use link::validate;
use serde::{Deserialize, Serialize};

/// A LiPo cell's open-circuit voltage by state of charge (0..=1), V: a typical discharge curve
/// (4.20 V full, the plateau around 3.8 V, the knee below 10 %).
pub const OPEN_CIRCUIT_V: &[(f64, f64)] = &[
    (0.00, 3.27),
    (0.05, 3.61),
    (0.10, 3.69),
    (0.20, 3.74),
    (0.30, 3.77),
    (0.40, 3.79),
    (0.50, 3.82),
    (0.60, 3.87),
    (0.70, 3.92),
    (0.80, 3.98),
    (0.90, 4.06),
    (1.00, 4.20),
];

/// A loaded cell below the cut-off voltage this long cuts the ESCs, s.
pub const CUTOFF_DELAY_S: f64 = 2.0;

/// A cell's open-circuit voltage at `soc` (clamped to 0..=1), V.
pub fn open_circuit_cell_v(soc: f64) -> f64 {
    let soc = soc.clamp(0.0, 1.0);
    let i = OPEN_CIRCUIT_V
        .windows(2)
        .position(|w| soc <= w[1].0)
        .unwrap_or(OPEN_CIRCUIT_V.len() - 2);
    let ((s0, v0), (s1, v1)) = (OPEN_CIRCUIT_V[i], OPEN_CIRCUIT_V[i + 1]);
    v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
}

/// `[simulator.battery]`. Defaults: a 4S 5000 mAh pack drawing 18 A in a hover (a 2 kg
/// quadrotor, about 14 minutes to empty).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BatteryParams {
    /// Simulated at all (false: no BATTERY_STATUS is sent; the autopilot reports none).
    pub enabled: bool,
    pub cells: u8,
    pub capacity_mah: f64,
    /// Charge at the start, 0..=1 (`simulator --battery-charge` overrides it).
    pub initial_charge: f64,
    /// The whole pack's, ohm.
    pub internal_resistance_ohm: f64,
    /// What the rotors draw together hovering, A.
    pub hover_current_a: f64,
    /// What the rotors draw together at most, A (the motors' and ESCs' limit).
    pub max_current_a: f64,
    /// Drawn always (flight controller, radio), A.
    pub avionics_current_a: f64,
    /// A loaded cell below this cuts the ESCs, V.
    pub cutoff_cell_v: f64,
    pub temperature_c: f64,
    /// BATTERY_STATUS per second.
    pub rate_hz: f64,
}

impl Default for BatteryParams {
    fn default() -> Self {
        Self {
            enabled: true,
            cells: 4,
            capacity_mah: 5000.0,
            initial_charge: 1.0,
            internal_resistance_ohm: 0.02,
            hover_current_a: 18.0,
            max_current_a: 90.0,
            avionics_current_a: 0.5,
            cutoff_cell_v: 3.0,
            temperature_c: 25.0,
            rate_hz: 10.0,
        }
    }
}

impl BatteryParams {
    pub fn validate(&self) -> Result<(), (String, String)> {
        let f = |n: &str| format!("simulator.battery.{n}");
        if !(1..=link::battery::MAX_CELLS).contains(&self.cells) {
            return Err((
                f("cells"),
                format!("must be 1..={}", link::battery::MAX_CELLS),
            ));
        }
        validate::positive(
            format_args!("simulator.battery.capacity_mah"),
            self.capacity_mah,
        )?;
        validate::positive(format_args!("simulator.battery.rate_hz"), self.rate_hz)?;
        for (n, v) in [
            ("internal_resistance_ohm", self.internal_resistance_ohm),
            ("hover_current_a", self.hover_current_a),
            ("max_current_a", self.max_current_a),
            ("avionics_current_a", self.avionics_current_a),
        ] {
            validate::non_negative(format_args!("simulator.battery.{n}"), v)?;
        }
        if !(self.initial_charge.is_finite() && (0.0..=1.0).contains(&self.initial_charge)) {
            return Err((f("initial_charge"), "must be in [0, 1]".into()));
        }
        if !(self.cutoff_cell_v.is_finite() && (2.0..4.0).contains(&self.cutoff_cell_v)) {
            return Err((f("cutoff_cell_v"), "must be in [2, 4) V".into()));
        }
        if !(self.temperature_c.is_finite() && (-40.0..=80.0).contains(&self.temperature_c)) {
            return Err((f("temperature_c"), "must be in [-40, 80] deg C".into()));
        }
        Ok(())
    }
}

/// The pack's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Battery {
    p: BatteryParams,
    /// Charge left, mAh.
    charge_mah: f64,
    consumed_mah: f64,
    consumed_j: f64,
    current_a: f64,
    voltage_v: f64,
    /// The ESCs lost power (stays so).
    cut_off: bool,
    /// How long a loaded cell has been below the cut-off voltage, s.
    below_cutoff_s: f64,
}

impl Battery {
    pub fn new(p: BatteryParams) -> Self {
        let charge_mah = p.capacity_mah * p.initial_charge;
        let mut b = Self {
            p,
            charge_mah,
            consumed_mah: 0.0,
            consumed_j: 0.0,
            current_a: 0.0,
            voltage_v: 0.0,
            cut_off: false,
            below_cutoff_s: 0.0,
        };
        b.voltage_v = b.terminal_v(b.p.avionics_current_a);
        b.current_a = b.p.avionics_current_a;
        b.cut_off = charge_mah <= 0.0;
        b
    }

    fn soc(&self) -> f64 {
        (self.charge_mah / self.p.capacity_mah).clamp(0.0, 1.0)
    }

    fn terminal_v(&self, current_a: f64) -> f64 {
        f64::from(self.p.cells) * open_circuit_cell_v(self.soc())
            - current_a * self.p.internal_resistance_ohm
    }

    /// Draws for `dt_s` with the rotors making `thrusts_n` on a vehicle of `weight_n`.
    pub fn step(&mut self, dt_s: f64, thrusts_n: &[f64], weight_n: f64) {
        let per_rotor_hover = weight_n / thrusts_n.len().max(1) as f64;
        let share = self.p.hover_current_a / thrusts_n.len().max(1) as f64;
        let rotors: f64 = if self.cut_off {
            0.0
        } else {
            thrusts_n
                .iter()
                .map(|t| share * (t.max(0.0) / per_rotor_hover).powf(1.5))
                .sum::<f64>()
                .min(self.p.max_current_a)
        };
        let current = rotors + self.p.avionics_current_a;
        let mah = current * dt_s / 3.6;
        self.charge_mah = (self.charge_mah - mah).max(0.0);
        self.consumed_mah += mah;
        self.current_a = current;
        self.voltage_v = self.terminal_v(current).max(0.0);
        self.consumed_j += self.voltage_v * current * dt_s;
        let cell_v = self.voltage_v / f64::from(self.p.cells);
        self.below_cutoff_s = if cell_v < self.p.cutoff_cell_v {
            self.below_cutoff_s + dt_s
        } else {
            0.0
        };
        if self.charge_mah <= 0.0 || self.below_cutoff_s >= CUTOFF_DELAY_S {
            self.cut_off = true;
        }
    }

    /// The ESCs have lost power: no motor turns.
    pub fn cut_off(&self) -> bool {
        self.cut_off
    }

    pub fn reading(&self) -> BatteryReading {
        BatteryReading {
            voltage_v: self.voltage_v,
            cells: self.p.cells,
            current_a: self.current_a,
            consumed_mah: self.consumed_mah,
            consumed_j: self.consumed_j,
            remaining: if self.cut_off { 0.0 } else { self.soc() },
            temperature_c: self.p.temperature_c,
        }
    }

    pub fn params(&self) -> &BatteryParams {
        &self.p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_discharge_curve_is_monotonic_and_ends_at_its_table() {
        assert_eq!(open_circuit_cell_v(1.0), 4.20);
        assert_eq!(open_circuit_cell_v(0.0), 3.27);
        assert_eq!(open_circuit_cell_v(2.0), 4.20);
        assert!((open_circuit_cell_v(0.55) - 3.845).abs() < 1e-12);
        let mut prev = 0.0;
        for i in 0..=1000 {
            let v = open_circuit_cell_v(f64::from(i) / 1000.0);
            assert!(v > prev, "{i}");
            prev = v;
        }
    }

    #[test]
    fn hovering_draws_the_hover_current_sags_the_voltage_and_empties_the_pack_in_time() {
        let p = BatteryParams::default();
        let mut b = Battery::new(p.clone());
        let weight = 20.0;
        let hover = [5.0; 4];
        b.step(0.004, &hover, weight);
        let r = b.reading();
        assert!((r.current_a - (p.hover_current_a + p.avionics_current_a)).abs() < 1e-9);
        // Full: 4 x 4.2 V less 18.5 A through 20 mOhm.
        assert!((r.voltage_v - (16.8 - 18.5 * 0.02)).abs() < 1e-3, "{r:?}");
        // Twice the thrust: 2^1.5 the rotors' current; never more than max_current_a.
        let mut b3 = Battery::new(p.clone());
        b3.step(0.004, &[100.0; 4], weight);
        assert!((b3.reading().current_a - (p.max_current_a + p.avionics_current_a)).abs() < 1e-9);
        let mut b2 = Battery::new(p.clone());
        b2.step(0.004, &[10.0; 4], weight);
        assert!((b2.reading().current_a - (18.0 * 2f64.powf(1.5) + 0.5)).abs() < 1e-9);
        // 5000 mAh at 18.5 A: 16.2 minutes; the cells cut off at the knee, just before.
        let mut t = 0.0;
        while !b.cut_off() {
            b.step(0.1, &hover, weight);
            t += 0.1;
            assert!(t < 1200.0, "never empty");
        }
        let minutes = t / 60.0;
        assert!((15.5..16.3).contains(&minutes), "{minutes} min");
        assert_eq!(b.reading().remaining, 0.0);
        // A burst that sags a cell under the cut-off for less than CUTOFF_DELAY_S does not
        // cut a charged pack; held, it does.
        let mut burst = Battery::new(BatteryParams {
            max_current_a: 1000.0,
            ..p.clone()
        });
        for _ in 0..19 {
            burst.step(0.1, &[60.0; 4], weight);
        }
        assert!(burst.reading().voltage_v / 4.0 < p.cutoff_cell_v);
        assert!(!burst.cut_off(), "{:?}", burst.reading());
        burst.step(0.2, &[60.0; 4], weight);
        assert!(burst.cut_off());
        // Cut off, the rotors draw nothing.
        b.step(0.1, &hover, weight);
        assert!((b.reading().current_a - p.avionics_current_a).abs() < 1e-9);
    }

    #[test]
    fn bad_values_are_named() {
        for (toml_field, p) in [
            (
                "cells",
                BatteryParams {
                    cells: 0,
                    ..Default::default()
                },
            ),
            (
                "capacity_mah",
                BatteryParams {
                    capacity_mah: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "initial_charge",
                BatteryParams {
                    initial_charge: 1.5,
                    ..Default::default()
                },
            ),
            (
                "cutoff_cell_v",
                BatteryParams {
                    cutoff_cell_v: 5.0,
                    ..Default::default()
                },
            ),
        ] {
            let (field, _) = p.validate().unwrap_err();
            assert_eq!(field, format!("simulator.battery.{toml_field}"));
        }
        assert!(BatteryParams::default().validate().is_ok());
    }
}
