//! Seed 1, section III-B: dead reckoning (eq. 14) and IMU strapdown integration.
//!
//! Both advance a position from the last one with no external aiding, so their errors
//! accumulate without bound (seed 1: "the error in the position grows with time"); they are the
//! fallback while aiding is lost.
//!
//! **[`DeadReckoning`]**, eq. 14, from speed `V`, course (tracking azimuth) `chi` and
//! flight-path angle `gamma`:
//!
//! ```text
//! x = x0 + ∫ V cos(gamma) cos(chi) dt     (north)
//! y = y0 + ∫ V cos(gamma) sin(chi) dt     (east)
//! z = z0 + ∫ V sin(gamma) dt              (up)
//! ```
//!
//! Frame as in the paper: **x north, y east, z up** (altitude; [`DeadReckoning::pos_ned_m`]
//! gives the NED position used elsewhere), `chi` from north towards east, `gamma` positive
//! climbing. With the paper's small sideslip and angle of attack, `chi = psi` (yaw) and
//! `gamma = theta` (pitch). Over one step `V`, `gamma` and the course rate `omega` are held
//! constant and `chi(t) = chi0 + omega t`; the integral is then done exactly:
//! `∫0^dt cos(chi0 + omega t) dt = dt sinc(omega dt / 2) cos(chi0 + omega dt / 2)` (and the same
//! with `sin`), i.e. the chord of the arc. A straight line (`omega = 0`) and a constant-rate turn
//! are both exact up to rounding.
//!
//! **[`Strapdown`]**: IMU mechanization in NED with the attitude body FRD -> NED. Inputs per
//! step: specific force `accel_frd_mps2` and body rate `gyro_frd_radps`, held over `dt_s`.
//!
//! * attitude: `q = q exp(gyro dt)`, the exact rotation for a constant body rate;
//! * velocity: `v += (R f + g e3) dt`, `g = link::GRAVITY_MPS2`, `e3` = down, with `R` at the
//!   mid-step attitude `q exp(gyro dt / 2)` (second order while rotating);
//! * position: trapezoid, `p += (v_old + v_new) dt / 2`.
//!
//! Non-finite inputs or a negative `dt_s` are a typed [`DeadReckoningError`] and leave the state
//! unchanged.

use link::GRAVITY_MPS2;
use nalgebra::{UnitQuaternion, Vector3};
use thiserror::Error;

#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum DeadReckoningError {
    #[error("{input} is not finite")]
    NonFiniteInput { input: &'static str },
    #[error("time step must be finite and non-negative, got {dt_s} s")]
    InvalidTimeStep { dt_s: f64 },
}

/// What eq. 14 integrates over one step, held constant across it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightPathInput {
    /// Speed along the flight path `V`, m/s.
    pub speed_mps: f64,
    /// Course (tracking azimuth) `chi` at the start of the step, from north towards east, rad.
    pub course_rad: f64,
    /// Rate of change of the course `omega` over the step, rad/s (0 for a straight line).
    pub course_rate_radps: f64,
    /// Flight-path angle `gamma`, positive climbing, rad.
    pub flight_path_rad: f64,
}

/// Eq. 14 dead reckoning in the paper's north-east-up frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadReckoning {
    pos_neu_m: Vector3<f64>,
}

impl DeadReckoning {
    pub fn new(pos_neu_m: Vector3<f64>) -> Self {
        Self { pos_neu_m }
    }

    /// Position: x north, y east, z up.
    pub fn pos_neu_m(&self) -> Vector3<f64> {
        self.pos_neu_m
    }

    /// The same position in NED.
    pub fn pos_ned_m(&self) -> Vector3<f64> {
        Vector3::new(self.pos_neu_m.x, self.pos_neu_m.y, -self.pos_neu_m.z)
    }

    /// Advances the position by `dt_s` of flight with constant `input` (exact, see the module
    /// doc). The course at the end of the step is `course_rad + course_rate_radps * dt_s`.
    pub fn advance(
        &mut self,
        input: &FlightPathInput,
        dt_s: f64,
    ) -> Result<(), DeadReckoningError> {
        check_time_step(dt_s)?;
        for (value, input) in [
            (input.speed_mps, "speed_mps"),
            (input.course_rad, "course_rad"),
            (input.course_rate_radps, "course_rate_radps"),
            (input.flight_path_rad, "flight_path_rad"),
        ] {
            if !value.is_finite() {
                return Err(DeadReckoningError::NonFiniteInput { input });
            }
        }
        let half_turn_rad = 0.5 * input.course_rate_radps * dt_s;
        let chord_course_rad = input.course_rad + half_turn_rad;
        let horizontal_m =
            input.speed_mps * input.flight_path_rad.cos() * dt_s * sinc(half_turn_rad);
        self.pos_neu_m += Vector3::new(
            horizontal_m * chord_course_rad.cos(),
            horizontal_m * chord_course_rad.sin(),
            input.speed_mps * input.flight_path_rad.sin() * dt_s,
        );
        Ok(())
    }
}

