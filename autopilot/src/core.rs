//! The autopilot's pure core: stepped once per simulator frame with that frame's inputs and
//! simulation time, it returns the motor commands answering the frame. No clocks, no sockets.
//!
//! Pipeline per step: state source -> commander (arming, land detector) -> navigation
//! (scenario) -> position controller -> mixer. Ground truth, when present, also feeds the score.
//!
//! State source: the error-state EKF on the simulated sensors ([`EstimatorFrontEnd`]); under
//! the debug parameter `state_source = "truth"` the simulator's ground truth instead (the
//! summary then says `"estimator": "truth"`). Truth otherwise only feeds the scores.

use link::airframe::{Airframe, VehicleDoc, VehicleError};
use link::geo::{Geodetic, LocalFrame};
use link::hil::{ActuatorCommand, GpsFix, SensorFrame, TruthState};
use missions::scenario::Scenario;
use nalgebra::Vector3;
use serde::Serialize;

use crate::commander::{Commander, Demand, ParamStore, StepContext};
use crate::control::cascade::Cascade;
use crate::control::mixer::Mixer;
use crate::control::se3::Se3;
use crate::control::{ControllerKind, PositionController, ThrustLimits};
use crate::estimation::eskf::frontend::EstimatorStats;
use crate::estimation::eskf::EstimatorFrontEnd;
use crate::navigation::scenario::{Guidance, Phase, ScenarioRunner};
use crate::navigation::NavParams;
use crate::params::{AutopilotParams, StateSourceKind};
use crate::score::{EstimatorScore, EstimatorSummary, ScoreSummary, TrackingScore};
use crate::types::{ControlStages, MotorCommands, NavState, PositionSetpoint, ThrustTorque};

/// Where the controllers' state comes from.
#[derive(Debug)]
enum StateSource {
    Eskf(Box<EstimatorFrontEnd>),
    Truth,
}

/// How long the score keeps past truth, to compare GPS fixes at their measurement time.
const TRUTH_HISTORY_US: u64 = 500_000;

/// Inputs of one step: one simulator frame.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    pub sensors: &'a SensorFrame,
    pub gps: Option<&'a GpsFix>,
    pub truth: Option<&'a TruthState>,
}

/// Where the flight is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FlightStatus {
    /// On the ground, disarmed, waiting for a valid state.
    Waiting,
    Flying,
    /// Landed and disarmed after the scenario.
    Landed,
}

/// What the core publishes each step (for logs, telemetry and tests).
#[derive(Debug, Clone, Copy)]
pub struct StepOutput {
    pub command: ActuatorCommand,
    pub nav: Option<NavState>,
    pub guidance: Option<Guidance>,
    /// The position setpoint flown this step (scenario or commander).
    pub setpoint: Option<PositionSetpoint>,
    pub wrench: Option<ThrustTorque>,
    /// The controller's setpoints below the position setpoint (velocity, attitude, rates), when
    /// it ran this step (not on the ground or while disarmed).
    pub stages: Option<ControlStages>,
    pub motors: MotorCommands,
}

/// Land detector, after PX4's: while a landing descent is commanded, no vertical motion for
/// [`CONTACT_CONFIRM_S`] means ground contact (the controller then stops pushing: integrators
/// cleared, thrust to its floor, no torque); contact with low thrust and no motion for
/// [`LAND_CONFIRM_S`] more means landed.
#[derive(Debug, Clone, Copy, Default)]
struct LandDetector {
    still_since_s: Option<f64>,
    contact_since_s: Option<f64>,
}

const CONTACT_CONFIRM_S: f64 = 0.2;
const LAND_CONFIRM_S: f64 = 0.5;
/// Seconds the state must have been valid before a scenario arms: long enough for the
/// estimator to settle on the ground (heading from the magnetometer, baro offset, biases), as
/// PX4's preflight checks wait for EKF2's test ratios.
const ARM_DELAY_S: f64 = 8.0;
/// Climbing this far above the height where it armed means the vehicle has lifted off, m.
const LIFTOFF_HEIGHT_M: f64 = 0.3;
/// A landing descent below this height above the arming point counts as on the ground for the
/// estimator (its drag model does not hold through ground effect and the touch-down), m.
const LANDING_GROUND_HEIGHT_M: f64 = 1.0;

