//! Control allocation for "+" and "x" quadrotors, with saturation handling and compensation of
//! the actuator lag.
//!
//! Allocation: per-rotor thrusts `T = B^-1 [tau_x, tau_y, tau_z, T_c]` with `B` from
//! [`link::airframe::Airframe::effectiveness`]. When a rotor would leave its range the mixer
//! keeps attitude authority in PX4's order of priority: roll and pitch first, then collective
//! thrust (shifted, not clipped, so the torque survives), yaw last (scaled down until it fits).
//!
//! Actuator lag: both rotor models are first order (seed 1's `F = K w/(s+w) u`, or a motor
//! time constant). The mixer runs the same model on its own commands to know each rotor's state
//! `x^` and commands `x* + g (x* - x^)`, a proportional actuator-state feedback in the spirit of
//! seed 1's state-space design (the actuator state `v` is part of its roll/pitch state vector).
//! This raises the effective actuator bandwidth from `w` to about `w (1 + g)` while the
//! command stays inside 0..1; `g = 0` switches it off.

use link::airframe::{Airframe, RotorModel, MOTOR_COUNT};
use nalgebra::{Matrix4, Vector3, Vector4};

use crate::types::{MotorCommands, ThrustTorque};

/// How much of the modelled rotor's error may come back, with the opposite sign, a period
/// later under the lag compensation ([`Mixer::max_lead_gain`]).
const MAX_LEAD_CONTRACTION: f64 = 0.5;

#[derive(Debug, Clone)]
pub struct Mixer {
    airframe: Airframe,
    inverse: Matrix4<f64>,
    /// Per-rotor thrust range used for allocation, N.
    min_thrust_n: f64,
    max_thrust_n: f64,
    lead_gain: f64,
    /// Modelled actuator state: thrust (N) or rotor speed (rad/s).
    state: [f64; MOTOR_COUNT],
}

impl Mixer {
    /// `idle_fraction` is the minimum per-rotor thrust while armed, as a fraction of the maximum.
    pub fn new(airframe: &Airframe, idle_fraction: f64, lead_gain: f64) -> Self {
        let inverse = airframe
            .effectiveness()
            .try_inverse()
            .expect("validated airframes have an invertible effectiveness matrix");
        let max = airframe.max_thrust_per_rotor_n();
        Self {
            airframe: airframe.clone(),
            inverse,
            min_thrust_n: idle_fraction * max,
            max_thrust_n: max,
            lead_gain,
            state: [0.0; MOTOR_COUNT],
        }
    }

    /// A new idle fraction and lag-compensation gain, keeping the actuator model's state.
    pub fn set_params(&mut self, idle_fraction: f64, lead_gain: f64) {
        self.min_thrust_n = idle_fraction * self.max_thrust_n;
        self.lead_gain = lead_gain;
    }

    /// The idle thrust as a fraction of a rotor's maximum, and the lag-compensation gain.
    pub fn params(&self) -> (f64, f64) {
        (self.min_thrust_n / self.max_thrust_n, self.lead_gain)
    }

