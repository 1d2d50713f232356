//! Seed 1's inner/outer loop controller (Zhou et al. 2010, Fig. 3), in PX4's arrangement.
//!
//! Inputs: [`NavState`] (NED position and velocity, attitude body->NED, FRD rates) and a
//! [`PositionSetpoint`]. Output: a [`ThrustTorque`] wrench (N, N m).
//!
//! * Outer loop: position P -> velocity setpoint (+ feed-forward, speed-limited); velocity PID ->
//!   acceleration setpoint (+ feed-forward) -> desired force `m (a - g)`, limited in tilt and
//!   thrust -> desired attitude (thrust direction and yaw) and collective thrust.
//! * Inner loop: attitude P on the quaternion error -> rate setpoint (limited); rate PID ->
//!   angular acceleration -> torque `J a + w x J w`.
//!
//! Anti-windup: the velocity integrators hold while the force is limited on their axis, the
//! rate integrators while the mixer saturates.

use nalgebra::{UnitQuaternion, Vector3};

use super::params::ControlParams;
use super::pid::Pid;
use super::{
    attitude_from_z_and_yaw, collective_thrust, force_for_acceleration, limit_force, ThrustLimits,
};
use crate::types::{
    AttitudeSetpoint, ControlStages, NavState, PositionSetpoint, RateSetpoint, ThrustTorque,
    VelocitySetpoint,
};

#[derive(Debug, Clone)]
pub struct Cascade {
    mass_kg: f64,
    inertia: Vector3<f64>,
    limits: ThrustLimits,
    pos_p: Vector3<f64>,
    att_p: Vector3<f64>,
    max_speed_xy_mps: f64,
    max_climb_mps: f64,
    max_descent_mps: f64,
    max_rates_radps: Vector3<f64>,
    vel: [Pid; 3],
    rate: [Pid; 3],
    /// The velocity loop's reference and output of the latest [`Self::position`].
    velocity: Option<VelocitySetpoint>,
    /// Every stage of the latest [`Self::update`].
    stages: Option<ControlStages>,
    /// The parameters in force.
    params: ControlParams,
    /// The drag model fed forward with MPC_DRAG_FF: horizontal linear (1/s) and quadratic
    /// (1/m) deceleration coefficients.
    drag: ([f64; 2], [f64; 2]),
}

impl Cascade {
    pub fn new(
        p: &ControlParams,
        mass_kg: f64,
        inertia: Vector3<f64>,
        limits: ThrustLimits,
    ) -> Self {
        let mut c = Self {
            mass_kg,
            inertia,
            limits,
            pos_p: Vector3::zeros(),
            att_p: Vector3::zeros(),
            max_speed_xy_mps: 0.0,
            max_climb_mps: 0.0,
            max_descent_mps: 0.0,
            max_rates_radps: Vector3::zeros(),
            vel: [Pid::new(0.0, 0.0, 0.0, 0.0, 0.0); 3],
            rate: [Pid::new(0.0, 0.0, 0.0, 0.0, 0.0); 3],
            velocity: None,
            stages: None,
            params: p.clone(),
            drag: ([0.0; 2], [0.0; 2]),
        };
        c.set_params(p, limits);
        c
    }

    /// New gains and limits, keeping the loops' state.
    pub fn set_params(&mut self, p: &ControlParams, limits: ThrustLimits) {
        self.params = p.clone();
        let g = link::GRAVITY_MPS2;
        for i in 0..3 {
            self.vel[i].set_gains(
                p.vel_p[i],
                p.vel_i[i],
                p.vel_d[i],
                2.0 * g / p.vel_i[i].max(1e-6),
                3.0 * g,
            );
            self.rate[i].set_gains(
                p.rate_p[i],
                p.rate_i[i],
                p.rate_d[i],
                0.3 * p.rate_p[i] / p.rate_i[i].max(1e-6),
                1e4,
            );
        }
        self.limits = limits;
        self.pos_p = Vector3::from(p.pos_p);
        self.att_p = Vector3::from(p.att_p);
        self.max_speed_xy_mps = p.max_speed_xy_mps;
        self.max_climb_mps = p.max_climb_mps;
        self.max_descent_mps = p.max_descent_mps;
        self.max_rates_radps = Vector3::new(
            p.max_rate_roll_dps.to_radians(),
            p.max_rate_pitch_dps.to_radians(),
            p.max_rate_yaw_dps.to_radians(),
        );
    }

