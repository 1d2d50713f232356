//! Closed-loop flights of the pure autopilot against the pure simulator, in one process and
//! without sockets: the controllers' acceptance tests.

mod common;

use std::ops::ControlFlow;

use autopilot::control::ControllerKind;
use autopilot::core::{Autopilot, FlightStatus};
use autopilot::log::FlightLogger;
use autopilot::observer::FlightObserver;
use link::airframe::VehicleDoc;
use missions::scenario::Scenario;
use simulator::{SimConfig, Simulation, Wind};

struct Flight {
    status: FlightStatus,
    crashed: bool,
    sim_time_s: f64,
    max_error_m: f64,
    rms_error_m: f64,
    /// Largest distance from the setpoint while holding, after the settling window.
    hold_max_m: f64,
    hold_rms_m: f64,
    steps: Vec<autopilot::score::StepMetrics>,
    max_touchdown_mps: f64,
}

fn fly(vehicle: &str, controller: ControllerKind, scenario: &str, wind: Wind, seed: u64) -> Flight {
    let doc = VehicleDoc::load(vehicle).unwrap();
    let config = SimConfig {
        seed,
        wind,
        ..SimConfig::default()
    };
    let mut sim = Simulation::from_vehicle(&doc, config.clone()).unwrap();
    let scenario = Scenario::builtin(scenario).unwrap();
    let mut ap = Autopilot::new(
        &doc,
        Some(controller),
        Some(autopilot::params::StateSourceKind::Truth),
        Some(config.home),
        Some(scenario),
    )
    .unwrap();
    let mut obs = FlightObserver::new(&ap, FlightLogger::disabled());
    let mut hold_max: f64 = 0.0;
    let (mut hold_sq, mut hold_n) = (0.0, 0u32);
    common::fly(&mut sim, &mut ap, 120.0, |ap, s| {
        let scored = obs.after_step(ap, s.input, s.out);
        // Holding: after the take-off item, a scored setpoint that does not move (not a
        // step's settling, not the landing).
        let took_off = !obs.items_reached.is_empty();
        if let (true, Some(sp), Some(p)) = (scored.scored, s.out.setpoint, scored.true_pos_ned_m) {
            if took_off && sp.vel_ff_ned_mps == nalgebra::Vector3::zeros() {
                let e = (p - sp.pos_ned_m).norm();
                hold_max = hold_max.max(e);
                hold_sq += e * e;
                hold_n += 1;
            }
        }
        ControlFlow::Continue(())
    });
    let score = obs.score.tracking();
    Flight {
        status: ap.status(),
        crashed: sim.crashed(),
        sim_time_s: sim.time_s(),
        max_error_m: score.max_tracking_error_m,
        rms_error_m: score.rms_tracking_error_m,
        hold_max_m: hold_max,
        hold_rms_m: (hold_sq / f64::from(hold_n.max(1))).sqrt(),
        steps: score.steps,
        max_touchdown_mps: sim
            .contacts
            .iter()
            .filter(|c| c.kind != "liftoff")
            .map(|c| c.vertical_speed_mps)
            .fold(0.0, f64::max),
    }
}

const VEHICLES: [&str; 3] = ["x500", "qball-x4", "crazyflie"];
const CONTROLLERS: [ControllerKind; 2] = [ControllerKind::Cascade, ControllerKind::Se3];

fn calm() -> Wind {
    Wind::default()
}

/// Flies `scenario` on each of `vehicles` with each controller and hands every flight to
/// `check`.
fn fly_each(
    vehicles: &[&str],
    scenario: &str,
    wind: Wind,
    seed: u64,
    mut check: impl FnMut(&str, ControllerKind, &Flight),
) {
    for &v in vehicles {
        for c in CONTROLLERS {
            check(v, c, &fly(v, c, scenario, wind, seed));
        }
    }
}

#[test]
fn hover_holds_within_5_cm_for_both_controllers_and_all_vehicles() {
    fly_each(&VEHICLES, "hover", calm(), 1, |v, c, f| {
        println!(
            "hover {v:10} {c:8}: hold max {:.3} m, tracking max {:.3} rms {:.3} m, touchdown {:.2} m/s, {:.1} s",
            f.hold_max_m, f.max_error_m, f.rms_error_m, f.max_touchdown_mps, f.sim_time_s
        );
        assert_eq!(f.status, FlightStatus::Landed, "{v} {c}");
        assert!(!f.crashed, "{v} {c}");
        assert!(
            f.hold_max_m < 0.05,
            "{v} {c}: hold error {:.3} m",
            f.hold_max_m
        );
    });
}

#[test]
fn one_metre_steps_settle_within_3_s_with_less_than_20_percent_overshoot() {
    for scenario in ["step-z", "step-xy"] {
        fly_each(&VEHICLES, scenario, calm(), 2, |v, c, f| {
            assert_eq!(f.status, FlightStatus::Landed, "{v} {c} {scenario}");
            assert!(!f.steps.is_empty());
            for s in &f.steps {
                println!(
                    "{scenario:8} {v:10} {c:8}: step {:?} overshoot {:5.1} %, settled in {:.2} s",
                    s.direction_ned.map(|x| x.round()),
                    s.overshoot_pct,
                    s.settling_time_s
                );
                assert!(s.overshoot_pct < 20.0, "{v} {c} {scenario}: {s:?}");
                assert!(s.settling_time_s < 3.0, "{v} {c} {scenario}: {s:?}");
            }
        });
    }
}

#[test]
fn box_completes_for_every_vehicle_and_controller() {
    fly_each(&VEHICLES, "box", calm(), 3, |v, c, f| {
        println!(
            "box {v:10} {c:8}: tracking max {:.3} rms {:.3} m, {:.1} s",
            f.max_error_m, f.rms_error_m, f.sim_time_s
        );
        assert_eq!(f.status, FlightStatus::Landed, "{v} {c}");
        assert!(!f.crashed);
        assert_eq!(f.steps.len(), 4, "{v} {c}: four corners");
    });
}

#[test]
fn a_5_mps_wind_is_rejected() {
    // 5 m/s from the west: steady, then with 1 m/s gusts. The integrators take the drag out.
    for (wind, max_m, rms_m) in [("5:270", 0.1, 0.05), ("5:270:1", 0.3, 0.15)] {
        let w = Wind::parse(wind).unwrap();
        fly_each(&["x500", "qball-x4"], "hover", w, 4, |v, c, f| {
            println!(
                "wind {wind:8} {v:10} {c:8}: hold max {:.3} m, rms {:.3} m",
                f.hold_max_m, f.hold_rms_m
            );
            assert_eq!(f.status, FlightStatus::Landed, "{v} {c}");
            assert!(
                f.hold_max_m < max_m,
                "{v} {c} {wind}: {:.3} m",
                f.hold_max_m
            );
            assert!(
                f.hold_rms_m < rms_m,
                "{v} {c} {wind}: rms {:.3} m",
                f.hold_rms_m
            );
        });
    }
}

#[test]
fn landing_is_gentle() {
    let f = fly("x500", ControllerKind::Cascade, "hover", calm(), 5);
    assert!(f.max_touchdown_mps < 1.0, "{}", f.max_touchdown_mps);
}
