//! Flight time left on the battery, and the time a return home needs: PX4's battery
//! `time_remaining_s` (the charge left at the average current in flight, BAT1_CAPACITY and
//! BAT_AVRG_CURRENT) and its RTL time estimate (distance and height at the speeds the return
//! flies, times RTL_TIME_FACTOR plus RTL_TIME_MARGIN). The commander returns when the first
//! falls below the second (COM_FLTT_LOW_ACT); the mission check at upload refuses a mission
//! whose flight and return do not fit in it.

use nalgebra::Vector3;

use crate::navigation::NavParams;

/// What the battery reading says of the draw (BATTERY_STATUS's current and consumed charge).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryDraw {
    /// Current now, A.
    pub current_a: f64,
    /// Charge drawn since the reading started, mAh.
    pub consumed_mah: f64,
}

/// The parameters the estimate uses (the commander's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightTimeParams {
    /// The pack's capacity, mAh; <= 0: unknown, learned from the charge drawn (BAT1_CAPACITY).
    pub capacity_mah: f64,
    /// The current expected in flight until the average in flight is known, A; <= 0: unknown
    /// (BAT_AVRG_CURRENT).
    pub average_current_a: f64,
    /// The return's estimate is this times the time plus the margin (RTL_TIME_FACTOR,
    /// RTL_TIME_MARGIN, s).
    pub rtl_time_factor: f64,
    pub rtl_time_margin_s: f64,
}

/// Time constant of the in-flight average current, s.
const CURRENT_TAU_S: f64 = 10.0;
/// The capacity is learned once this fraction of the pack has been drawn.
const LEARN_AFTER_FRACTION: f64 = 0.02;

/// The in-flight average current and the learned capacity.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FlightTime {
    avg_current_a: Option<f64>,
    /// The first reading: charge left and drawn (for the learned capacity).
    first: Option<(f64, f64)>,
    last: Option<(f64, BatteryDraw)>,
}

impl FlightTime {
    /// A reading (`remaining` 0..1 and the draw) `dt_s` after the last; the average current
    /// is taken in the air only (the avionics' draw on the ground says nothing of a flight).
    pub fn update(&mut self, dt_s: f64, remaining: f64, draw: BatteryDraw, in_air: bool) {
        self.first.get_or_insert((remaining, draw.consumed_mah));
        self.last = Some((remaining, draw));
        if in_air && draw.current_a.is_finite() && draw.current_a > 0.0 {
            let a = (dt_s / CURRENT_TAU_S).clamp(0.0, 1.0);
            let avg = self.avg_current_a.get_or_insert(draw.current_a);
            *avg += a * (draw.current_a - *avg);
        }
    }

    /// The capacity: the parameter's, else learned as the charge drawn over the fraction it
    /// took, mAh.
    pub fn capacity_mah(&self, p: &FlightTimeParams) -> Option<f64> {
        if p.capacity_mah > 0.0 {
            return Some(p.capacity_mah);
        }
        let ((r0, c0), (r, d)) = (self.first?, self.last?);
        let used = r0 - r;
        (used >= LEARN_AFTER_FRACTION).then(|| (d.consumed_mah - c0) / used)
    }

    /// The current a flight draws: the in-flight average, else the parameter's, A.
    pub fn current_a(&self, p: &FlightTimeParams) -> Option<f64> {
        self.avg_current_a
            .or((p.average_current_a > 0.0).then_some(p.average_current_a))
    }

    /// Flight time left at that current on the charge left `remaining` (0..1), s.
    pub fn time_left_s(&self, remaining: f64, p: &FlightTimeParams) -> Option<f64> {
        let (cap, i) = (self.capacity_mah(p)?, self.current_a(p)?);
        // mAh / A = 3.6 s.
        Some(remaining.max(0.0) * cap * 3.6 / i)
    }
}

/// How long a return from `from` to `home` (NED, m) takes as the Return mode flies it: up to
/// RTL_RETURN_ALT when below it, across at MPC_XY_CRUISE (accelerating and stopping at
/// MPC_ACC_HOR), RTL_LAND_DELAY above home, down at MPC_LAND_SPEED; s, before the factor and
/// margin.
pub fn return_time_s(from: &Vector3<f64>, home: &Vector3<f64>, nav: &NavParams) -> f64 {
    let height = home.z - from.z;
    let cruise_height = height.max(nav.rtl_return_alt_m);
    let climb = (cruise_height - height).max(0.0) / nav.max_climb_mps.max(0.1);
    let across = (from - home).xy().norm();
    let cruise = nav.cruise_mps.max(0.1);
    let travel = if across > 0.0 {
        across / cruise + cruise / nav.max_acc_mps2.max(0.1)
    } else {
        0.0
    };
    let descent = cruise_height.max(0.0) / nav.land_speed_mps.max(0.1);
    climb + travel + nav.rtl_land_delay_s.max(0.0) + descent
}