/// `sin(u) / u`, with its Taylor series where the quotient loses precision.
fn sinc(u: f64) -> f64 {
    if u.abs() < 1e-4 {
        // The next term, u^4 / 120, is below 1e-18.
        1.0 - u * u / 6.0
    } else {
        u.sin() / u
    }
}

/// Unaided IMU strapdown integration in NED (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Strapdown {
    pos_ned_m: Vector3<f64>,
    vel_ned_mps: Vector3<f64>,
    /// Body (FRD) to NED.
    attitude: UnitQuaternion<f64>,
}

impl Strapdown {
    pub fn new(
        pos_ned_m: Vector3<f64>,
        vel_ned_mps: Vector3<f64>,
        attitude: UnitQuaternion<f64>,
    ) -> Self {
        Self {
            pos_ned_m,
            vel_ned_mps,
            attitude,
        }
    }

    pub fn pos_ned_m(&self) -> Vector3<f64> {
        self.pos_ned_m
    }

    pub fn vel_ned_mps(&self) -> Vector3<f64> {
        self.vel_ned_mps
    }

    /// Body (FRD) to NED.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.attitude
    }

    /// Integrates one IMU sample held over `dt_s`: specific force `accel_frd_mps2` (what an
    /// accelerometer reads: `-g` along down at rest) and body rate `gyro_frd_radps`.
    pub fn propagate(
        &mut self,
        accel_frd_mps2: &Vector3<f64>,
        gyro_frd_radps: &Vector3<f64>,
        dt_s: f64,
    ) -> Result<(), DeadReckoningError> {
        check_time_step(dt_s)?;
        if !accel_frd_mps2.iter().all(|v| v.is_finite()) {
            return Err(DeadReckoningError::NonFiniteInput {
                input: "accel_frd_mps2",
            });
        }
        if !gyro_frd_radps.iter().all(|v| v.is_finite()) {
            return Err(DeadReckoningError::NonFiniteInput {
                input: "gyro_frd_radps",
            });
        }
        let mid_attitude =
            self.attitude * UnitQuaternion::from_scaled_axis(gyro_frd_radps * (0.5 * dt_s));
        let accel_ned_mps2 = mid_attitude * accel_frd_mps2 + Vector3::new(0.0, 0.0, GRAVITY_MPS2);
        let vel_new_ned_mps = self.vel_ned_mps + accel_ned_mps2 * dt_s;
        self.pos_ned_m += (self.vel_ned_mps + vel_new_ned_mps) * (0.5 * dt_s);
        self.vel_ned_mps = vel_new_ned_mps;
        self.attitude *= UnitQuaternion::from_scaled_axis(gyro_frd_radps * dt_s);
        Ok(())
    }
}

