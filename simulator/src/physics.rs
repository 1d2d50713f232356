//! 6-DOF rigid-body quadrotor with rotor dynamics, drag and ground contact.
//!
//! State: position and velocity in NED (m, m/s), attitude as the unit quaternion body(FRD) ->
//! NED, body rates (FRD, rad/s), and one actuator state per rotor: the thrust (N) of seed 1's
//! first-order actuator `F = K w/(s+w) u`, or the rotor speed (rad/s) of the rotor-speed model.
//! Integrated with classical RK4 at the physics rate; the quaternion is renormalised after each
//! step. Motor commands are held constant over a step (zero-order hold, as a real ESC update).
//!
//! Ground: the plane `z = 0` (home altitude). Touching it faster or more tilted than the contact
//! limits is a crash; otherwise the vehicle rests on it (velocity and rates zeroed, attitude
//! levelled with its heading kept) until the rotors lift more than its weight.

use link::airframe::{Airframe, Motor, RotorModel, MOTOR_COUNT};
use link::GRAVITY_MPS2;
use missions::world::{ground_below, Aabb};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::params::{Contact, Drag};

/// The integrated state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    /// Body (FRD) to NED.
    pub attitude: UnitQuaternion<f64>,
    pub rates_frd_radps: Vector3<f64>,
    /// Per rotor: thrust in N (first-order model) or speed in rad/s (rotor-speed model).
    pub rotor: [f64; MOTOR_COUNT],
}