/// Airborne for the estimator: lifted off, no ground contact, and not in the last metre of a
/// landing.
fn airborne(was: bool, contact: bool, landing: bool, down_m: f64, armed_down_m: f64) -> bool {
    let height = armed_down_m - down_m;
    let near_ground = landing && height < LANDING_GROUND_HEIGHT_M;
    !contact && !near_ground && (was || height > LIFTOFF_HEIGHT_M)
}

impl LandDetector {
    /// Returns (ground contact, landed).
    fn update(&mut self, t_s: f64, nav: &NavState, thrust_n: f64, weight_n: f64) -> (bool, bool) {
        let v = nav.vel_ned_mps;
        let still = v.z.abs() < 0.25 && (v.x * v.x + v.y * v.y).sqrt() < 0.5;
        if !still {
            *self = Self::default();
            return (false, false);
        }
        let since = *self.still_since_s.get_or_insert(t_s);
        if t_s - since < CONTACT_CONFIRM_S {
            return (false, false);
        }
        if thrust_n >= 0.75 * weight_n {
            return (true, false);
        }
        let contact = *self.contact_since_s.get_or_insert(t_s);
        (true, t_s - contact >= LAND_CONFIRM_S)
    }
}

#[derive(Debug)]
pub struct Autopilot {
    params: AutopilotParams,
    airframe: Airframe,
    controller: PositionController,
    mixer: Mixer,
    source: StateSource,
    local: Option<LocalFrame>,
    estimator_score: EstimatorScore,
    truth_history: std::collections::VecDeque<(u64, Vector3<f64>)>,
    home: Option<Geodetic>,
    scenario: Option<Scenario>,
    runner: Option<ScenarioRunner>,
    status: FlightStatus,
    armed: bool,
    first_valid_s: Option<f64>,
    last_time_us: Option<u64>,
    last_saturated: bool,
    last_thrust_n: f64,
    land: LandDetector,
    score: TrackingScore,
    landed_at_s: Option<f64>,
    frame_dt_s: f64,
    last_guidance_phase: Option<Phase>,
    thrust_floor_n: f64,
    commander: Commander,
    param_store: ParamStore,
    /// The last demand was a landing descent (feeds the land detector).
    commander_landing: bool,
    last_gps: Option<GpsFix>,
    last_sensors: Option<SensorFrame>,
    last_nav: Option<NavState>,
    /// True distance from the mission path while a waypoint run is flown: max, sum of squares,
    /// samples.
    cross_track: (f64, f64, u64),
    /// The true position's distance from the waypoint run at the last step (for the log).
    last_path_deviation_m: Option<f64>,
    /// Airborne: from lift-off until ground contact or disarming (the estimator's drag model
    /// holds only in the air).
    in_air: bool,
    /// Estimated down position when the vehicle armed, m.
    armed_down_m: f64,
}

/// Seconds the estimate must have been valid before arming is allowed (settling on the ground).
const PREARM_SETTLE_S: f64 = 5.0;

/// Error building the autopilot.
#[derive(Debug, thiserror::Error)]
pub enum AutopilotError {
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
}

impl Autopilot {
    /// Builds the autopilot for a vehicle: its airframe and `[autopilot]` parameters.
    /// `controller` overrides the parameter; `home` fixes the local origin (otherwise the first
    /// valid position is the origin).
    pub fn new(
        doc: &VehicleDoc,
        controller: Option<ControllerKind>,
        state_source: Option<StateSourceKind>,
        home: Option<Geodetic>,
        scenario: Option<Scenario>,
    ) -> Result<Self, AutopilotError> {
        let mut params: AutopilotParams = doc.section("autopilot")?;
        params.validate().map_err(|(f, m)| doc.field_error(&f, m))?;
        if let Some(c) = controller {
            params.control.controller = c;
        }
        if let Some(s) = state_source {
            params.state_source = s;
        }
        Ok(Self::with_params(
            doc.airframe.clone(),
            params,
            home,
            scenario,
        ))
    }