    /// Per-rotor thrusts (N) for the wrench, saturation-handled. Returns the thrusts, whether any
    /// limit was hit, and the fraction of yaw torque kept.
    pub fn allocate(&self, w: &ThrustTorque) -> ([f64; MOTOR_COUNT], bool, f64) {
        let (lo, hi) = (self.min_thrust_n, self.max_thrust_n);
        let rp = self.inverse * Vector4::new(w.torque_frd_nm.x, w.torque_frd_nm.y, 0.0, 0.0);
        let yaw = self.inverse * Vector4::new(0.0, 0.0, w.torque_frd_nm.z, 0.0);
        let collective = self.inverse * Vector4::new(0.0, 0.0, 0.0, w.thrust_n);
        let mut saturated = false;

        // Roll/pitch must fit in the range on its own; scale it if even that is impossible.
        let mut rp_scale: f64 = 1.0;
        let spread = rp.max() - rp.min();
        if spread > hi - lo {
            rp_scale = (hi - lo) / spread;
            saturated = true;
        }
        let mut t: Vector4<f64> = collective + rp * rp_scale;
        // Shift the collective so the roll/pitch differential fits.
        let over = t.max() - hi;
        let under = lo - t.min();
        if over > 0.0 {
            t.add_scalar_mut(-over);
            saturated = true;
        } else if under > 0.0 {
            t.add_scalar_mut(under);
            saturated = true;
        }
        // Add as much yaw as fits.
        let mut s: f64 = 1.0;
        for i in 0..MOTOR_COUNT {
            let y = yaw[i];
            if y > 0.0 && t[i] + y > hi {
                s = s.min(((hi - t[i]) / y).max(0.0));
            } else if y < 0.0 && t[i] + y < lo {
                s = s.min(((lo - t[i]) / y).max(0.0));
            }
        }
        if s < 1.0 {
            saturated = true;
        }
        t += yaw * s;
        let out = std::array::from_fn(|i| t[i].clamp(lo, hi));
        (out, saturated, s)
    }

    /// Allocates the wrench and turns the rotor thrusts into commands for one period `dt`,
    /// advancing the actuator model.
    pub fn mix(&mut self, w: &ThrustTorque, dt: f64) -> MotorCommands {
        let (thrusts, saturated, yaw_fraction) = self.allocate(w);
        let motors = std::array::from_fn(|i| self.command_rotor(i, thrusts[i], dt));
        MotorCommands {
            motors,
            saturated,
            yaw_fraction,
        }
    }

    /// The fastest time constant of the rotors' model, s.
    fn rotor_time_constant_s(&self) -> f64 {
        match self.airframe.rotor {
            RotorModel::FirstOrder {
                bandwidth_radps, ..
            } => 1.0 / bandwidth_radps,
            RotorModel::RotorSpeed {
                time_constant_up_s,
                time_constant_down_s,
                ..
            } => time_constant_up_s.min(time_constant_down_s),
        }
    }

    /// The largest lag-compensation gain that keeps the modelled rotor settling at a command
    /// period `dt`. With `a = exp(-dt / tau)`, the lead `u = target + g (target - state)` makes
    /// the model's error shrink by `a - g (1 - a)` per period: beyond `(1 + a) / (1 - a)` it
    /// grows, alternating (a 5 ms rotor at 4 ms frames, jMAVSim's, with gain 3: commands
    /// swinging 0 <-> 0.9 every frame). The bound keeps that factor within -0.5.
    pub fn max_lead_gain(&self, dt: f64) -> f64 {
        let a = (-dt / self.rotor_time_constant_s()).exp();
        (a + MAX_LEAD_CONTRACTION) / (1.0 - a)
    }

    /// The gain used at period `dt`: the asked one, bounded by [`Self::max_lead_gain`].
    pub fn lead_gain_at(&self, dt: f64) -> f64 {
        self.lead_gain.min(self.max_lead_gain(dt))
    }

    fn command_rotor(&mut self, i: usize, thrust_n: f64, dt: f64) -> f64 {
        let g = self.lead_gain_at(dt);
        match self.airframe.rotor {
            RotorModel::FirstOrder {
                gain_n,
                bandwidth_radps,
                ..
            } => {
                let u = ((thrust_n + g * (thrust_n - self.state[i])) / gain_n).clamp(0.0, 1.0);
                // Exact zero-order-hold step of the first-order model.
                let a = (-bandwidth_radps * dt).exp();
                self.state[i] = gain_n * u + (self.state[i] - gain_n * u) * a;
                u
            }
            RotorModel::RotorSpeed {
                thrust_coefficient_n_per_radps2: k,
                max_speed_radps,
                time_constant_up_s,
                time_constant_down_s,
                ..
            } => {
                let target = (thrust_n.max(0.0) / k).sqrt();
                let u = ((target + g * (target - self.state[i])) / max_speed_radps).clamp(0.0, 1.0);
                let w_cmd = u * max_speed_radps;
                let tau = if w_cmd >= self.state[i] {
                    time_constant_up_s
                } else {
                    time_constant_down_s
                };
                let a = (-dt / tau).exp();
                self.state[i] = w_cmd + (self.state[i] - w_cmd) * a;
                u
            }
        }
    }