    /// The drag model MPC_DRAG_FF feeds forward (the estimator's).
    pub fn set_drag_model(&mut self, linear_per_s: [f64; 2], quadratic_per_m: [f64; 2]) {
        self.drag = (linear_per_s, quadratic_per_m);
    }

    /// The acceleration that holds the reference velocity against the modelled drag (zero
    /// without MPC_DRAG_FF).
    fn drag_ff(&self, sp: &PositionSetpoint) -> Vector3<f64> {
        let mut a = Vector3::zeros();
        if self.params.drag_feedforward {
            let (lin, quad) = self.drag;
            for i in (0..2).filter(|&i| !sp.acceleration_only[i]) {
                let v = sp.vel_ff_ned_mps[i];
                a[i] = lin[i] * v + quad[i] * v.abs() * v;
            }
            let v = sp.vel_ff_ned_mps.z;
            if !sp.acceleration_only[2] {
                a.z = self.params.drag_z_linear_per_s * v
                    + self.params.drag_z_quadratic_per_m * v.abs() * v;
            }
        }
        a
    }

    /// The parameters in force.
    pub fn params(&self) -> &ControlParams {
        &self.params
    }

    pub fn reset(&mut self) {
        self.vel.iter_mut().for_each(Pid::reset);
        self.rate.iter_mut().for_each(Pid::reset);
        self.velocity = None;
        self.stages = None;
    }

    /// The setpoints of every stage in the latest [`Self::update`].
    pub fn stages(&self) -> Option<ControlStages> {
        self.stages
    }

    /// Outer loop: position and velocity to attitude and thrust.
    pub fn position(&mut self, s: &NavState, sp: &PositionSetpoint, dt: f64) -> AttitudeSetpoint {
        let mut v_sp = self.pos_p.component_mul(&(sp.pos_ned_m - s.pos_ned_m)) + sp.vel_ff_ned_mps;
        if let Some(down) = sp.climb_override_mps {
            v_sp.z = down;
        }
        let h = (v_sp.x * v_sp.x + v_sp.y * v_sp.y).sqrt();
        if h > self.max_speed_xy_mps {
            let k = self.max_speed_xy_mps / h;
            v_sp.x *= k;
            v_sp.y *= k;
        }
        v_sp.z = v_sp.z.clamp(-self.max_climb_mps, self.max_descent_mps);
        // An acceleration-only axis has no velocity to track: its setpoint is the estimate.
        for i in (0..3).filter(|&i| sp.acceleration_only[i]) {
            v_sp[i] = s.vel_ned_mps[i];
        }

        // The force limits of the previous step decide which integrators may run.
        let f_free = force_for_acceleration(self.mass_kg, &self.acc_guess(s, &v_sp, sp));
        let (_, flags) = limit_force(f_free, &self.limits);
        let mut acc = sp.acc_ff_ned_mps2 + self.drag_ff(sp);
        for i in (0..3).filter(|&i| !sp.acceleration_only[i]) {
            let hold = if i < 2 {
                flags.horizontal
            } else {
                flags.vertical
            };
            acc[i] += self.vel[i].update(v_sp[i], s.vel_ned_mps[i], dt, hold);
        }
        self.velocity = Some(VelocitySetpoint {
            vel_ned_mps: v_sp,
            acc_ned_mps2: acc,
        });
        let (f, _) = limit_force(force_for_acceleration(self.mass_kg, &acc), &self.limits);
        let r = attitude_from_z_and_yaw(&(-f).normalize(), sp.yaw_rad);
        AttitudeSetpoint {
            attitude: UnitQuaternion::from_rotation_matrix(&r),
            thrust_n: collective_thrust(&f, &s.attitude, &self.limits),
        }
    }

    fn acc_guess(&self, s: &NavState, v_sp: &Vector3<f64>, sp: &PositionSetpoint) -> Vector3<f64> {
        let mut a = sp.acc_ff_ned_mps2 + self.drag_ff(sp);
        for i in (0..3).filter(|&i| !sp.acceleration_only[i]) {
            a[i] += self.vel[i].kp * (v_sp[i] - s.vel_ned_mps[i])
                + self.vel[i].ki * self.vel[i].integral();
        }
        a
    }

