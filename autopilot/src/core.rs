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

use crate::control::cascade::Cascade;
use crate::control::mixer::Mixer;
use crate::control::se3::Se3;
use crate::control::{ControllerKind, PositionController, ThrustLimits};
use crate::estimation::eskf::frontend::EstimatorStats;
use crate::estimation::eskf::EstimatorFrontEnd;
use crate::navigation::scenario::{Guidance, Phase, ScenarioRunner};
use crate::params::{AutopilotParams, StateSourceKind};
use crate::score::{EstimatorScore, EstimatorSummary, ScoreSummary, TrackingScore};
use crate::types::{MotorCommands, NavState, PositionSetpoint, ThrustTorque};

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
    pub wrench: Option<ThrustTorque>,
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
    /// Airborne: from lift-off until ground contact or disarming (the estimator's drag model
    /// holds only in the air).
    in_air: bool,
    /// Estimated down position when the vehicle armed, m.
    armed_down_m: f64,
}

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
                wrench: None,
                motors,
            }
        };
        let Some(nav) = nav else {
            return off(self, None);
        };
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
        self.in_air =
            !contact && (self.in_air || nav.pos_ned_m.z < self.armed_down_m - LIFTOFF_HEIGHT_M);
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

        let wrench = if contact {
            // On the ground: stop pushing against it.
            self.controller.reset();
            ThrustTorque {
                torque_frd_nm: Vector3::zeros(),
                thrust_n: self.thrust_floor_n,
            }
        } else {
            self.controller
                .update(&nav, &guidance.setpoint, dt, self.last_saturated)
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
            wrench: Some(wrench),
            motors,
        }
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
        *self = fresh;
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

    pub fn params(&self) -> &AutopilotParams {
        &self.params
    }

    /// A hold setpoint at the current position (for tests that drive the controller directly).
    pub fn hold_here(nav: &NavState) -> PositionSetpoint {
        let (_, _, yaw) = nav.attitude.euler_angles();
        PositionSetpoint::hold(nav.pos_ned_m, yaw)
    }
}