    /// Motors off (disarmed): the model spins down too.
    pub fn off(&mut self, dt: f64) -> MotorCommands {
        for i in 0..MOTOR_COUNT {
            self.command_rotor_raw(i, 0.0, dt);
        }
        MotorCommands::OFF
    }

    fn command_rotor_raw(&mut self, i: usize, u: f64, dt: f64) {
        match self.airframe.rotor {
            RotorModel::FirstOrder {
                gain_n,
                bandwidth_radps,
                ..
            } => {
                let a = (-bandwidth_radps * dt).exp();
                self.state[i] = gain_n * u + (self.state[i] - gain_n * u) * a;
            }
            RotorModel::RotorSpeed {
                max_speed_radps,
                time_constant_down_s,
                ..
            } => {
                let a = (-dt / time_constant_down_s).exp();
                let w = u * max_speed_radps;
                self.state[i] = w + (self.state[i] - w) * a;
            }
        }
    }

    /// The wrench the given rotor thrusts produce (for tests and logs).
    pub fn wrench_of(&self, thrusts: &[f64; MOTOR_COUNT]) -> ThrustTorque {
        let w = self.airframe.effectiveness() * Vector4::from(*thrusts);
        ThrustTorque {
            torque_frd_nm: Vector3::new(w[0], w[1], w[2]),
            thrust_n: w[3],
        }
    }

