//! The autopilot's pure core: stepped once per simulator frame with that frame's inputs and
//! simulation time, it returns the motor commands answering the frame. No clocks, no sockets.
//!
//! One path per step, whoever flies the vehicle (a ground station's mission or commands, or
//! the autopilot's own scenario option): state source -> commander (arming, modes, failsafes;
//! the land detector) -> position controller -> mixer.
//!
//! State source: the error-state EKF on the simulated sensors ([`EstimatorFrontEnd`]); under
//! the debug parameter `state_source = "truth"` the simulator's ground truth instead (the
//! summary then says `"estimator": "truth"`). Otherwise the core never reads the truth: the
//! shell scores the flight with it ([`crate::score::FlightScore`]).

use link::airframe::{Airframe, VehicleDoc, VehicleError};
use link::geo::{Geodetic, LocalFrame};
use link::hil::{ActuatorCommand, GpsFix, SensorFrame};
use link::vision::StereoCamera;
use missions::item::{MissionType, Plan};
use missions::scenario::Scenario;
use missions::world::World;
use nalgebra::Vector3;

use crate::commander::{Aiding, Commander, Demand, StepContext};
use crate::control::cascade::Cascade;
use crate::control::mixer::Mixer;
use crate::control::se3::Se3;
use crate::control::{ControllerKind, PositionController, ThrustLimits};
use crate::estimation::eskf::frontend::EstimatorStats;
use crate::estimation::eskf::EstimatorFrontEnd;
use crate::navigation::planning::explore::LocalMap;
use crate::navigation::planning::route::RoutePlanner;
use crate::navigation::planning::PlanError;
use crate::params::{AutopilotParams, ControlParams, ParamStore, SavedParams, StateSourceKind};
use crate::types::{ControlStages, MotorCommands, NavState, PositionSetpoint, ThrustTorque};
use crate::vehicle::{CommandOutcome, FlightMode, Severity, VehicleCommand, VehicleEvent};

pub use crate::step::{FlightStatus, StepInput, StepOutput};

