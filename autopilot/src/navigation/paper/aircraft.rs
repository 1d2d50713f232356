//! The vehicle of the replay: a point mass in coordinated turns at constant altitude.
//!
//! Seed 1 flies its Qball-X4 at 75 and 100 m/s, speeds a 1.4 kg quadrotor cannot reach (its
//! thrust-to-weight and drag cap it near 10-15 m/s). What the paper's section IV exercises is
//! the navigation, dead reckoning (eq. 14) and the Kalman filter in the plane, so the replay
//! uses the simplest vehicle that flies those speeds the way a fixed-wing UAV does:
//!
//! * state: north/east position, course `chi` (rad, from north towards east), speed `V` (m/s);
//! * course: first order towards the commanded course, `chi_dot = wrap(chi_c - chi) / tau_chi`,
//!   limited by the bank angle of a coordinated turn, `|chi_dot| <= g tan(phi_max) / V`
//!   (lateral acceleration `V chi_dot`), so the turn radius at full bank is `V^2 / (g tan phi)`;
//! * speed: first order towards the commanded speed with time constant `tau_v`, at most
//!   `max_long_acc_mps2`;
//! * position: eq. 14 itself (with flight-path angle 0), integrated exactly over each step for
//!   the constant course rate of the step ([`DeadReckoning::advance`]).
//!
//! The guidance adapter turns a [`PositionSetpoint`] into commands the way a fixed-wing
//! position loop does: commanded ground velocity `v_ff + k_p (p_sp - p)` (horizontal), whose
//! direction is the commanded course, `|v_ff|` the commanded speed, and the setpoint's
//! acceleration normal to `v_ff` a feed-forward course rate (a turn arc's centripetal term). It is the only
//! vehicle-specific piece; the track, switching and guidance are the quadrotor's.

use link::GRAVITY_MPS2;
use nalgebra::{Vector2, Vector3};

use crate::estimation::dead_reckoning::{DeadReckoning, FlightPathInput};
use crate::types::PositionSetpoint;

/// Parameters of [`CoordinatedTurnAircraft`] and its guidance adapter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AircraftParams {
    /// Bank-angle limit, degrees.
    pub max_bank_deg: f64,
    /// Course time constant, s.
    pub course_tau_s: f64,
    /// Speed time constant, s.
    pub speed_tau_s: f64,
    /// Longitudinal acceleration limit, m/s^2.
    pub max_long_acc_mps2: f64,
    /// Position gain of the adapter, 1/s.
    pub position_gain_per_s: f64,
}

impl Default for AircraftParams {
    fn default() -> Self {
        Self {
            max_bank_deg: 45.0,
            course_tau_s: 1.0,
            speed_tau_s: 5.0,
            max_long_acc_mps2: 3.0,
            position_gain_per_s: 0.08,
        }
    }
}

impl AircraftParams {
    /// Lateral acceleration at the bank limit, m/s^2.
    pub fn max_lateral_acc_mps2(&self) -> f64 {
        GRAVITY_MPS2 * self.max_bank_deg.to_radians().tan()
    }
}

/// Course and speed the aircraft is told to fly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AircraftCommand {
    pub course_rad: f64,
    pub speed_mps: f64,
    /// Feed-forward course rate, rad/s (positive clockwise seen from above).
    pub course_rate_ff_radps: f64,
}