    pub fn with_params(
        airframe: Airframe,
        params: AutopilotParams,
        home: Option<Geodetic>,
        scenario: Option<Scenario>,
    ) -> Self {
        let c = &params.control;
        let weight = airframe.weight_n();
        let rotor_max = 4.0 * airframe.max_thrust_per_rotor_n();
        let limits = ThrustLimits {
            min_n: c.min_thrust_to_weight * weight,
            max_n: (c.max_thrust_to_weight * weight).min(0.95 * rotor_max),
            max_tilt_rad: c.max_tilt_deg.to_radians(),
        };
        let inertia = Vector3::from(airframe.inertia_kgm2);
        let controller = match c.controller {
            ControllerKind::Cascade => {
                PositionController::Cascade(Cascade::new(c, airframe.mass_kg, inertia, limits))
            }
            ControllerKind::Se3 => {
                PositionController::Se3(Se3::new(c, airframe.mass_kg, inertia, limits))
            }
        };
        let mixer = Mixer::new(&airframe, c.idle_thrust_fraction, c.actuator_lead_gain);
        let source = match params.state_source {
            StateSourceKind::Eskf => {
                StateSource::Eskf(Box::new(EstimatorFrontEnd::new(params.eskf.clone(), home)))
            }
            StateSourceKind::Truth => StateSource::Truth,
        };
        Self {
            controller,
            mixer,
            source,
            local: home.map(LocalFrame::new),
            estimator_score: EstimatorScore::default(),
            truth_history: std::collections::VecDeque::new(),
            home,
            scenario,
            runner: None,
            status: FlightStatus::Waiting,
            armed: false,
            first_valid_s: None,
            last_time_us: None,
            last_saturated: false,
            last_thrust_n: 0.0,
            land: LandDetector::default(),
            score: TrackingScore::default(),
            landed_at_s: None,
            frame_dt_s: 0.004,
            last_guidance_phase: None,
            thrust_floor_n: limits.min_n,
            commander: Commander::new(NavParams::default()),
            param_store: ParamStore::default(),
            commander_landing: false,
            last_gps: None,
            last_sensors: None,
            last_nav: None,
            cross_track: (0.0, 0.0, 0),
            last_path_deviation_m: None,
            in_air: false,
            armed_down_m: 0.0,
            airframe,
            params,
        }
    }

    /// One step for the frame at `input.sensors.time_us`.
    pub fn step(&mut self, input: &StepInput<'_>) -> StepOutput {
        let t_us = input.sensors.time_us;
        let dt = match self.last_time_us {
            Some(prev) if t_us > prev => (t_us - prev) as f64 * 1e-6,
            _ => self.frame_dt_s,
        };
        if let Some(prev) = self.last_time_us {
            if t_us > prev {
                self.frame_dt_s = dt;
            }
        }
        self.last_time_us = Some(t_us);
        let t_s = t_us as f64 * 1e-6;

        let nav = self.nav_state(input);
        self.score_estimate(input, nav.as_ref());
        let true_pos = input
            .truth
            .and_then(|tr| self.local.map(|l| l.to_ned(&tr.position)));

        let off = |this: &mut Self, nav| {
            this.in_air = false;
            let motors = this.mixer.off(dt);
            StepOutput {
                command: ActuatorCommand {
                    time_us: t_us,
                    motors: motors.motors,
                    armed: false,
                },
                nav,
                guidance: None,
                setpoint: None,
                wrench: None,
                stages: None,
                motors,
            }
        };
        self.last_sensors = Some(*input.sensors);
        if let Some(g) = input.gps {
            self.last_gps = Some(*g);
        }
        let Some(nav) = nav else {
            return off(self, None);
        };
        self.last_nav = Some(nav);
        if self.scenario.is_none() {
            return self.step_commander(t_us, dt, nav, true_pos);
        }
        if self.status == FlightStatus::Landed {
            return off(self, Some(nav));
        }

        // Commander: arm once the state has been valid for a moment and there is a plan.
        let first = *self.first_valid_s.get_or_insert(t_s);
        if !self.armed {
            match &self.scenario {
                Some(s) if t_s - first >= ARM_DELAY_S => {
                    self.runner = Some(ScenarioRunner::start(
                        s.clone(),
                        self.params.scenario.clone(),
                        t_s,
                        &nav,
                    ));
                    self.armed = true;
                    self.armed_down_m = nav.pos_ned_m.z;
                    self.status = FlightStatus::Flying;
                    self.controller.reset();
                }
                _ => return off(self, Some(nav)),
            }
        }

        let landing = self.last_guidance_phase == Some(Phase::Land);
        let (contact, landed) = if landing {
            self.land
                .update(t_s, &nav, self.last_thrust_n, self.airframe.weight_n())
        } else {
            (false, false)
        };
        self.in_air = airborne(
            self.in_air,
            contact,
            landing,
            nav.pos_ned_m.z,
            self.armed_down_m,
        );
        let runner = self.runner.as_mut().expect("armed with a runner");
        let guidance = runner.update(t_s, landed);
        self.last_guidance_phase = Some(guidance.phase);
        if let Some(tp) = true_pos {
            if guidance.phase == Phase::Land && guidance.new_step.is_none() {
                self.score.finish_step();
            }
            self.score.record(
                t_s,
                &tp,
                &guidance.setpoint.pos_ned_m,
                guidance.scored,
                guidance.new_step,
            );
        }
        if guidance.phase == Phase::Done {
            self.armed = false;
            self.status = FlightStatus::Landed;
            self.landed_at_s = Some(t_s);
            return off(self, Some(nav));
        }

        let (wrench, stages) = if contact {
            // On the ground: stop pushing against it.
            self.controller.reset();
            let floor = ThrustTorque {
                torque_frd_nm: Vector3::zeros(),
                thrust_n: self.thrust_floor_n,
            };
            (floor, None)
        } else {
            let w = self
                .controller
                .update(&nav, &guidance.setpoint, dt, self.last_saturated);
            (w, self.controller.stages())
        };
        let motors = self.mixer.mix(&wrench, dt);
        self.last_saturated = motors.saturated;
        self.last_thrust_n = wrench.thrust_n;
        StepOutput {
            command: ActuatorCommand {
                time_us: t_us,
                motors: motors.motors,
                armed: true,
            },
            nav: Some(nav),
            guidance: Some(guidance),
            setpoint: Some(guidance.setpoint),
            wrench: Some(wrench),
            stages,
            motors,
        }
    }