/// Where the controllers' state comes from.
#[derive(Debug)]
enum StateSource {
    Eskf(Box<EstimatorFrontEnd>),
    Truth,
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
    /// Returns (ground contact, landed). Without a valid horizontal estimate (the
    /// position-loss descent) the horizontal speed is not looked at, as PX4's land detector
    /// ignores an invalid one: a dead-reckoned velocity drifts and would keep the vehicle
    /// "moving" on the ground for ever.
    fn update(
        &mut self,
        t_s: f64,
        nav: &NavState,
        thrust_n: f64,
        weight_n: f64,
        horizontal_valid: bool,
    ) -> (bool, bool) {
        let v = nav.vel_ned_mps;
        let still = v.z.abs() < 0.25 && (!horizontal_valid || (v.x * v.x + v.y * v.y).sqrt() < 0.5);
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

/// The navigation's parameters for `airframe`: with its hover thrust and thrust ceiling (the
/// stick modes' throttle).
fn nav_params(p: &AutopilotParams, airframe: &Airframe) -> crate::navigation::NavParams {
    let ceiling_n = ThrustLimits::for_airframe(airframe, &p.control).max_n;
    crate::navigation::NavParams {
        hover_thrust: airframe.weight_n() / ceiling_n,
        ceiling_thrust: ceiling_n / (4.0 * airframe.max_thrust_per_rotor_n()),
        ..p.nav_params()
    }
}

/// A battery reading older than this is none (the simulator stopped sending it), us.
pub const BATTERY_TIMEOUT_US: u64 = 5_000_000;

#[derive(Debug)]
pub struct Autopilot {
    params: AutopilotParams,
    airframe: Airframe,
    controller: PositionController,
    mixer: Mixer,
    source: StateSource,
    local: Option<LocalFrame>,
    home: Option<Geodetic>,
    /// The autopilot's scenario option: its mission is loaded and started by itself.
    scenario: Option<ScenarioStart>,
    /// The obstacle world planned around (placed at the local origin).
    world: Option<World>,
    /// The stereo camera's geometry (the vehicle file's `[camera]`), for vision aiding.
    camera: StereoCamera,
    status: FlightStatus,
    first_valid_s: Option<f64>,
    last_time_us: Option<u64>,
    last_saturated: bool,
    last_thrust_n: f64,
    land: LandDetector,
    landed_at_s: Option<f64>,
    frame_dt_s: f64,
    thrust_floor_n: f64,
    commander: Commander,
    param_store: ParamStore,
    /// The last demand was a landing descent (feeds the land detector).
    landing: bool,
    last_gps: Option<GpsFix>,
    /// The latest battery reading and its frame time, us.
    last_battery: Option<(u64, link::battery::BatteryReading)>,
    /// The motor commands of the latest step, 0..1.
    last_motors: [f64; 4],
    /// The accelerometer's vibration and clipping (MAVLink VIBRATION).
    vibration: crate::vibration::VibrationMeter,
    last_sensors: Option<SensorFrame>,
    /// The latest magnetometer and barometer readings (they do not come every frame).
    last_mag_gauss: Option<Vector3<f64>>,
    last_baro: Option<link::hil::BaroSample>,
    last_nav: Option<NavState>,
    /// Airborne: from lift-off until ground contact or disarming (the estimator's drag model
    /// holds only in the air).
    in_air: bool,
    /// Disarmed or in ground contact: the estimator may fuse zero velocity.
    at_rest: bool,
    /// Estimated down position when the vehicle armed, m.
    armed_down_m: f64,
}

/// Seconds the estimate must have been valid before arming is allowed (settling on the ground).
const PREARM_SETTLE_S: f64 = 5.0;

/// The autopilot's scenario option: a bring-up scenario is a mission the autopilot loads and
/// starts by itself, as a ground station would (mission mode, arm), once the estimate has been
/// valid for [`ARM_DELAY_S`]; a refused arming is said and tried again every second. Once per
/// process start (a reset starts it again).
#[derive(Debug, Clone)]
struct ScenarioStart {
    scenario: Scenario,
    loaded: bool,
    next_try_s: f64,
    started: bool,
}

impl ScenarioStart {
    fn new(scenario: Scenario) -> Self {
        Self {
            scenario,
            loaded: false,
            next_try_s: 0.0,
            started: false,
        }
    }

    /// Between two steps, as a ground station's commands are.
    fn step(&mut self, t_s: f64, first_valid_s: Option<f64>, c: &mut Commander) {
        if self.started || t_s < self.next_try_s {
            return;
        }
        if first_valid_s.is_none_or(|f| t_s - f < ARM_DELAY_S) {
            return;
        }
        let (Some(nav), Some(local)) = (c.nav().copied(), c.local_frame().copied()) else {
            return;
        };
        if !self.loaded {
            self.loaded = true;
            // From where it stands: the home arming sets.
            let origin = local.to_geodetic(&nav.pos_ned_m);
            let items = self.scenario.mission(&origin);
            let (name, n) = (self.scenario.name, items.len());
            c.say(
                Severity::Info,
                format!("Scenario {name}: mission of {n} items loaded; starting it"),
            );
            c.set_mission(items);
            c.command(VehicleCommand::SetMode(FlightMode::Mission));
        }
        match c.command(VehicleCommand::Arm { force: false }) {
            CommandOutcome::Accepted => self.started = true,
            CommandOutcome::Denied(why)
            | CommandOutcome::TemporarilyRejected(why)
            | CommandOutcome::Failed(why) => {
                let name = self.scenario.name;
                c.say(Severity::Warning, format!("Scenario {name}: {why}"));
                self.next_try_s = t_s + 1.0;
            }
        }
    }
}

/// 1-sigma of the position a GPS-denied alignment starts from (the vehicle stands where the
/// world's start or home says, give or take its placement), m.
const INITIAL_POSITION_SIGMA_M: f64 = 0.3;

/// Error building the autopilot.
#[derive(Debug, thiserror::Error)]
pub enum AutopilotError {
    #[error(transparent)]
    Vehicle(#[from] VehicleError),
}

impl Autopilot {
    /// Builds the autopilot for a vehicle: its airframe and `[autopilot]` parameters.
    /// `controller` overrides the parameter; `home` fixes the local origin (otherwise the first
    /// valid position is the origin); `scenario` is flown by itself (see [`ScenarioStart`]).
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
        let camera: StereoCamera = doc.section("camera")?;
        camera.validate().map_err(|(f, m)| doc.field_error(&f, m))?;
        let mut ap = Self::with_params(doc.airframe.clone(), params, home, scenario);
        ap.set_camera(camera);
        Ok(ap)
    }

    /// The stereo camera whose frames the ES-EKF fuses (`EKF2_EV_CTRL`).
    pub fn set_camera(&mut self, camera: StereoCamera) {
        self.camera = camera;
        self.configure_vision();
    }

    /// Gives the estimator the camera, the landmarks of the world (the ground's without one)
    /// and where the vehicle stands at the start (for a GPS-denied alignment): below the
    /// world's start, on the floor or a block's top, as the simulator places it; else home.
    fn configure_vision(&mut self) {
        let StateSource::Eskf(est) = &mut self.source else {
            return;
        };
        est.set_vision(
            self.camera.clone(),
            missions::landmarks::LandmarkMap::stock(self.world.as_ref()),
        );
        let start = self
            .world
            .as_ref()
            .and_then(|w| {
                let s = w.start_ned_m?;
                let ground =
                    missions::world::ground_below(w.blocks.iter().map(|b| &b.aabb), &s, 1e-9, 0.0)
                        .1;
                Some(Vector3::new(s.x, s.y, ground))
            })
            .unwrap_or_else(Vector3::zeros);
        est.set_initial_position(start, INITIAL_POSITION_SIGMA_M);
    }

    pub fn with_params(
        airframe: Airframe,
        params: AutopilotParams,
        home: Option<Geodetic>,
        scenario: Option<Scenario>,
    ) -> Self {
        let c = &params.control;
        let limits = ThrustLimits::for_airframe(&airframe, c);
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
        let mut ap = Self {
            controller,
            mixer,
            source,
            local: home.map(LocalFrame::new),
            home,
            scenario: scenario.map(ScenarioStart::new),
            world: None,
            camera: StereoCamera::default(),
            status: FlightStatus::Waiting,
            first_valid_s: None,
            last_time_us: None,
            last_saturated: false,
            last_thrust_n: 0.0,
            land: LandDetector::default(),
            landed_at_s: None,
            frame_dt_s: 0.004,
            thrust_floor_n: limits.min_n,
            commander: Commander::new(nav_params(&params, &airframe), params.commander),
            param_store: ParamStore::new(params.clone()),
            landing: false,
            last_gps: None,
            last_battery: None,
            last_motors: [0.0; 4],
            vibration: crate::vibration::VibrationMeter::default(),
            last_sensors: None,
            last_mag_gauss: None,
            last_baro: None,
            last_nav: None,
            in_air: false,
            at_rest: true,
            armed_down_m: 0.0,
            airframe,
            params,
        };
        ap.commander.set_route_planner(RoutePlanner::new(
            None,
            ap.airframe.collision_radius_m(),
            ap.params.planning,
        ));
        ap.apply_params();
        ap
    }

    /// An obstacle world to plan every leg around, its origin at the local origin (home when
    /// one was given, else the first position; `sitl` gives both processes the same home).
    pub fn set_world(&mut self, world: World) {
        let route = RoutePlanner::new(
            Some((&world, Vector3::zeros())),
            self.airframe.collision_radius_m(),
            self.param_store.params().planning,
        );
        self.commander.set_route_planner(route);
        self.world = Some(world);
        self.configure_vision();
    }

    pub fn world(&self) -> Option<&World> {
        self.world.as_ref()
    }

    /// Explore a world known only by its `bounds` (NED from the local origin): the range
    /// sensor's scans build the map mission waypoints are flown on with online replanning.
    pub fn set_explore(&mut self, bounds: missions::world::Aabb) -> Result<(), PlanError> {
        let params = self
            .param_store
            .params()
            .planning
            .explore(self.airframe.collision_radius_m());
        self.commander.set_explore(LocalMap::new(bounds, params)?);
        Ok(())
    }

    /// One step for the frame at `input.sensors.time_us`: state source -> commander (modes,
    /// arming, failsafes; the land detector) -> position controller -> mixer.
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
        self.last_sensors = Some(*input.sensors);
        self.vibration.step(&input.sensors.accel_frd_mps2);
        if let Some(m) = input.sensors.mag_frd_gauss {
            self.last_mag_gauss = Some(m);
        }
        if let Some(b) = input.sensors.baro {
            self.last_baro = Some(b);
        }
        if let Some(g) = input.gps {
            self.last_gps = Some(*g);
        }
        if let Some(b) = input.battery {
            self.last_battery = Some((t_us, *b));
        }
        let Some(nav) = nav else {
            self.in_air = false;
            self.at_rest = true;
            let motors = self.mixer.off(dt);
            return self.output(t_us, None, None, None, None, motors);
        };
        self.last_nav = Some(nav);
        let local = self.local.unwrap_or_else(|| {
            LocalFrame::new(Geodetic {
                lat_deg: 0.0,
                lon_deg: 0.0,
                alt_amsl_m: 0.0,
            })
        });
        // The estimator's health, once per step: the arming clock, the land detector and the
        // commander's failsafes all read it.
        let aiding = match &self.source {
            StateSource::Eskf(est) => {
                let h = est.health();
                Aiding {
                    position: h.valid,
                    gps: h.gps,
                    faults: h.faults,
                }
            }
            StateSource::Truth => Aiding::FULL,
        };
        if aiding.position {
            self.first_valid_s.get_or_insert(t_s);
        }
        let prearm = self.prearm_failure(t_s);
        let (contact, landed) = if self.landing {
            self.land.update(
                t_s,
                &nav,
                self.last_thrust_n,
                self.airframe.weight_n(),
                aiding.position,
            )
        } else {
            self.land = LandDetector::default();
            (false, false)
        };
        let pos_sigma_m = match &self.source {
            StateSource::Eskf(est) => est.eskf().map_or(0.0, |e| e.worst_position_sigma_m()),
            StateSource::Truth => 0.0,
        };
        if let (Some(scan), Some(map)) = (input.scan, self.commander.explore_map_mut()) {
            map.insert_scan(scan, &nav.pos_ned_m, &nav.attitude);
        }
        let battery = self.battery_now(t_us).copied();
        let was_armed = self.commander.armed();
        let demand = self.commander.update(
            t_s,
            &nav,
            &StepContext {
                local: &local,
                prearm_failure: prearm.as_deref(),
                landed,
                pos_sigma_m,
                aiding,
                battery_remaining: battery.map(|b| b.remaining),
                battery_draw: battery.map(|b| crate::commander::flight_time::BatteryDraw {
                    current_a: b.current_a,
                    consumed_mah: b.consumed_mah,
                }),
                motors: self.last_motors,
            },
        );
        let armed = self.commander.armed();
        if armed && !was_armed {
            self.controller.reset();
            self.armed_down_m = nav.pos_ned_m.z;
        }
        // At rest for the estimator's zero-velocity fusion: disarmed, or the land detector's
        // ground contact (PX4's EKF2 takes vehicle_at_rest from its land detector).
        self.at_rest = !armed || contact || landed;
        self.in_air = armed
            && airborne(
                self.in_air,
                contact,
                self.landing,
                nav.pos_ned_m.z,
                self.armed_down_m,
            );
        if was_armed && !armed && !self.commander.terminated() {
            self.landed_at_s = Some(t_s);
        }
        self.status = if armed {
            FlightStatus::Flying
        } else if self.commander.terminated() {
            FlightStatus::Terminated
        } else if self.landed_at_s.is_some() {
            FlightStatus::Landed
        } else {
            FlightStatus::Waiting
        };
        let (wrench, setpoint) = match demand {
            Demand::Off => {
                self.landing = false;
                (None, None)
            }
            Demand::Idle => {
                self.landing = false;
                self.controller.reset();
                let w = ThrustTorque {
                    torque_frd_nm: Vector3::zeros(),
                    thrust_n: 0.0,
                };
                (Some(w), None)
            }
            Demand::Fly { setpoint, landing } => {
                self.landing = landing;
                let w = if contact {
                    // On the ground: stop pushing against it.
                    self.controller.reset();
                    ThrustTorque {
                        torque_frd_nm: Vector3::zeros(),
                        thrust_n: self.thrust_floor_n,
                    }
                } else {
                    self.controller
                        .update(&nav, &setpoint, dt, self.last_saturated)
                };
                (Some(w), Some(setpoint))
            }
            Demand::Attitude {
                setpoint: a,
                landing,
            } => {
                self.landing = landing;
                let rotors = 4.0 * self.airframe.max_thrust_per_rotor_n();
                let thrust_n = (a.thrust * rotors).clamp(self.thrust_floor_n, rotors);
                let w = self.controller.attitude_rates(
                    &nav,
                    a.attitude,
                    &a.body_rates_radps,
                    thrust_n,
                    dt,
                    self.last_saturated,
                );
                (Some(w), None)
            }
        };
        let stages = match (&demand, contact) {
            (Demand::Fly { .. }, false) => self.controller.stages(),
            _ => None,
        };
        let mut motors = match &wrench {
            Some(w) => self.mixer.mix(w, dt),
            None => self.mixer.off(dt),
        };
        self.last_saturated = motors.saturated;
        self.last_motors = motors.motors;
        if demand == Demand::Idle {
            // Idle on the ground is the rotors' floor by request, not a saturation to report
            // (the controller, reset meanwhile, still starts from the floor).
            motors.saturated = false;
        }
        self.last_thrust_n = wrench.map_or(0.0, |w| w.thrust_n);
        if let Some(s) = &mut self.scenario {
            s.step(t_s, self.first_valid_s, &mut self.commander);
        }
        self.output(t_us, Some(nav), setpoint, wrench, stages, motors)
    }

    fn output(
        &self,
        t_us: u64,
        nav: Option<NavState>,
        setpoint: Option<PositionSetpoint>,
        wrench: Option<ThrustTorque>,
        stages: Option<ControlStages>,
        motors: MotorCommands,
    ) -> StepOutput {
        let armed = wrench.is_some();
        StepOutput {
            command: ActuatorCommand {
                time_us: t_us,
                motors: motors.motors,
                armed,
            },
            nav,
            setpoint,
            landing: setpoint.is_some() && self.landing,
            wrench,
            stages,
            motors,
            mode: self.commander.mode(),
            status: self.status,
            cross_track: self.commander.cross_track().copied(),
        }
    }

    /// Why arming would be refused now, in words a pilot can act on; `None` when ready.
    pub fn prearm_failure(&self, t_s: f64) -> Option<String> {
        if let StateSource::Eskf(est) = &self.source {
            let h = est.health();
            let failed: Vec<String> = h
                .faults
                .iter()
                .filter_map(|(name, f)| f.map(|f| format!("{name} {}", f.describe(name))))
                .collect();
            if !failed.is_empty() {
                return Some(format!("sensor failure: {}", failed.join(", ")));
            }
            // Position aiding: GPS, or the stereo camera once its frames arrive.
            let aiding = if est.stats().vision.frames > 0 {
                "GPS or vision"
            } else {
                "GPS"
            };
            let missing: Vec<&str> = [
                (h.imu, "IMU"),
                (h.aligned, "alignment"),
                (h.gps || h.vision || h.at_rest, aiding),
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

    /// The commander (modes, arming, mission), read-only.
    pub fn commander(&self) -> &Commander {
        &self.commander
    }

    /// A ground station's command, applied between two steps.
    pub fn command(&mut self, cmd: VehicleCommand) -> CommandOutcome {
        self.commander.command(cmd)
    }

    /// An offboard setpoint from a ground station or companion, between two steps.
    pub fn offboard_setpoint(
        &mut self,
        input: &crate::vehicle::OffboardInput,
    ) -> Result<(), String> {
        self.commander
            .offboard_setpoint(input)
            .map_err(|e| format!("setpoint refused: {e}"))
    }

    /// Failures a ground station injected, for the simulator (sent with the next answer).
    pub fn take_sim_faults(&mut self) -> Vec<crate::vehicle::SimFault> {
        self.commander.take_sim_faults()
    }

    /// A ground station's FOLLOW_TARGET, between two steps.
    pub fn follow_target(&mut self, position: link::geo::Geodetic, vel_ned_mps: Vector3<f64>) {
        self.commander.follow_target_input(position, vel_ned_mps);
    }

    /// A ground station's sticks (MANUAL_CONTROL), between two steps.
    pub fn manual_input(&mut self, sticks: crate::navigation::modes::manual::Sticks) {
        self.commander.manual_input(sticks);
    }

    /// An offboard attitude or body-rate setpoint, between two steps.
    pub fn offboard_attitude(&mut self, a: &crate::vehicle::OffboardAttitude) {
        self.commander.offboard_attitude(a);
    }

    /// What the vehicle said since the last call (for ground stations, the log, the console).
    pub fn drain_events(&mut self) -> Vec<VehicleEvent> {
        self.commander.drain_events()
    }

    /// A plan's list of `kind` became the vehicle's (an upload, a clear, a restart's reload).
    pub fn install_plan(&mut self, kind: MissionType, plan: &Plan) {
        match kind {
            MissionType::Mission => self.commander.set_mission(plan.mission.clone()),
            MissionType::Fence => self.commander.set_fence(plan.fence.clone()),
            // Rally points are served to ground stations; Return flies home.
            MissionType::Rally => {}
        }
    }

    /// Wall-clock time since any ground station was heard (`None`: never), for the link-loss
    /// failsafe; the node measures it.
    pub fn set_gcs_silence(&mut self, s: Option<f64>) {
        self.commander.set_gcs_silence(s);
    }

    pub fn param_store(&self) -> &ParamStore {
        &self.param_store
    }

    /// Sets a parameter and applies it where it acts; returns its index.
    pub fn set_param(&mut self, name: &str, value: f32) -> Result<usize, link::param::ParamError> {
        let i = self.param_store.set(name, value)?;
        self.apply_params();
        Ok(i)
    }

    /// Applies stored values (from the data directory) over the vehicle's; returns why any
    /// could not be (the others apply).
    pub fn load_saved_params(&mut self, saved: &SavedParams) -> Vec<String> {
        let errors = self.param_store.load(saved);
        self.apply_params();
        errors
    }

    /// The parameter values to the modules that use them: the commander and its modes, the
    /// position controller, the mixer, the estimator (a scenario's own values over the stored
    /// ones: [`Scenario::PARAMETERS`]).
    fn apply_params(&mut self) {
        let store = match &self.scenario {
            Some(_) => {
                let mut store = self.param_store.clone();
                for (name, v) in Scenario::PARAMETERS {
                    store.set(name, *v).expect("scenario parameters are valid");
                }
                std::borrow::Cow::Owned(store)
            }
            None => std::borrow::Cow::Borrowed(&self.param_store),
        };
        let p = store.params();
        self.commander
            .set_params(nav_params(p, &self.airframe), p.commander);
        self.commander.set_route_params(p.planning);
        let limits = ThrustLimits::for_airframe(&self.airframe, &p.control);
        self.controller.set_params(&p.control, limits);
        self.controller
            .set_drag_model(p.eskf.drag_linear_per_s, p.eskf.drag_quadratic_per_m);
        self.mixer
            .set_params(p.control.idle_thrust_fraction, p.control.actuator_lead_gain);
        self.thrust_floor_n = limits.min_n;
        if let StateSource::Eskf(est) = &mut self.source {
            est.set_params(&p.eskf);
        }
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
            .or_else(|| self.commander.battery_prearm_failure())
    }

    /// The motors' commands of the latest step, 0..1 in wire order.
    pub fn last_motors(&self) -> [f64; 4] {
        self.last_motors
    }

    /// The accelerometer's vibration level and clipping so far.
    pub fn vibration(&self) -> &crate::vibration::VibrationMeter {
        &self.vibration
    }

    /// Collective thrust of the latest step as a fraction of the rotors' maximum.
    pub fn throttle_fraction(&self) -> f64 {
        if !self.armed() {
            return 0.0;
        }
        let max = 4.0 * self.airframe.max_thrust_per_rotor_n();
        (self.last_thrust_n / max).clamp(0.0, 1.0)
    }

    /// The waypoint run being flown, as a polyline (NED, m): what the score measures the true
    /// distance from.
    pub fn path(&self) -> Option<&[Vector3<f64>]> {
        self.commander.path()
    }

    /// The battery's latest reading if it is fresh at `t_us` (no older than
    /// [`BATTERY_TIMEOUT_US`]).
    fn battery_now(&self, t_us: u64) -> Option<&link::battery::BatteryReading> {
        self.last_battery
            .as_ref()
            .filter(|(at, _)| t_us.saturating_sub(*at) <= BATTERY_TIMEOUT_US)
            .map(|(_, b)| b)
    }

    /// The battery's latest reading, if fresh (none from a simulator without a battery).
    pub fn battery(&self) -> Option<&link::battery::BatteryReading> {
        self.battery_now(self.last_time_us.unwrap_or(0))
    }

    pub fn last_gps(&self) -> Option<&GpsFix> {
        self.last_gps.as_ref()
    }

    /// The latest magnetometer (gauss, FRD) and barometer readings.
    pub fn last_mag_baro(&self) -> (Option<Vector3<f64>>, Option<link::hil::BaroSample>) {
        (self.last_mag_gauss, self.last_baro)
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
                est.set_armed(self.commander.armed());
                est.set_at_rest(self.at_rest);
                let mut nav = est.step(input.sensors, input.gps);
                if let Some(f) = input.features {
                    est.fuse_vision(f);
                    nav = if est.valid() { est.nav_state() } else { None };
                }
                if self.local.is_none() {
                    self.local = est.local_frame().copied();
                }
                // Armed, a position no longer valid is still flown on (the attitude and the
                // barometric height hold): the commander's position-loss failsafe descends on
                // it, as PX4's Descend does, instead of the motors stopping.
                if nav.is_none() && self.commander.armed() {
                    nav = est.nav_state();
                }
                nav
            }
        }
    }

    /// Forget everything time-dependent (the simulator restarted: time went backwards).
    pub fn reset(&mut self) {
        let fresh = Self::with_params(
            self.airframe.clone(),
            self.params.clone(),
            self.home,
            self.scenario.as_ref().map(|s| s.scenario.clone()),
        );
        let mission = self.commander.mission_items().to_vec();
        let store = self.param_store.clone();
        let world = self.world.take();
        let camera = self.camera.clone();
        *self = fresh;
        self.param_store = store;
        self.set_camera(camera);
        if let Some(w) = world {
            self.set_world(w);
        }
        self.apply_params();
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
        self.commander.armed()
    }

    pub fn controller(&self) -> ControllerKind {
        self.controller.kind()
    }

    /// `"eskf"` or `"truth"`.
    pub fn state_source(&self) -> &'static str {
        self.params.state_source.name()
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
        self.scenario.as_ref().map(|s| s.scenario.name)
    }

    /// The parameters in force (the vehicle's, with every change applied).
    pub fn params(&self) -> &AutopilotParams {
        self.param_store.params()
    }

    /// What the position controller flies with (the live copy, not the store's).
    pub fn control_params(&self) -> &ControlParams {
        self.controller.params()
    }

    /// The mixer's idle fraction and lag-compensation gain in force.
    pub fn mixer_params(&self) -> (f64, f64) {
        self.mixer.params()
    }

    /// A hold setpoint at the current position (for tests that drive the controller directly).
    pub fn hold_here(nav: &NavState) -> PositionSetpoint {
        let (_, _, yaw) = nav.attitude.euler_angles();
        PositionSetpoint::hold(nav.pos_ned_m, yaw)
    }
}
