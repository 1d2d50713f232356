//! Seed 2's geometric controller on SE(3) (Lee, Leok, McClamroch, "Geometric tracking control of
//! a quadrotor UAV on SE(3)", CDC 2010), in NED/FRD.
//!
//! ```text
//! r''_des = r''_T - K_d e_v - K_p e_p - K_i int(e_v + K_p/K_d e_p)   (K_i: our addition, for wind)
//! F_des   = m r''_des - m g e3                       (NED: e3 points down)
//! b3_des  = -F_des / |F_des|,  b2_des = b3_des x a_psi / |.|,  b1_des = b2_des x b3_des
//! u1      = -F_des . (R e3)
//! e_R     = 1/2 (R_des^T R - R^T R_des)^v,   e_w = w - R^T R_des w_des   (w_des = 0)
//! u2      = J (-K_R e_R - K_w e_w) + w x J w
//! ```
//! Gains are seed 2's normalised form (Table I units: 1/s^2 and 1/s). The integral term is held
//! while the force is limited or the mixer saturates.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::params::ControlParams;
use super::{
    attitude_from_z_and_yaw, collective_thrust, force_for_acceleration, limit_force, ThrustLimits,
};
use crate::types::{
    AttitudeSetpoint, ControlStages, NavState, PositionSetpoint, ThrustTorque, VelocitySetpoint,
};

#[derive(Debug, Clone)]
pub struct Se3 {
    mass_kg: f64,
    inertia: Vector3<f64>,
    limits: ThrustLimits,
    kp: Vector3<f64>,
    kd: Vector3<f64>,
    ki: Vector3<f64>,
    kr: Vector3<f64>,
    kw: Vector3<f64>,
    integral: Vector3<f64>,
    integral_limit_m_s: f64,
    /// Every stage of the latest [`Self::update`].
    stages: Option<ControlStages>,
    /// The parameters in force.
    params: ControlParams,
}

fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