    /// The ground-station path: the commander decides arming, modes and setpoints.
    fn step_commander(
        &mut self,
        t_us: u64,
        dt: f64,
        nav: NavState,
        true_pos: Option<Vector3<f64>>,
    ) -> StepOutput {
        let t_s = t_us as f64 * 1e-6;
        let local = self.local.unwrap_or_else(|| {
            LocalFrame::new(Geodetic {
                lat_deg: 0.0,
                lon_deg: 0.0,
                alt_amsl_m: 0.0,
            })
        });
        let valid = match &self.source {
            StateSource::Eskf(est) => est.health().valid,
            StateSource::Truth => true,
        };
        if valid {
            self.first_valid_s.get_or_insert(t_s);
        }
        let prearm = self.prearm_failure(t_s);
        let (contact, landed) = if self.commander_landing {
            self.land
                .update(t_s, &nav, self.last_thrust_n, self.airframe.weight_n())
        } else {
            self.land = LandDetector::default();
            (false, false)
        };
        let was_armed = self.commander.armed();
        let demand = self.commander.update(
            t_s,
            &nav,
            &StepContext {
                local: &local,
                prearm_failure: prearm.as_deref(),
                landed,
            },
        );
        self.last_path_deviation_m = true_pos.and_then(|tp| self.commander.path_deviation_m(&tp));
        if let Some(d) = self.last_path_deviation_m {
            let c = &mut self.cross_track;
            c.0 = c.0.max(d);
            c.1 += d * d;
            c.2 += 1;
        }
        self.armed = self.commander.armed();
        if self.armed && !was_armed {
            self.controller.reset();
            self.armed_down_m = nav.pos_ned_m.z;
        }
        self.in_air = self.armed
            && airborne(
                self.in_air,
                contact,
                self.commander_landing,
                nav.pos_ned_m.z,
                self.armed_down_m,
            );
        if was_armed && !self.armed {
            self.landed_at_s = Some(t_s);
        }
        self.status = if self.armed {
            FlightStatus::Flying
        } else if self.landed_at_s.is_some() {
            FlightStatus::Landed
        } else {
            FlightStatus::Waiting
        };
        let (wrench, setpoint, armed) = match demand {
            Demand::Off => {
                self.commander_landing = false;
                (None, None, false)
            }
            Demand::Idle => {
                self.commander_landing = false;
                self.controller.reset();
                let w = ThrustTorque {
                    torque_frd_nm: Vector3::zeros(),
                    thrust_n: 0.0,
                };
                (Some(w), None, true)
            }
            Demand::Fly { setpoint, landing } => {
                self.commander_landing = landing;
                let w = if contact {
                    self.controller.reset();
                    ThrustTorque {
                        torque_frd_nm: Vector3::zeros(),
                        thrust_n: self.thrust_floor_n,
                    }
                } else {
                    self.controller
                        .update(&nav, &setpoint, dt, self.last_saturated)
                };
                if let Some(tp) = true_pos {
                    self.score.record(t_s, &tp, &setpoint.pos_ned_m, true, None);
                }
                (Some(w), Some(setpoint), true)
            }
        };
        let stages = match (&demand, contact) {
            (Demand::Fly { .. }, false) => self.controller.stages(),
            _ => None,
        };
        let motors = match &wrench {
            Some(w) => self.mixer.mix(w, dt),
            None => self.mixer.off(dt),
        };
        self.last_saturated = motors.saturated;
        self.last_thrust_n = wrench.map_or(0.0, |w| w.thrust_n);
        StepOutput {
            command: ActuatorCommand {
                time_us: t_us,
                motors: motors.motors,
                armed,
            },
            nav: Some(nav),
            guidance: None,
            setpoint,
            stages,
            wrench,
            motors,
        }
    }