/// What one step did, for dead reckoning and logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AircraftStep {
    /// Eq. 14's inputs over the step.
    pub input: FlightPathInput,
    /// Lateral acceleration flown, m/s^2 (positive turning right, clockwise seen from above).
    pub lateral_acc_mps2: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoordinatedTurnAircraft {
    params: AircraftParams,
    position: DeadReckoning,
    course_rad: f64,
    speed_mps: f64,
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

impl CoordinatedTurnAircraft {
    pub fn new(
        params: AircraftParams,
        pos_ne_m: Vector2<f64>,
        course_rad: f64,
        speed_mps: f64,
    ) -> Self {
        Self {
            params,
            position: DeadReckoning::new(Vector3::new(pos_ne_m.x, pos_ne_m.y, 0.0)),
            course_rad,
            speed_mps,
        }
    }

    pub fn pos_ne_m(&self) -> Vector2<f64> {
        self.position.pos_neu_m().xy()
    }

    pub fn course_rad(&self) -> f64 {
        self.course_rad
    }

    pub fn speed_mps(&self) -> f64 {
        self.speed_mps
    }

    pub fn vel_ne_mps(&self) -> Vector2<f64> {
        Vector2::new(self.course_rad.cos(), self.course_rad.sin()) * self.speed_mps
    }

    /// The adapter: course and speed for a position setpoint, given where the vehicle thinks it
    /// is (`est_pos_ne_m`).
    pub fn command_for(
        &self,
        sp: &PositionSetpoint,
        est_pos_ne_m: Vector2<f64>,
    ) -> AircraftCommand {
        let v_ff = sp.vel_ff_ned_mps.xy();
        let v_cmd = v_ff + (sp.pos_ned_m.xy() - est_pos_ne_m) * self.params.position_gain_per_s;
        let course_rad = if v_cmd.norm() > 1e-6 {
            v_cmd.y.atan2(v_cmd.x)
        } else {
            self.course_rad
        };
        // The setpoint's acceleration normal to its velocity is a turn rate to feed forward.
        let a_ff = sp.acc_ff_ned_mps2.xy();
        let v2 = v_ff.norm_squared();
        let course_rate_ff_radps = if v2 > 1e-6 {
            (v_ff.x * a_ff.y - v_ff.y * a_ff.x) / v2
        } else {
            0.0
        };
        AircraftCommand {
            course_rad,
            speed_mps: v_ff.norm(),
            course_rate_ff_radps,
        }
    }

    /// Flies `cmd` for `dt_s`.
    pub fn step(&mut self, cmd: &AircraftCommand, dt_s: f64) -> AircraftStep {
        let p = &self.params;
        let v = self.speed_mps.max(1.0);
        let max_rate = p.max_lateral_acc_mps2() / v;
        let rate = (cmd.course_rate_ff_radps
            + wrap_pi(cmd.course_rad - self.course_rad) / p.course_tau_s)
            .clamp(-max_rate, max_rate);
        let input = FlightPathInput {
            speed_mps: self.speed_mps,
            course_rad: self.course_rad,
            course_rate_radps: rate,
            flight_path_rad: 0.0,
        };
        self.position
            .advance(&input, dt_s)
            .expect("finite inputs and a positive step");
        self.course_rad = wrap_pi(self.course_rad + rate * dt_s);
        let acc = ((cmd.speed_mps - self.speed_mps) / p.speed_tau_s)
            .clamp(-p.max_long_acc_mps2, p.max_long_acc_mps2);
        self.speed_mps += acc * dt_s;
        AircraftStep {
            input,
            lateral_acc_mps2: rate * v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_bank_turn_has_the_coordinated_turn_radius() {
        let params = AircraftParams::default();
        let mut a = CoordinatedTurnAircraft::new(params, Vector2::zeros(), 0.0, 100.0);
        // Always ask for 90 deg to the right of the current course: the turn saturates.
        let dt = 0.02;
        let mut east_max: f64 = 0.0;
        for _ in 0..(60.0 / dt) as usize {
            let cmd = AircraftCommand {
                course_rad: a.course_rad() + 1.5,
                speed_mps: 100.0,
                course_rate_ff_radps: 0.0,
            };
            a.step(&cmd, dt);
            east_max = east_max.max(a.pos_ne_m().y);
        }
        let r = 100.0 * 100.0 / params.max_lateral_acc_mps2();
        assert!(
            (east_max - 2.0 * r).abs() < 0.01 * r,
            "{east_max} vs 2 R = {}",
            2.0 * r
        );
    }

    #[test]
    fn wrap_is_into_minus_pi_pi() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_pi(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