fn check_time_step(dt_s: f64) -> Result<(), DeadReckoningError> {
    if dt_s.is_finite() && dt_s >= 0.0 {
        Ok(())
    } else {
        Err(DeadReckoningError::InvalidTimeStep { dt_s })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const DT_S: f64 = 0.02;

    #[test]
    fn straight_line_matches_the_closed_form() {
        let start_neu_m = Vector3::new(10.0, -5.0, 100.0);
        let input = FlightPathInput {
            speed_mps: 75.0,
            course_rad: 30f64.to_radians(),
            course_rate_radps: 0.0,
            flight_path_rad: 5f64.to_radians(),
        };
        let mut dr = DeadReckoning::new(start_neu_m);
        for k in 1..=1000 {
            dr.advance(&input, DT_S).unwrap();
            let t_s = k as f64 * DT_S;
            let (v, chi, gamma) = (input.speed_mps, input.course_rad, input.flight_path_rad);
            let expected = start_neu_m
                + Vector3::new(
                    v * gamma.cos() * chi.cos(),
                    v * gamma.cos() * chi.sin(),
                    v * gamma.sin(),
                ) * t_s;
            assert!((dr.pos_neu_m() - expected).amax() < 1e-9, "step {k}");
        }
        // Climbing is up in NEU and negative down in NED.
        assert!(dr.pos_neu_m().z > 100.0);
        assert_eq!(dr.pos_ned_m().z, -dr.pos_neu_m().z);
    }

    #[test]
    fn north_then_east_courses_move_north_then_east() {
        let mut dr = DeadReckoning::new(Vector3::zeros());
        let level = |course_rad| FlightPathInput {
            speed_mps: 10.0,
            course_rad,
            course_rate_radps: 0.0,
            flight_path_rad: 0.0,
        };
        dr.advance(&level(0.0), 1.0).unwrap();
        assert!((dr.pos_neu_m() - Vector3::new(10.0, 0.0, 0.0)).amax() < 1e-12);
        dr.advance(&level(PI / 2.0), 1.0).unwrap();
        assert!((dr.pos_neu_m() - Vector3::new(10.0, 10.0, 0.0)).amax() < 1e-12);
    }

    /// `chi = chi0 + omega t` at constant `V`, `gamma` traces a helix of radius
    /// `V cos(gamma) / omega`. The arc integration is exact, so the only error is rounding:
    /// about N steps x 1e-16 x |p| ~ 1e4 x 1e-16 x 1e3 m = 1e-9 m; we allow 1e-6 m. (A plain
    /// midpoint rule, without the `sinc` chord factor, makes each step `(omega dt)^2 / 24` too
    /// long, so its circle is too large by `R (omega dt)^2 / 24` (errors up to 3e-4 m here), which this
    /// tolerance would catch.)
    #[test]
    fn constant_rate_turn_follows_the_closed_form_helix() {
        let start_neu_m = Vector3::new(-300.0, 200.0, 50.0);
        let (v, chi0, gamma) = (100.0, 0.3, 2f64.to_radians());
        let omega = 2.0 * PI / 60.0; // one full turn per minute
        let radius_m = v * gamma.cos() / omega;
        let mut dr = DeadReckoning::new(start_neu_m);
        let steps = (60.0 / DT_S).round() as usize * 2;
        for k in 0..steps {
            let t_s = k as f64 * DT_S;
            let input = FlightPathInput {
                speed_mps: v,
                course_rad: chi0 + omega * t_s,
                course_rate_radps: omega,
                flight_path_rad: gamma,
            };
            dr.advance(&input, DT_S).unwrap();
            let t_end_s = t_s + DT_S;
            let chi = chi0 + omega * t_end_s;
            let expected = start_neu_m
                + Vector3::new(
                    radius_m * (chi.sin() - chi0.sin()),
                    -radius_m * (chi.cos() - chi0.cos()),
                    v * gamma.sin() * t_end_s,
                );
            assert!(
                (dr.pos_neu_m() - expected).amax() < 1e-6,
                "step {k}: {} vs {expected}",
                dr.pos_neu_m()
            );
        }
        // Two full turns: back over the start, 2 min of climb higher.
        let climb_m = v * gamma.sin() * 120.0;
        assert!((dr.pos_neu_m() - start_neu_m - Vector3::new(0.0, 0.0, climb_m)).amax() < 1e-6);
    }

    #[test]
    fn bad_inputs_are_typed_errors_and_leave_the_position_alone() {
        let mut dr = DeadReckoning::new(Vector3::new(1.0, 2.0, 3.0));
        let mut input = FlightPathInput {
            speed_mps: f64::NAN,
            course_rad: 0.0,
            course_rate_radps: 0.0,
            flight_path_rad: 0.0,
        };
        assert_eq!(
            dr.advance(&input, DT_S),
            Err(DeadReckoningError::NonFiniteInput { input: "speed_mps" })
        );
        input.speed_mps = 1.0;
        assert!(matches!(
            dr.advance(&input, -DT_S),
            Err(DeadReckoningError::InvalidTimeStep { .. })
        ));
        assert_eq!(dr.pos_neu_m(), Vector3::new(1.0, 2.0, 3.0));

        let mut ins = Strapdown::new(
            Vector3::zeros(),
            Vector3::zeros(),
            UnitQuaternion::identity(),
        );
        let before = ins;
        assert_eq!(
            ins.propagate(
                &Vector3::new(0.0, f64::INFINITY, 0.0),
                &Vector3::zeros(),
                DT_S
            ),
            Err(DeadReckoningError::NonFiniteInput {
                input: "accel_frd_mps2"
            })
        );
        assert_eq!(ins, before);
    }

    fn at_rest_specific_force_frd(attitude: &UnitQuaternion<f64>) -> Vector3<f64> {
        attitude.inverse() * Vector3::new(0.0, 0.0, -GRAVITY_MPS2)
    }

    #[test]
    fn strapdown_at_rest_with_a_perfect_imu_stays_put_for_ten_seconds() {
        let attitude = UnitQuaternion::from_euler_angles(0.1, -0.2, 2.0);
        let start_ned_m = Vector3::new(5.0, -3.0, -20.0);
        let mut ins = Strapdown::new(start_ned_m, Vector3::zeros(), attitude);
        let accel_frd_mps2 = at_rest_specific_force_frd(&attitude);
        for _ in 0..(10.0 / DT_S) as usize {
            ins.propagate(&accel_frd_mps2, &Vector3::zeros(), DT_S)
                .unwrap();
        }
        assert!((ins.pos_ned_m() - start_ned_m).amax() < 1e-9);
        assert!(ins.vel_ned_mps().amax() < 1e-10);
        assert!(ins.attitude().angle_to(&attitude) < 1e-12);
    }

    #[test]
    fn strapdown_free_fall_accelerates_down_at_g() {
        let mut ins = Strapdown::new(
            Vector3::zeros(),
            Vector3::zeros(),
            UnitQuaternion::identity(),
        );
        for _ in 0..50 {
            ins.propagate(&Vector3::zeros(), &Vector3::zeros(), DT_S)
                .unwrap();
        }
        // 1 s: v_down = g, p_down = g / 2 (trapezoid is exact for constant acceleration).
        assert!((ins.vel_ned_mps() - Vector3::new(0.0, 0.0, GRAVITY_MPS2)).amax() < 1e-12);
        assert!((ins.pos_ned_m() - Vector3::new(0.0, 0.0, 0.5 * GRAVITY_MPS2)).amax() < 1e-12);
    }

    /// Without aiding a constant accelerometer bias `b` becomes a position error `b t^2 / 2`.
    #[test]
    fn strapdown_accelerometer_bias_grows_as_half_b_t_squared() {
        let bias_frd_mps2 = Vector3::new(0.05, -0.02, 0.0);
        let attitude = UnitQuaternion::identity();
        let mut ins = Strapdown::new(Vector3::zeros(), Vector3::zeros(), attitude);
        let accel_frd_mps2 = at_rest_specific_force_frd(&attitude) + bias_frd_mps2;
        let mut t_s = 0.0;
        for check_s in [10.0, 20.0] {
            while t_s < check_s - 0.5 * DT_S {
                ins.propagate(&accel_frd_mps2, &Vector3::zeros(), DT_S)
                    .unwrap();
                t_s += DT_S;
            }
            let expected_m = 0.5 * bias_frd_mps2.norm() * check_s * check_s;
            let error_m = ins.pos_ned_m().norm();
            println!(
                "strapdown bias {bias_frd_mps2:?} m/s^2: {error_m:.3} m error after {check_s} s"
            );
            assert!(
                (error_m / expected_m - 1.0).abs() < 0.05,
                "{error_m} vs {expected_m}"
            );
            assert!((ins.pos_ned_m().normalize() - bias_frd_mps2.normalize()).amax() < 1e-9);
        }
    }

    #[test]
    fn strapdown_constant_yaw_rate_gives_the_integrated_heading() {
        let yaw_rate_radps = 0.3;
        let mut ins = Strapdown::new(
            Vector3::zeros(),
            Vector3::zeros(),
            UnitQuaternion::identity(),
        );
        let accel_frd_mps2 = Vector3::new(0.0, 0.0, -GRAVITY_MPS2);
        let gyro_frd_radps = Vector3::new(0.0, 0.0, yaw_rate_radps);
        for k in 1..=500 {
            ins.propagate(&accel_frd_mps2, &gyro_frd_radps, DT_S)
                .unwrap();
            let (roll, pitch, yaw) = ins.attitude().euler_angles();
            let expected_yaw = (yaw_rate_radps * k as f64 * DT_S + PI).rem_euclid(2.0 * PI) - PI;
            assert!(
                (yaw - expected_yaw).abs() < 1e-9,
                "step {k}: {yaw} vs {expected_yaw}"
            );
            assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12);
        }
        // Positive yaw rate about FRD z (down) turns the nose from north towards east.
        let nose_ned = ins.attitude() * Vector3::x();
        assert!(nose_ned.y > 0.0, "after 3 rad: {nose_ned}");
        assert!(ins.pos_ned_m().amax() < 1e-9);
    }
}