    /// Why arming would be refused now, in words a pilot can act on; `None` when ready.
    pub fn prearm_failure(&self, t_s: f64) -> Option<String> {
        if let StateSource::Eskf(est) = &self.source {
            let h = est.health();
            let missing: Vec<&str> = [
                (h.imu, "IMU"),
                (h.aligned, "alignment"),
                (h.gps, "GPS"),
                (h.baro, "barometer"),
                (h.mag, "magnetometer"),
            ]
            .iter()
            .filter(|(ok, _)| !ok)
            .map(|(_, n)| *n)
            .collect();
            if !missing.is_empty() {
                return Some(format!(
                    "estimator not ready ({} not healthy)",
                    missing.join(", ")
                ));
            }
            if !h.valid {
                return Some("estimator not ready (position not yet valid)".into());
            }
        }
        let Some(first) = self.first_valid_s else {
            return Some("no valid position yet".into());
        };
        if t_s - first < PREARM_SETTLE_S {
            return Some(format!(
                "estimator settling ({:.0} s left)",
                (PREARM_SETTLE_S - (t_s - first)).ceil()
            ));
        }
        None
    }

    /// The commander (modes, arming, mission), for the ground-station side.
    pub fn commander(&self) -> &Commander {
        &self.commander
    }

    pub fn commander_mut(&mut self) -> &mut Commander {
        &mut self.commander
    }

    pub fn param_store(&self) -> &ParamStore {
        &self.param_store
    }

    /// Sets a parameter and applies it; returns its index.
    pub fn set_param(
        &mut self,
        name: &str,
        value: f32,
    ) -> Result<usize, crate::commander::params::ParamError> {
        let i = self.param_store.set(name, value)?;
        self.commander
            .set_params(NavParams::from_store(&self.param_store));
        Ok(i)
    }

    /// Replaces all parameter values (loaded from the data directory).
    pub fn load_params(&mut self, store: ParamStore) {
        self.param_store = store;
        self.commander
            .set_params(NavParams::from_store(&self.param_store));
    }

    /// The latest navigation state (what the controllers flew on).
    pub fn nav(&self) -> Option<&NavState> {
        self.last_nav.as_ref()
    }

    /// Simulation time of the latest step.
    pub fn time_us(&self) -> Option<u64> {
        self.last_time_us
    }

    /// [`Self::prearm_failure`] at the latest step's time.
    pub fn prearm_failure_now(&self) -> Option<String> {
        self.prearm_failure(self.last_time_us.unwrap_or(0) as f64 * 1e-6)
    }

    /// Collective thrust of the latest step as a fraction of the rotors' maximum.
    pub fn throttle_fraction(&self) -> f64 {
        if !self.armed {
            return 0.0;
        }
        let max = 4.0 * self.airframe.max_thrust_per_rotor_n();
        (self.last_thrust_n / max).clamp(0.0, 1.0)
    }

    /// Max and RMS of the true distance from the mission path over the waypoint runs flown
    /// (None before any).
    /// The commander's deviation from the waypoint run being flown, with the true position's
    /// distance from the planned path at the last step (`None` without ground truth).
    pub fn cross_track_now(&self) -> Option<(crate::navigation::mission::CrossTrack, Option<f64>)> {
        self.commander
            .cross_track()
            .map(|c| (*c, self.last_path_deviation_m))
    }

    pub fn cross_track_summary(&self) -> Option<(f64, f64)> {
        let (max, sumsq, n) = self.cross_track;
        (n > 0).then(|| (max, (sumsq / n as f64).sqrt()))
    }

    pub fn last_gps(&self) -> Option<&GpsFix> {
        self.last_gps.as_ref()
    }