    /// Inner loop, attitude part: quaternion error to a rate setpoint.
    pub fn attitude(&self, s: &NavState, sp: &AttitudeSetpoint) -> RateSetpoint {
        let mut e = s.attitude.inverse() * sp.attitude;
        if e.w < 0.0 {
            e = UnitQuaternion::new_unchecked(-e.into_inner());
        }
        let axis_err = e.imag() * 2.0;
        let rates = self.att_p.component_mul(&axis_err);
        RateSetpoint {
            rates_frd_radps: rates.zip_map(&self.max_rates_radps, |r, m| r.clamp(-m, m)),
        }
    }

    /// Inner loop, rate part: rate PID to torque.
    pub fn rates(
        &mut self,
        s: &NavState,
        sp: &RateSetpoint,
        dt: f64,
        saturated: bool,
    ) -> Vector3<f64> {
        let w = s.rates_frd_radps;
        let mut alpha = Vector3::zeros();
        for i in 0..3 {
            alpha[i] = self.rate[i].update(sp.rates_frd_radps[i], w[i], dt, saturated);
        }
        self.inertia.component_mul(&alpha) + w.cross(&self.inertia.component_mul(&w))
    }

    /// The inner loops alone (offboard attitude or rates): the attitude when given, else the
    /// body rates (NaN: 0), at this collective thrust. The outer loops' state is reset.
    pub fn attitude_rates(
        &mut self,
        s: &NavState,
        attitude: Option<UnitQuaternion<f64>>,
        rates_frd_radps: &Vector3<f64>,
        thrust_n: f64,
        dt: f64,
        saturated: bool,
    ) -> ThrustTorque {
        self.vel.iter_mut().for_each(Pid::reset);
        self.velocity = None;
        self.stages = None;
        let rates = match attitude {
            Some(q) => self.attitude(
                s,
                &AttitudeSetpoint {
                    attitude: q,
                    thrust_n,
                },
            ),
            None => RateSetpoint {
                rates_frd_radps: rates_frd_radps
                    .map(|r| if r.is_finite() { r } else { 0.0 })
                    .zip_map(&self.max_rates_radps, |r, m| r.clamp(-m, m)),
            },
        };
        ThrustTorque {
            torque_frd_nm: self.rates(s, &rates, dt, saturated),
            thrust_n,
        }
    }

    pub fn update(
        &mut self,
        s: &NavState,
        sp: &PositionSetpoint,
        dt: f64,
        saturated: bool,
    ) -> ThrustTorque {
        let att = self.position(s, sp, dt);
        let rates = self.attitude(s, &att);
        self.stages = self.velocity.map(|velocity| ControlStages {
            velocity,
            attitude: att,
            rates: Some(rates),
        });
        ThrustTorque {
            torque_frd_nm: self.rates(s, &rates, dt, saturated),
            thrust_n: att.thrust_n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// Flying the reference exactly at 3 m/s north: the velocity loop has no error, so what
    /// tilts the vehicle forward is the drag fed forward, and only with MPC_DRAG_FF.
    #[test]
    fn drag_is_fed_forward_only_when_asked() {
        let limits = ThrustLimits {
            min_n: 0.03,
            max_n: 0.9,
            max_tilt_rad: 45f64.to_radians(),
            xy_margin_n: 0.27,
        };
        let nav = NavState {
            time_us: 0,
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::new(3.0, 0.0, 0.0),
            attitude: UnitQuaternion::identity(),
            rates_frd_radps: Vector3::zeros(),
        };
        let sp = PositionSetpoint {
            vel_ff_ned_mps: Vector3::new(3.0, 0.0, 0.0),
            ..PositionSetpoint::hold(Vector3::zeros(), 0.0)
        };
        let pitch_deg = |ff: bool| {
            let p = ControlParams {
                drag_feedforward: ff,
                ..ControlParams::default()
            };
            let mut c = Cascade::new(&p, 0.03, Vector3::new(1.4e-5, 1.4e-5, 2.9e-5), limits);
            c.set_drag_model([0.2, 0.2], [0.1, 0.1]);
            -c.position(&nav, &sp, 0.004)
                .attitude
                .euler_angles()
                .1
                .to_degrees()
        };
        // 0.2 * 3 + 0.1 * 9 = 1.5 m/s^2 forward: atan(1.5 / g) = 8.7 degrees nose down.
        let want = (1.5f64 / link::GRAVITY_MPS2).atan().to_degrees();
        assert!((pitch_deg(true) - want).abs() < 0.2, "{}", pitch_deg(true));
        assert!(pitch_deg(false).abs() < 0.05, "{}", pitch_deg(false));
    }
}