impl Se3 {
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
            kp: Vector3::zeros(),
            kd: Vector3::zeros(),
            ki: Vector3::zeros(),
            kr: Vector3::zeros(),
            kw: Vector3::zeros(),
            integral: Vector3::zeros(),
            integral_limit_m_s: 5.0,
            stages: None,
            params: p.clone(),
        };
        c.set_params(p, limits);
        c
    }

    /// New gains and limits, keeping the integral.
    pub fn set_params(&mut self, p: &ControlParams, limits: ThrustLimits) {
        self.params = p.clone();
        self.limits = limits;
        self.kp = Vector3::from(p.se3_kp);
        self.kd = Vector3::from(p.se3_kd);
        self.ki = Vector3::from(p.se3_ki);
        self.kr = Vector3::from(p.se3_kr);
        self.kw = Vector3::from(p.se3_kw);
    }

    /// The parameters in force.
    pub fn params(&self) -> &ControlParams {
        &self.params
    }

    pub fn reset(&mut self) {
        self.integral = Vector3::zeros();
        self.stages = None;
    }

    /// The setpoints of every stage in the latest [`Self::update`]: the velocity reference is
    /// the trajectory's (`e_v = v - v_ref`), the acceleration `r''_des` before the limits.
    pub fn stages(&self) -> Option<ControlStages> {
        self.stages
    }

    /// The attitude law alone (offboard attitude or rates): the geometric attitude error to the
    /// attitude when given (rates damped to 0), else the rate error to the body rates (NaN: 0),
    /// at this collective thrust. The position integral is reset.
    pub fn attitude_rates(
        &mut self,
        s: &NavState,
        attitude: Option<UnitQuaternion<f64>>,
        rates_frd_radps: &Vector3<f64>,
        thrust_n: f64,
    ) -> ThrustTorque {
        self.integral = Vector3::zeros();
        self.stages = None;
        let w = s.rates_frd_radps;
        let (e_r, w_des) = match attitude {
            Some(q) => {
                let rd = q.to_rotation_matrix();
                let r = s.attitude.to_rotation_matrix();
                let (rd, rm) = (rd.matrix(), r.matrix());
                (
                    vee(&(rd.transpose() * rm - rm.transpose() * rd)) * 0.5,
                    Vector3::zeros(),
                )
            }
            None => (
                Vector3::zeros(),
                rates_frd_radps.map(|r| if r.is_finite() { r } else { 0.0 }),
            ),
        };
        let alpha = -self.kr.component_mul(&e_r) - self.kw.component_mul(&(w - w_des));
        ThrustTorque {
            torque_frd_nm: self.inertia.component_mul(&alpha)
                + w.cross(&self.inertia.component_mul(&w)),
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
        let mut e_p = s.pos_ned_m - sp.pos_ned_m;
        let mut e_v = s.vel_ned_mps - sp.vel_ff_ned_mps;
        if let Some(down) = sp.climb_override_mps {
            e_p.z = 0.0;
            e_v.z = s.vel_ned_mps.z - down;
        }
        // An acceleration-only axis: no error and no integral on it.
        let free = Vector3::from_fn(|i, _| f64::from(u8::from(!sp.acceleration_only[i])));
        e_p.component_mul_assign(&free);
        e_v.component_mul_assign(&free);
        let acc_des = |integral: &Vector3<f64>| {
            sp.acc_ff_ned_mps2
                - self.kp.component_mul(&e_p)
                - self.kd.component_mul(&e_v)
                - self.ki.component_mul(&integral.component_mul(&free))
        };
        let acc_sp = acc_des(&self.integral);
        let (f, flags) = limit_force(force_for_acceleration(self.mass_kg, &acc_sp), &self.limits);
        if !saturated && dt > 0.0 {
            for i in 0..3 {
                let hold = if i < 2 {
                    flags.horizontal
                } else {
                    flags.vertical
                };
                if !hold && !sp.acceleration_only[i] {
                    // The sliding variable e_v + (K_p/K_d) e_p is near zero along a damped
                    // approach, so a step's transient does not wind the integral up; in steady
                    // state it integrates the position error.
                    let lambda = if self.kd[i] > 0.0 {
                        self.kp[i] / self.kd[i]
                    } else {
                        0.0
                    };
                    let sliding = e_v[i] + lambda * e_p[i];
                    self.integral[i] = (self.integral[i] + sliding * dt)
                        .clamp(-self.integral_limit_m_s, self.integral_limit_m_s);
                }
            }
        }
        let r_des = attitude_from_z_and_yaw(&(-f).normalize(), sp.yaw_rad);
        let r = s.attitude.to_rotation_matrix();
        let rd = r_des.matrix();
        let rm = r.matrix();
        let e_r = vee(&(rd.transpose() * rm - rm.transpose() * rd)) * 0.5;
        let w = s.rates_frd_radps;
        let e_w = w; // w_des = 0
        let alpha = -self.kr.component_mul(&e_r) - self.kw.component_mul(&e_w);
        let thrust_n = collective_thrust(&f, &s.attitude, &self.limits);
        let mut vel_ref = sp.vel_ff_ned_mps;
        if let Some(down) = sp.climb_override_mps {
            vel_ref.z = down;
        }
        self.stages = Some(ControlStages {
            velocity: VelocitySetpoint {
                vel_ned_mps: vel_ref,
                acc_ned_mps2: acc_sp,
            },
            attitude: AttitudeSetpoint {
                attitude: UnitQuaternion::from_rotation_matrix(&r_des),
                thrust_n,
            },
            rates: None,
        });
        ThrustTorque {
            torque_frd_nm: self.inertia.component_mul(&alpha)
                + w.cross(&self.inertia.component_mul(&w)),
            thrust_n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, UnitQuaternion};

    #[test]
    fn attitude_error_is_zero_at_the_desired_attitude_and_restoring_otherwise() {
        let rd = Rotation3::from_euler_angles(0.1, 0.0, 0.0);
        let r = Rotation3::from_euler_angles(0.3, 0.0, 0.0);
        let e = vee(&(rd.matrix().transpose() * r.matrix() - r.matrix().transpose() * rd.matrix()))
            * 0.5;
        assert!(
            e.x > 0.0,
            "rolled too far right: positive error, negative torque"
        );
        assert!(e.y.abs() < 1e-12 && e.z.abs() < 1e-12);
        let e0 =
            vee(&(rd.matrix().transpose() * rd.matrix() - rd.matrix().transpose() * rd.matrix()));
        assert_eq!(e0, Vector3::zeros());
        let _ = UnitQuaternion::from_rotation_matrix(&rd);
    }
}