    pub fn last_sensors(&self) -> Option<&SensorFrame> {
        self.last_sensors.as_ref()
    }

    fn nav_state(&mut self, input: &StepInput<'_>) -> Option<NavState> {
        match &mut self.source {
            StateSource::Truth => {
                let tr = input.truth?;
                let local = *self
                    .local
                    .get_or_insert_with(|| LocalFrame::new(tr.position));
                self.home.get_or_insert(tr.position);
                Some(NavState {
                    time_us: tr.time_us,
                    pos_ned_m: local.to_ned(&tr.position),
                    vel_ned_mps: tr.vel_ned_mps,
                    attitude: tr.attitude,
                    rates_frd_radps: tr.rates_frd_radps,
                })
            }
            StateSource::Eskf(est) => {
                est.set_in_air(self.in_air);
                let nav = est.step(input.sensors, input.gps);
                if self.local.is_none() {
                    self.local = est.local_frame().copied();
                }
                nav
            }
        }
    }

    /// Scores the estimate and the raw GPS against truth.
    fn score_estimate(&mut self, input: &StepInput<'_>, nav: Option<&NavState>) {
        let (Some(tr), Some(local)) = (input.truth, self.local) else {
            return;
        };
        let true_pos = local.to_ned(&tr.position);
        self.truth_history.push_back((tr.time_us, true_pos));
        while self
            .truth_history
            .front()
            .is_some_and(|(t, _)| tr.time_us.saturating_sub(*t) > TRUTH_HISTORY_US)
        {
            self.truth_history.pop_front();
        }
        if let StateSource::Eskf(_) = self.source {
            if let Some(n) = nav {
                self.estimator_score.record_estimate(
                    &n.pos_ned_m,
                    &n.attitude,
                    &true_pos,
                    &tr.attitude,
                );
            }
            if let Some(g) = input.gps {
                if let Some((_, p)) = self.truth_history.iter().find(|(t, _)| *t == g.time_us) {
                    self.estimator_score
                        .record_gps(&local.to_ned(&g.position), p);
                }
            }
        }
    }

    /// Forget everything time-dependent (the simulator restarted: time went backwards).
    pub fn reset(&mut self) {
        let fresh = Self::with_params(
            self.airframe.clone(),
            self.params.clone(),
            self.home,
            self.scenario.clone(),
        );
        let mission = self.commander.mission_items().to_vec();
        let store = self.param_store.clone();
        *self = fresh;
        self.load_params(store);
        self.commander.set_mission(mission);
    }

    /// The local NED frame (set by the home, or the first valid position).
    pub fn local_frame(&self) -> Option<&LocalFrame> {
        self.local.as_ref()
    }

    pub fn status(&self) -> FlightStatus {
        self.status
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    pub fn score(&self) -> ScoreSummary {
        let mut s = self.score.clone();
        s.finish_step();
        s.summary()
    }

    pub fn controller(&self) -> ControllerKind {
        self.controller.kind()
    }

    /// `"eskf"` or `"truth"`.
    pub fn state_source(&self) -> &'static str {
        self.params.state_source.name()
    }

    /// The estimator's accuracy against truth (empty when flying on truth).
    pub fn estimator_score(&self) -> EstimatorSummary {
        self.estimator_score.summary()
    }

    /// The estimator's input and fusion counters (None when flying on truth).
    pub fn estimator_stats(&self) -> Option<EstimatorStats> {
        self.estimator().map(EstimatorFrontEnd::stats)
    }

    /// The estimator front-end, for logs (None when flying on truth).
    pub fn estimator(&self) -> Option<&EstimatorFrontEnd> {
        match &self.source {
            StateSource::Eskf(e) => Some(e),
            StateSource::Truth => None,
        }
    }

    pub fn landed_at_s(&self) -> Option<f64> {
        self.landed_at_s
    }

    pub fn scenario_name(&self) -> Option<&'static str> {
        self.scenario.as_ref().map(|s| s.name)
    }

    /// The scenario flown on its own, if any (its legs, for logs).
    pub fn scenario(&self) -> Option<&Scenario> {
        self.scenario.as_ref()
    }

    pub fn params(&self) -> &AutopilotParams {
        &self.params
    }

    /// A hold setpoint at the current position (for tests that drive the controller directly).
    pub fn hold_here(nav: &NavState) -> PositionSetpoint {
        let (_, _, yaw) = nav.attitude.euler_angles();
        PositionSetpoint::hold(nav.pos_ned_m, yaw)
    }
}