impl BodyState {
    pub fn at_rest() -> Self {
        Self {
            pos_ned_m: Vector3::zeros(),
            vel_ned_mps: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            rates_frd_radps: Vector3::zeros(),
            rotor: [0.0; MOTOR_COUNT],
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Derivative {
    dp: Vector3<f64>,
    dv: Vector3<f64>,
    dq: Quaternion<f64>,
    dw: Vector3<f64>,
    dr: [f64; MOTOR_COUNT],
}

/// What happened at a ground contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ContactEvent {
    Touchdown {
        vertical_speed_mps: f64,
        horizontal_speed_mps: f64,
        tilt_deg: f64,
    },
    Crash {
        vertical_speed_mps: f64,
        horizontal_speed_mps: f64,
        tilt_deg: f64,
    },
    Liftoff,
}

/// The vehicle's physical model.
#[derive(Debug, Clone)]
pub struct Quadrotor {
    airframe: Airframe,
    motors: [Motor; MOTOR_COUNT],
    inertia: Vector3<f64>,
    drag: Drag,
    contact: Contact,
    pub state: BodyState,
    pub on_ground: bool,
    pub crashed: bool,
    /// Kinematic acceleration (NED) at the end of the last step, for the accelerometer.
    pub accel_ned_mps2: Vector3<f64>,
    /// Boxes whose tops the vehicle can stand on besides the ground (z = 0): a world's blocks.
    pads: Vec<Aabb>,
    /// Down coordinate of what the vehicle stands on while `on_ground`.
    ground_down_m: f64,
}

/// How fast a vehicle standing tilted rotates level on its legs, rad/s.
const LEVEL_RATE_RADPS: f64 = 1.5;
/// Closer to level than this is level, rad.
const LEVELLED_RAD: f64 = 1e-6;

impl Quadrotor {
    pub fn new(airframe: Airframe, drag: Drag, contact: Contact) -> Self {
        let inertia = Vector3::from(airframe.inertia_kgm2);
        Self {
            motors: airframe.motors(),
            airframe,
            inertia,
            drag,
            contact,
            state: BodyState::at_rest(),
            on_ground: true,
            crashed: false,
            accel_ned_mps2: Vector3::zeros(),
            pads: Vec::new(),
            ground_down_m: 0.0,
        }
    }

    /// Boxes whose tops the vehicle can stand on besides the ground (a world's blocks).
    pub fn set_pads(&mut self, pads: Vec<Aabb>) {
        self.pads = pads;
    }

    /// Puts the vehicle at rest on what is below `pos_ned_m` (a pad or the ground).
    pub fn rest_at(&mut self, pos_ned_m: Vector3<f64>) {
        self.ground_down_m = self.ground_below_m(&pos_ned_m);
        self.state.pos_ned_m = pos_ned_m;
        self.on_ground = true;
        self.rest_on_ground(None);
    }

    /// Down coordinate of the surface below `p`: the highest pad top under it at or below it
    /// (or at most [`missions::world::TOP_CONTACT_M`] above it: sunk into it within a step),
    /// else the ground (0).
    pub fn ground_below_m(&self, p: &Vector3<f64>) -> f64 {
        ground_below(&self.pads, p, missions::world::TOP_CONTACT_M, 0.0).1
    }

    pub fn airframe(&self) -> &Airframe {
        &self.airframe
    }

    /// Thrust of each rotor (N) for an actuator state.
    fn thrusts(&self, rotor: &[f64; MOTOR_COUNT]) -> [f64; MOTOR_COUNT] {
        match self.airframe.rotor {
            RotorModel::FirstOrder { .. } => rotor.map(|f| f.max(0.0)),
            RotorModel::RotorSpeed {
                thrust_coefficient_n_per_radps2: k,
                ..
            } => rotor.map(|w| k * w * w),
        }
    }

    /// Rotor yaw (drag) torque magnitudes, N m.
    fn yaw_torques(
        &self,
        rotor: &[f64; MOTOR_COUNT],
        u: &[f64; MOTOR_COUNT],
    ) -> [f64; MOTOR_COUNT] {
        match self.airframe.rotor {
            // Seed 1, eq. 10: tau = K_y u.
            RotorModel::FirstOrder { yaw_gain_nm, .. } => u.map(|u| yaw_gain_nm * u),
            RotorModel::RotorSpeed {
                torque_coefficient_nm_per_radps2: km,
                ..
            } => rotor.map(|w| km * w * w),
        }
    }

    /// Each rotor's thrust now, N.
    pub fn rotor_thrusts_n(&self) -> [f64; MOTOR_COUNT] {
        self.thrusts(&self.state.rotor)
    }

    /// Total rotor thrust, N (for tests and telemetry).
    pub fn total_thrust_n(&self) -> f64 {
        self.thrusts(&self.state.rotor).iter().sum()
    }

    fn derivative(
        &self,
        s: &BodyState,
        u: &[f64; MOTOR_COUNT],
        wind_ned: &Vector3<f64>,
    ) -> Derivative {
        let r = s.attitude;
        let thrust = self.thrusts(&s.rotor);
        let yaw = self.yaw_torques(&s.rotor, u);

        let mut force_b = Vector3::zeros();
        let mut moment_b = Vector3::zeros();
        for i in 0..MOTOR_COUNT {
            let f = Vector3::new(0.0, 0.0, -thrust[i]);
            force_b += f;
            moment_b += self.motors[i].position_frd_m.cross(&f);
            moment_b.z += self.motors[i].spin.yaw_sign() * yaw[i];
        }
        // Aerodynamic drag on the air-relative velocity, in body axes.
        let v_air_b = r.inverse_transform_vector(&(s.vel_ned_mps - wind_ned));
        for i in 0..3 {
            let v = v_air_b[i];
            force_b[i] -=
                self.drag.linear_n_per_mps[i] * v + self.drag.quadratic_n_per_mps2[i] * v.abs() * v;
        }
        let w = s.rates_frd_radps;
        for i in 0..3 {
            moment_b[i] -= self.drag.rotational_nm_per_radps[i] * w[i];
        }

        let m = self.airframe.mass_kg;
        let dv = r.transform_vector(&force_b) / m + Vector3::new(0.0, 0.0, GRAVITY_MPS2);
        let jw = self.inertia.component_mul(&w);
        let dw = (moment_b - w.cross(&jw)).component_div(&self.inertia);
        let dq = s.attitude.quaternion() * Quaternion::from_imag(w) * 0.5;

        let dr = match self.airframe.rotor {
            RotorModel::FirstOrder {
                gain_n,
                bandwidth_radps,
                ..
            } => std::array::from_fn(|i| bandwidth_radps * (gain_n * u[i] - s.rotor[i])),
            RotorModel::RotorSpeed {
                max_speed_radps,
                time_constant_up_s,
                time_constant_down_s,
                ..
            } => std::array::from_fn(|i| {
                let target = u[i] * max_speed_radps;
                let tau = if target >= s.rotor[i] {
                    time_constant_up_s
                } else {
                    time_constant_down_s
                };
                (target - s.rotor[i]) / tau
            }),
        };
        Derivative {
            dp: s.vel_ned_mps,
            dv,
            dq,
            dw,
            dr,
        }
    }

    fn advance(s: &BodyState, d: &Derivative, h: f64) -> BodyState {
        BodyState {
            pos_ned_m: s.pos_ned_m + d.dp * h,
            vel_ned_mps: s.vel_ned_mps + d.dv * h,
            // Intermediate RK4 stages use the unnormalised sum; only the final state is
            // renormalised.
            attitude: UnitQuaternion::new_unchecked(s.attitude.quaternion() + d.dq * h),
            rates_frd_radps: s.rates_frd_radps + d.dw * h,
            rotor: std::array::from_fn(|i| s.rotor[i] + d.dr[i] * h),
        }
    }

    /// Integrates one physics step of `dt` seconds with motor commands `u` (0..1) and the wind
    /// at the vehicle. Returns a contact event if one happened.
    pub fn step(
        &mut self,
        u: &[f64; MOTOR_COUNT],
        wind_ned: &Vector3<f64>,
        dt: f64,
    ) -> Option<ContactEvent> {
        let u = if self.crashed {
            [0.0; MOTOR_COUNT]
        } else {
            u.map(|c| c.clamp(0.0, 1.0))
        };
        let s = self.state;
        let ground = if self.on_ground {
            self.ground_down_m
        } else {
            self.ground_below_m(&s.pos_ned_m)
        };
        let k1 = self.derivative(&s, &u, wind_ned);
        let k2 = self.derivative(&Self::advance(&s, &k1, dt / 2.0), &u, wind_ned);
        let k3 = self.derivative(&Self::advance(&s, &k2, dt / 2.0), &u, wind_ned);
        let k4 = self.derivative(&Self::advance(&s, &k3, dt), &u, wind_ned);
        let comb = |a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>, d: Vector3<f64>| {
            (a + (b + c) * 2.0 + d) * (dt / 6.0)
        };
        let mut next = BodyState {
            pos_ned_m: s.pos_ned_m + comb(k1.dp, k2.dp, k3.dp, k4.dp),
            vel_ned_mps: s.vel_ned_mps + comb(k1.dv, k2.dv, k3.dv, k4.dv),
            attitude: UnitQuaternion::new_normalize(
                s.attitude.quaternion() + (k1.dq + (k2.dq + k3.dq) * 2.0 + k4.dq) * (dt / 6.0),
            ),
            rates_frd_radps: s.rates_frd_radps + comb(k1.dw, k2.dw, k3.dw, k4.dw),
            rotor: std::array::from_fn(|i| {
                s.rotor[i] + (k1.dr[i] + 2.0 * (k2.dr[i] + k3.dr[i]) + k4.dr[i]) * (dt / 6.0)
            }),
        };
        for r in &mut next.rotor {
            *r = r.max(0.0);
        }
        let accel = (next.vel_ned_mps - s.vel_ned_mps) / dt;
        self.state = next;
        self.accel_ned_mps2 = accel;
        self.resolve_ground(&u, wind_ned, ground, dt, &s)
    }

    fn tilt_deg(&self) -> f64 {
        let z_body_in_ned = self.state.attitude.transform_vector(&Vector3::z());
        z_body_in_ned.z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Holds the vehicle on what it stands on. Placed there (`dt` `None`: a spawn) it is set
    /// level at once; in flight (`Some(dt)`, after a touchdown or while standing) it rotates
    /// level at a finite rate that is its body rate, so the gyro sees the rotation a real
    /// airframe makes settling on its legs: an attitude set level without one is a tilt the
    /// estimator can never see, and kept it as an attitude error (issue 15: 13.6 deg after a
    /// gusty landing, then mag and GPS velocity fusions gated out).
    fn rest_on_ground(&mut self, dt: Option<f64>) {
        let (_, _, yaw) = self.state.attitude.euler_angles();
        self.state.pos_ned_m.z = self.ground_down_m;
        self.state.vel_ned_mps = Vector3::zeros();
        self.accel_ned_mps2 = Vector3::zeros();
        let level = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
        // The rotation from the body to level, in the body frame (FRD).
        let to_level = self.state.attitude.inverse() * level;
        match (dt, to_level.axis_angle()) {
            (Some(dt), Some((axis, angle))) if dt > 0.0 && angle > LEVELLED_RAD => {
                self.state.rates_frd_radps = axis.into_inner() * (angle / dt).min(LEVEL_RATE_RADPS);
            }
            _ => {
                // Level to within a micro-radian (or placed): the rest is not a rotation.
                self.state.rates_frd_radps = Vector3::zeros();
                self.state.attitude = level;
            }
        }
    }

    fn resolve_ground(
        &mut self,
        u: &[f64; MOTOR_COUNT],
        wind_ned: &Vector3<f64>,
        ground_down_m: f64,
        dt: f64,
        before: &BodyState,
    ) -> Option<ContactEvent> {
        if self.on_ground {
            // Lift off only when the net vertical force points up.
            let d = self.derivative(&self.state, u, wind_ned);
            if d.dv.z < 0.0 && !self.crashed {
                self.on_ground = false;
                return Some(ContactEvent::Liftoff);
            }
            // Standing, the legs take the motors' torques: the body turns only at the rate it
            // had (the levelling's, which the gyro reported), not by what the torques would
            // have spun up within the step (a rotation no gyro saw: held at a constant small
            // tilt while the gyro read the levelling rate, the estimator's attitude drifted
            // away on the ground at ~3 deg/s under a crazyflie's wound-up rate loop).
            self.state.attitude =
                before.attitude * UnitQuaternion::from_scaled_axis(before.rates_frd_radps * dt);
            self.rest_on_ground(Some(dt));
            return None;
        }
        if self.state.pos_ned_m.z < ground_down_m {
            return None;
        }
        self.ground_down_m = ground_down_m;
        let v = self.state.vel_ned_mps;
        let vertical = v.z;
        let horizontal = (v.x * v.x + v.y * v.y).sqrt();
        let tilt = self.tilt_deg();
        self.on_ground = true;
        let crash = vertical > self.contact.max_touchdown_speed_mps
            || horizontal > self.contact.max_touchdown_horizontal_speed_mps
            || tilt > self.contact.max_touchdown_tilt_deg;
        self.rest_on_ground(Some(dt));
        if crash {
            self.crashed = true;
            Some(ContactEvent::Crash {
                vertical_speed_mps: vertical,
                horizontal_speed_mps: horizontal,
                tilt_deg: tilt,
            })
        } else {
            Some(ContactEvent::Touchdown {
                vertical_speed_mps: vertical,
                horizontal_speed_mps: horizontal,
                tilt_deg: tilt,
            })
        }
    }

    /// Specific force in the body frame (what an ideal accelerometer reads), m/s^2, from
    /// `accel_ned_mps2` (the last step's, or the frame mean the simulation sets).
    pub fn specific_force_frd(&self) -> Vector3<f64> {
        self.state
            .attitude
            .inverse_transform_vector(&(self.accel_ned_mps2 - Vector3::new(0.0, 0.0, GRAVITY_MPS2)))
    }

    /// Angular momentum in NED, kg m^2/s.
    pub fn angular_momentum_ned(&self) -> Vector3<f64> {
        self.state
            .attitude
            .transform_vector(&self.inertia.component_mul(&self.state.rates_frd_radps))
    }

    /// Kinetic plus potential energy (z = 0 reference), J.
    pub fn mechanical_energy_j(&self) -> f64 {
        let m = self.airframe.mass_kg;
        let w = self.state.rates_frd_radps;
        0.5 * m * self.state.vel_ned_mps.norm_squared()
            + 0.5 * w.dot(&self.inertia.component_mul(&w))
            - m * GRAVITY_MPS2 * self.state.pos_ned_m.z
    }

    /// Puts the vehicle in the air at `pos_ned_m` with the given velocity and rates (tests).
    pub fn place_in_air(
        &mut self,
        pos_ned_m: Vector3<f64>,
        vel: Vector3<f64>,
        rates: Vector3<f64>,
    ) {
        self.on_ground = false;
        self.state.pos_ned_m = pos_ned_m;
        self.state.vel_ned_mps = vel;
        self.state.rates_frd_radps = rates;
    }

    /// Steady-state actuator state of a hovering vehicle (tests and hover starts).
    pub fn set_rotor_steady(&mut self, u: f64) {
        let state = match self.airframe.rotor {
            RotorModel::FirstOrder { gain_n, .. } => gain_n * u,
            RotorModel::RotorSpeed {
                max_speed_radps, ..
            } => u * max_speed_radps,
        };
        self.state.rotor = [state; MOTOR_COUNT];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::airframe::VehicleDoc;

    fn vehicle(name: &str, drag: Drag) -> Quadrotor {
        let doc = VehicleDoc::load(name).unwrap();
        Quadrotor::new(doc.airframe, drag, Contact::default())
    }

    /// At rest `down_m` (NED down, negative up) above the origin, level.
    fn at_rest_in_air(name: &str, drag: Drag, down_m: f64) -> Quadrotor {
        let mut q = vehicle(name, drag);
        q.place_in_air(
            Vector3::new(0.0, 0.0, down_m),
            Vector3::zeros(),
            Vector3::zeros(),
        );
        q
    }

    /// As [`at_rest_in_air`], the rotors already at the hover command, which is returned.
    fn hovering(name: &str, drag: Drag, down_m: f64) -> (Quadrotor, f64) {
        let mut q = at_rest_in_air(name, drag, down_m);
        let af = q.airframe();
        let u = af.command_for_thrust(af.weight_n() / 4.0);
        q.set_rotor_steady(u);
        (q, u)
    }

    fn no_drag() -> Drag {
        Drag {
            linear_n_per_mps: [0.0; 3],
            quadratic_n_per_mps2: [0.0; 3],
            rotational_nm_per_radps: [0.0; 3],
        }
    }

    #[test]
    fn a_tilted_touchdown_levels_at_a_rate_the_gyro_sees() {
        // 10 deg of roll, 2 cm up, sinking at 0.2 m/s, motors off.
        let mut q = at_rest_in_air("x500", no_drag(), -0.02);
        q.state.attitude = UnitQuaternion::from_euler_angles(10f64.to_radians(), 0.0, 0.3);
        q.state.vel_ned_mps = Vector3::new(0.0, 0.0, 0.2);
        let dt = 0.001;
        let mut touched = None;
        for k in 0..1000 {
            let (before, rates) = (q.state.attitude, q.state.rates_frd_radps);
            q.step(&[0.0; 4], &Vector3::zeros(), dt);
            if q.on_ground && touched.is_none() {
                touched = Some(k);
            }
            // Every rotation on the ground is one the body rates make: no unseen step.
            let turned = (before.inverse() * q.state.attitude).angle();
            if touched.is_some_and(|t| k > t) {
                assert!(
                    (turned - rates.norm() * dt).abs() < 1e-6,
                    "step {k}: turned {turned}, rates {rates}"
                );
            }
            assert!(q.state.rates_frd_radps.norm() <= LEVEL_RATE_RADPS + 1e-9);
        }
        let t = touched.expect("it touched down");
        assert!(!q.crashed);
        assert!(q.tilt_deg() < 1e-3, "level after 1 s: {} deg", q.tilt_deg());
        // 10 deg at 1.5 rad/s takes about 0.12 s, not one step.
        assert!(t < 200, "touched down at step {t}");
        let (_, _, yaw) = q.state.attitude.euler_angles();
        assert!((yaw - 0.3).abs() < 1e-6, "yaw kept: {yaw}");
        // A placement is level at once.
        q.state.attitude = UnitQuaternion::from_euler_angles(0.2, 0.0, 0.0);
        q.rest_at(Vector3::zeros());
        assert!(q.tilt_deg() < 1e-9 && q.state.rates_frd_radps.norm() == 0.0);
    }

    #[test]
    fn free_fall_matches_the_closed_form() {
        let mut q = at_rest_in_air("x500", no_drag(), -100.0);
        let dt = 0.001;
        for _ in 0..2000 {
            q.step(&[0.0; 4], &Vector3::zeros(), dt);
        }
        let t: f64 = 2.0;
        let expected_z = -100.0 + 0.5 * GRAVITY_MPS2 * t * t;
        assert!(
            (q.state.pos_ned_m.z - expected_z).abs() < 1e-9,
            "{}",
            q.state.pos_ned_m.z
        );
        assert!((q.state.vel_ned_mps.z - GRAVITY_MPS2 * t).abs() < 1e-9);
        // In free fall the accelerometer reads zero.
        assert!(q.specific_force_frd().norm() < 1e-9);
    }

    #[test]
    fn hover_thrust_equals_weight_for_every_vehicle() {
        for name in ["x500", "qball-x4", "crazyflie"] {
            let (mut q, u) = hovering(name, no_drag(), -10.0);
            let af = q.airframe().clone();
            for _ in 0..5000 {
                q.step(&[u; 4], &Vector3::zeros(), 0.001);
            }
            assert!(
                (q.total_thrust_n() - af.weight_n()).abs() < 1e-9 * af.weight_n().max(1.0),
                "{name}"
            );
            assert!(
                q.state.vel_ned_mps.norm() < 1e-9,
                "{name}: {}",
                q.state.vel_ned_mps
            );
            assert!(
                q.state.rates_frd_radps.norm() < 1e-9,
                "{name}: yaw torques must cancel"
            );
        }
    }

    #[test]
    fn torque_free_spin_conserves_angular_momentum() {
        // Asymmetric rates on an axisymmetric body: the body rates precess, the momentum stays.
        let mut q = vehicle("x500", no_drag());
        q.place_in_air(
            Vector3::new(0.0, 0.0, -1e6),
            Vector3::zeros(),
            Vector3::new(1.0, 0.5, 2.0),
        );
        let h0 = q.angular_momentum_ned();
        for _ in 0..10_000 {
            q.step(&[0.0; 4], &Vector3::zeros(), 0.001);
        }
        let h1 = q.angular_momentum_ned();
        assert!((h1 - h0).norm() < 1e-9 * h0.norm(), "{h0} -> {h1}");
        assert!(
            (q.state.rates_frd_radps - Vector3::new(1.0, 0.5, 2.0)).norm() > 0.1,
            "rates precess"
        );
    }

    #[test]
    fn energy_with_drag_decreases_monotonically() {
        let mut q = vehicle("x500", Drag::default());
        q.place_in_air(
            Vector3::new(0.0, 0.0, -1e5),
            Vector3::new(20.0, -5.0, 3.0),
            Vector3::new(0.5, -0.3, 0.2),
        );
        let mut e = q.mechanical_energy_j();
        for _ in 0..3000 {
            q.step(&[0.0; 4], &Vector3::zeros(), 0.001);
            let e1 = q.mechanical_energy_j();
            assert!(e1 < e, "energy rose from {e} to {e1}");
            e = e1;
        }
    }

    #[test]
    fn first_order_actuator_reaches_63_percent_after_one_time_constant() {
        let mut q = at_rest_in_air("qball-x4", no_drag(), -100.0);
        // w = 15 rad/s: after 1/15 s the thrust is 1 - 1/e of K u.
        let steps = (1000.0_f64 / 15.0).round() as usize;
        for _ in 0..steps {
            q.step(&[0.5; 4], &Vector3::zeros(), 0.001);
        }
        let frac = q.state.rotor[0] / (120.0 * 0.5);
        let expected = 1.0 - (-15.0_f64 * steps as f64 * 0.001).exp();
        assert!((frac - expected).abs() < 1e-6, "{frac} vs {expected}");
    }

    #[test]
    fn resting_vehicle_stays_on_the_ground_and_reads_minus_g() {
        let mut q = vehicle("crazyflie", Drag::default());
        for _ in 0..1000 {
            q.step(&[0.3; 4], &Vector3::zeros(), 0.001);
        }
        assert!(q.on_ground, "0.3 command is below hover for the crazyflie");
        assert_eq!(q.state.pos_ned_m, Vector3::zeros());
        assert!((q.specific_force_frd() - Vector3::new(0.0, 0.0, -GRAVITY_MPS2)).norm() < 1e-12);
    }

    /// Standing with the motors far from even (a rate loop wound up against the ground) but
    /// below lift-off: the legs take the torque, the body stays level with zero rates (what the
    /// gyro reads), and nothing turns it that the rates do not say.
    #[test]
    fn the_ground_takes_uneven_motor_torques() {
        let mut q = vehicle("crazyflie", Drag::default());
        for k in 0..2000 {
            let (before, rates) = (q.state.attitude, q.state.rates_frd_radps);
            q.step(&[0.45, 0.0, 0.3, 0.2], &Vector3::zeros(), 0.001);
            assert!(q.on_ground, "step {k}: lifted off");
            let turned = (before.inverse() * q.state.attitude).angle();
            assert!(
                (turned - rates.norm() * 0.001).abs() < 1e-9,
                "step {k}: {turned}"
            );
            assert!(q.state.rates_frd_radps.norm() < 1e-9, "step {k}");
        }
        assert!(q.tilt_deg() < 1e-9, "{}", q.tilt_deg());
    }

    /// `steps` ms with the motors off and no wind; the contact events.
    fn fall_for(q: &mut Quadrotor, steps: usize) -> Vec<ContactEvent> {
        (0..steps)
            .filter_map(|_| q.step(&[0.0; 4], &Vector3::zeros(), 0.001))
            .collect()
    }

    #[test]
    fn fast_touchdown_is_a_crash_and_slow_one_is_not() {
        let mut q = vehicle("x500", no_drag());
        q.place_in_air(
            Vector3::new(0.0, 0.0, -0.01),
            Vector3::new(0.0, 0.0, 0.5),
            Vector3::zeros(),
        );
        let events = fall_for(&mut q, 100);
        assert!(
            matches!(events[0], ContactEvent::Touchdown { .. }),
            "{events:?}"
        );
        assert!(!q.crashed);

        let mut q = at_rest_in_air("x500", no_drag(), -5.0);
        let events = fall_for(&mut q, 2000);
        assert!(
            matches!(events[0], ContactEvent::Crash { .. }),
            "{events:?}"
        );
        assert!(q.crashed);
        assert_eq!(
            q.state.pos_ned_m.z, 0.0,
            "a crash leaves the wreck on the ground"
        );
    }

    /// The simulator's side of the motor-order contract (link::airframe): more thrust on wire
    /// motor 0 (front right, CCW on x; right, CCW on +) rolls the body left, pitches the nose up
    /// (x frame) and yaws it clockwise seen from above.
    #[test]
    fn motor_order_and_spin_on_the_simulator_side() {
        for name in ["x500", "qball-x4"] {
            let (mut q, u) = hovering(name, no_drag(), -50.0);
            for _ in 0..20 {
                q.step(&[u * 1.05, u, u, u], &Vector3::zeros(), 0.001);
            }
            let w = q.state.rates_frd_radps;
            assert!(w.x < 0.0, "{name}: roll rate {w}");
            assert!(w.z > 0.0, "{name}: yaw rate {w}");
            if name == "x500" {
                assert!(w.y > 0.0, "{name}: pitch rate {w}");
            }
            // Motor 2 (front left on x, front on +) is CW: it yaws the other way.
            let mut q = at_rest_in_air(name, no_drag(), -50.0);
            q.set_rotor_steady(u);
            for _ in 0..20 {
                q.step(&[u, u, u * 1.05, u], &Vector3::zeros(), 0.001);
            }
            assert!(q.state.rates_frd_radps.z < 0.0, "{name}");
            assert!(
                q.state.rates_frd_radps.y > 0.0,
                "{name}: a front motor pitches the nose up"
            );
        }
    }

    #[test]
    fn a_vehicle_lands_on_a_pad_and_rests_there_and_falls_past_one_it_is_not_over() {
        let pad = Aabb {
            min_ned_m: Vector3::new(-1.0, -1.0, -2.0),
            max_ned_m: Vector3::new(1.0, 1.0, 0.0),
        };
        for (north, rest_down) in [(0.0, -2.0), (3.0, 0.0)] {
            let mut q = vehicle("crazyflie", no_drag());
            q.set_pads(vec![pad]);
            q.place_in_air(
                Vector3::new(north, 0.0, -2.5),
                Vector3::new(0.0, 0.0, 0.5),
                Vector3::zeros(),
            );
            let mut event = None;
            for _ in 0..5000 {
                if let Some(e) = q.step(&[0.0; MOTOR_COUNT], &Vector3::zeros(), 1e-3) {
                    event.get_or_insert(e);
                }
            }
            assert!(q.on_ground, "north {north}");
            assert_eq!(q.state.pos_ned_m.z, rest_down, "north {north}");
            assert!(
                matches!(
                    event,
                    Some(ContactEvent::Crash { .. } | ContactEvent::Touchdown { .. })
                ),
                "{event:?}"
            );
        }
    }

    #[test]
    fn drag_pushes_a_hovering_vehicle_downwind() {
        let (mut q, u) = hovering("x500", Drag::default(), -10.0);
        for _ in 0..100 {
            q.step(&[u; 4], &Vector3::new(0.0, 5.0, 0.0), 0.001);
        }
        assert!(
            q.state.vel_ned_mps.y > 0.0,
            "an east wind pushes the vehicle east"
        );
    }
}