/// The safe estimate: `t` times RTL_TIME_FACTOR plus RTL_TIME_MARGIN, s.
pub fn with_safety(t_s: f64, p: &FlightTimeParams) -> f64 {
    t_s * p.rtl_time_factor + p.rtl_time_margin_s
}

/// How long a mission through `points` (NED, m: the start, then each navigation item's
/// position) takes at MPC_XY_CRUISE, each point a stop at MPC_ACC_HOR, climbs at the climb
/// limit and descents at the descent limit, plus `hold_s` of loiters; s.
pub fn mission_time_s(points: &[Vector3<f64>], hold_s: f64, nav: &NavParams) -> f64 {
    let cruise = nav.cruise_mps.max(0.1);
    let stop = cruise / nav.max_acc_mps2.max(0.1);
    let legs: f64 = points
        .windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            let across = d.xy().norm() / cruise;
            let vertical = if d.z < 0.0 {
                -d.z / nav.max_climb_mps.max(0.1)
            } else {
                d.z / nav.max_descent_mps.max(0.1)
            };
            across.max(vertical) + stop
        })
        .sum();
    legs + hold_s.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> FlightTimeParams {
        FlightTimeParams {
            capacity_mah: 5000.0,
            average_current_a: 18.0,
            rtl_time_factor: 1.1,
            rtl_time_margin_s: 100.0,
        }
    }

    #[test]
    fn time_left_is_the_charge_at_the_current_drawn_in_flight() {
        let p = params();
        let mut f = FlightTime::default();
        let draw = |i, mah| BatteryDraw {
            current_a: i,
            consumed_mah: mah,
        };
        // Before any flight: the expected current. 5000 mAh at 18 A is 1000 s.
        f.update(0.1, 1.0, draw(0.5, 0.0), false);
        assert!((f.time_left_s(1.0, &p).unwrap() - 1000.0).abs() < 1e-9);
        // Flying at 36 A for long: the average follows, and the time halves.
        for _ in 0..2000 {
            f.update(0.1, 0.5, draw(36.0, 2500.0), true);
        }
        assert!((f.time_left_s(0.5, &p).unwrap() - 250.0).abs() < 1.0);
        // Unknown capacity: learned from the charge drawn (2500 mAh for half the pack).
        let unknown = FlightTimeParams {
            capacity_mah: -1.0,
            ..p
        };
        assert!((f.capacity_mah(&unknown).unwrap() - 5000.0).abs() < 1e-9);
        let fresh = FlightTime::default();
        assert_eq!(
            fresh.time_left_s(1.0, &unknown),
            None,
            "nothing to learn from yet"
        );
    }

    #[test]
    fn a_return_climbs_crosses_and_descends() {
        let nav = NavParams::default();
        let home = Vector3::zeros();
        // Above home at the return altitude: the land delay and the descent only.
        let above = Vector3::new(0.0, 0.0, -nav.rtl_return_alt_m);
        let t0 = return_time_s(&above, &home, &nav);
        let expect = nav.rtl_land_delay_s + nav.rtl_return_alt_m / nav.land_speed_mps;
        assert!((t0 - expect).abs() < 1e-9, "{t0} {expect}");
        // 300 m out: plus the crossing; lower than the return altitude: plus the climb.
        let far = Vector3::new(300.0, 0.0, -nav.rtl_return_alt_m);
        let low = Vector3::new(300.0, 0.0, -2.0);
        let t1 = return_time_s(&far, &home, &nav);
        assert!(
            (t1 - t0 - 300.0 / nav.cruise_mps - nav.cruise_mps / nav.max_acc_mps2).abs() < 1e-9
        );
        assert!(return_time_s(&low, &home, &nav) > t1);
        assert!((with_safety(60.0, &params()) - 166.0).abs() < 1e-9);
        // A mission: a 100 m leg and back at cruise, with two stops.
        let pts = [
            Vector3::new(0.0, 0.0, -5.0),
            Vector3::new(100.0, 0.0, -5.0),
            Vector3::new(0.0, 0.0, -5.0),
        ];
        let m = mission_time_s(&pts, 10.0, &nav);
        let want = 200.0 / nav.cruise_mps + 2.0 * nav.cruise_mps / nav.max_acc_mps2 + 10.0;
        assert!((m - want).abs() < 1e-9, "{m} {want}");
    }
}