    pub fn max_thrust_per_rotor_n(&self) -> f64 {
        self.max_thrust_n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use link::airframe::VehicleDoc;

    fn mixer(name: &str) -> Mixer {
        Mixer::new(&VehicleDoc::load(name).unwrap().airframe, 0.0, 0.0)
    }

    #[test]
    fn unsaturated_allocation_is_the_exact_inverse_for_both_frames() {
        for name in ["x500", "qball-x4"] {
            let m = mixer(name);
            let w = ThrustTorque {
                torque_frd_nm: Vector3::new(0.2, -0.1, 0.03),
                thrust_n: 15.0,
            };
            let (t, sat, yaw) = m.allocate(&w);
            assert!(!sat && yaw == 1.0, "{name}");
            let back = m.wrench_of(&t);
            assert!(
                (back.torque_frd_nm - w.torque_frd_nm).norm() < 1e-9,
                "{name}"
            );
            assert!((back.thrust_n - w.thrust_n).abs() < 1e-9, "{name}");
        }
    }

    /// The autopilot's side of the motor-order contract (link::airframe): a roll-right demand
    /// speeds up the left motors, nose-up the front ones, a clockwise yaw the CCW ones (0, 1).
    #[test]
    fn motor_order_and_spin_on_the_autopilot_side() {
        let m = mixer("x500");
        let hover = 5.0;
        let alloc = |tau: Vector3<f64>| {
            m.allocate(&ThrustTorque {
                torque_frd_nm: tau,
                thrust_n: 4.0 * hover,
            })
            .0
        };
        let t = alloc(Vector3::new(0.5, 0.0, 0.0));
        // x order: 0 front right, 1 rear left, 2 front left, 3 rear right.
        assert!(
            t[1] > hover && t[2] > hover && t[0] < hover && t[3] < hover,
            "{t:?}"
        );
        let t = alloc(Vector3::new(0.0, 0.5, 0.0));
        assert!(
            t[0] > hover && t[2] > hover && t[1] < hover && t[3] < hover,
            "{t:?}"
        );
        let t = alloc(Vector3::new(0.0, 0.0, 0.05));
        assert!(
            t[0] > hover && t[1] > hover && t[2] < hover && t[3] < hover,
            "{t:?}"
        );
        let plus = mixer("qball-x4");
        let t = plus
            .allocate(&ThrustTorque {
                torque_frd_nm: Vector3::new(0.5, 0.0, 0.0),
                thrust_n: 14.0,
            })
            .0;
        // + order: 0 right, 1 left, 2 front, 3 rear.
        assert!(t[1] > t[0] && (t[2] - t[3]).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn saturation_gives_up_yaw_before_roll_and_pitch() {
        let m = mixer("x500");
        let max = m.max_thrust_per_rotor_n();
        // Near full thrust with a large yaw demand: roll is kept exactly, yaw is cut.
        let w = ThrustTorque {
            torque_frd_nm: Vector3::new(0.5, 0.0, 1.0),
            thrust_n: 3.9 * max,
        };
        let (t, sat, yaw) = m.allocate(&w);
        assert!(sat);
        assert!(yaw < 1.0);
        assert!(t.iter().all(|x| *x <= max + 1e-12 && *x >= -1e-12));
        let back = m.wrench_of(&t);
        assert!(
            (back.torque_frd_nm.x - 0.5).abs() < 1e-9,
            "roll kept: {}",
            back.torque_frd_nm.x
        );
        assert!(
            back.thrust_n < w.thrust_n,
            "collective shifted down to keep roll"
        );
    }

    #[test]
    fn at_zero_thrust_collective_is_raised_to_keep_torque() {
        let m = mixer("crazyflie");
        let w = ThrustTorque {
            torque_frd_nm: Vector3::new(0.0, 1e-3, 0.0),
            thrust_n: 0.0,
        };
        let (t, sat, _) = m.allocate(&w);
        assert!(sat);
        let back = m.wrench_of(&t);
        assert!((back.torque_frd_nm.y - 1e-3).abs() < 1e-12);
    }

    #[test]
    fn a_lead_gain_too_high_for_fast_rotors_is_bounded_so_the_commands_settle() {
        let doc = VehicleDoc::load("x500").unwrap();
        let mut fast = doc.airframe.clone();
        if let RotorModel::RotorSpeed {
            time_constant_up_s,
            time_constant_down_s,
            ..
        } = &mut fast.rotor
        {
            *time_constant_up_s = 0.005;
            *time_constant_down_s = 0.005;
        }
        let dt = 0.004;
        let mut m = Mixer::new(&fast, 0.05, 3.0);
        assert!(m.max_lead_gain(dt) < 3.0);
        assert!((m.lead_gain_at(dt) - m.max_lead_gain(dt)).abs() < 1e-12);
        // The x500's own 12.5 ms rotors keep the asked gain.
        assert_eq!(Mixer::new(&doc.airframe, 0.05, 3.0).lead_gain_at(dt), 3.0);
        // A steady thrust: the commands settle instead of alternating 0 <-> 1.
        let hover = ThrustTorque {
            thrust_n: 0.5 * fast.max_thrust_per_rotor_n() * 4.0,
            torque_frd_nm: Vector3::zeros(),
        };
        let mut last = [0.0; 4];
        for _ in 0..200 {
            last = m.mix(&hover, dt).motors;
        }
        let next = m.mix(&hover, dt).motors;
        for i in 0..4 {
            assert!((next[i] - last[i]).abs() < 1e-3, "{last:?} -> {next:?}");
        }
    }

    #[test]
    fn lead_compensation_speeds_up_the_modelled_actuator() {
        let af = VehicleDoc::load("qball-x4").unwrap().airframe;
        let w = ThrustTorque {
            torque_frd_nm: Vector3::zeros(),
            thrust_n: af.weight_n(),
        };
        let rise = |g: f64| {
            let mut m = Mixer::new(&af, 0.0, g);
            let mut steps = 0;
            while m.state[0] < 0.9 * af.weight_n() / 4.0 {
                m.mix(&w, 0.004);
                steps += 1;
            }
            steps
        };
        let slow = rise(0.0);
        let fast = rise(3.0);
        assert!(fast * 3 <= slow, "lead {fast} steps vs plain {slow}");
    }
}
