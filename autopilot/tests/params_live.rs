//! Parameters set over MAVLink reach the modules that fly with them: each published parameter is
//! sent as a PARAM_SET frame through the ground-station server, applied to the autopilot as the
//! node applies it, and then found in the live copy of its module (commander and modes, position
//! controller, mixer, estimator). One parameter is then flown: a raised climb limit climbs faster.

mod common;

use std::ops::ControlFlow;
use std::time::Duration;

use autopilot::core::{Autopilot, FlightStatus};
use autopilot::gcs::{Action, Dest, GcsServer, Outgoing};
use autopilot::node::view;
use autopilot::params::{ParamStore, StateSourceKind};
use autopilot::vehicle::{CommandOutcome, VehicleCommand};
use link::airframe::VehicleDoc;
use link::codec::{encode, Decoder};
use link::common::{MavMessage, MavParamType, PARAM_SET_DATA};
use link::mavlink::{MavHeader, MavlinkVersion};
use link::param::{ParamKind, ParamMeta};
use simulator::SimConfig;

/// A PARAM_SET from a script through the server (REAL32, a plain number); the actions applied
/// as `autopilot::node` applies them. Returns the PARAM_VALUE answers, decoded.
fn param_set(server: &mut GcsServer, ap: &mut Autopilot, name: &str, value: f32) -> Vec<f32> {
    let msg = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    let mut bytes = Vec::new();
    let h = MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    };
    encode(MavlinkVersion::V2, h, &msg, &mut bytes);
    let mut actions = Vec::new();
    Decoder::new().decode(&bytes, |f| {
        actions.extend(server.handle(0, &f, Duration::from_secs(1), &view(ap)))
    });
    for a in actions {
        if let Action::SetParam(p) = a {
            let r = ap.set_param(&p.name, p.value);
            server.param_done(p, r, &view(ap));
        }
    }
    server
        .drain_output()
        .filter_map(|(d, o)| match (d, o) {
            // The answer to the client (the change is also announced to every link).
            (Dest::Link(_), Outgoing::Message(MavMessage::PARAM_VALUE(v)))
                if v.param_id.to_str().unwrap_or("") == name =>
            {
                // A whole-numbered parameter travels as PX4's INT32: the integer's bytes.
                Some(match v.param_type {
                    MavParamType::MAV_PARAM_TYPE_INT32 => v.param_value.to_bits() as i32 as f32,
                    _ => v.param_value,
                })
            }
            _ => None,
        })
        .collect()
}

/// A valid value other than `current` (mid-range for numbers, another code for a choice).
fn another_value(d: &ParamMeta, current: f64) -> f64 {
    let pick = |frac: f64| {
        let v = d.min + frac * (d.max - d.min);
        match d.kind {
            ParamKind::Real => f64::from(v as f32),
            _ => v.round(),
        }
    };
    match d.kind {
        ParamKind::Bool => 1.0 - current,
        ParamKind::Enum(choices) => choices
            .iter()
            .map(|(c, _)| f64::from(*c))
            .find(|c| *c != current)
            .expect("a choice has two codes"),
        _ => [0.37, 0.61, 0.83]
            .into_iter()
            .map(pick)
            .find(|v| *v != current && d.check(*v).is_ok())
            .expect("a range wider than one value"),
    }
}

fn autopilot(vehicle: &str) -> Autopilot {
    let doc = VehicleDoc::load(vehicle).unwrap();
    Autopilot::new(&doc, None, Some(StateSourceKind::Eskf), None, None).unwrap()
}

/// What each module flies with, as one comparable snapshot.
fn live(ap: &Autopilot) -> String {
    format!(
        "{:?}\n{:?}\n{:?}\n{:?}\n{:?}\n{:?}",
        ap.commander().params(),
        ap.commander().route_planner().params(),
        ap.commander().commander_params(),
        ap.control_params(),
        ap.mixer_params(),
        ap.estimator().expect("flying on the ES-EKF").params(),
    )
}

/// The modules hold exactly what the parameter table holds.
fn assert_modules_follow_the_table(ap: &Autopilot, context: &str) {
    let p = ap.params();
    // The hover thrust and the thrust ceiling are the airframe's, not parameters.
    let nav = ap.commander().params();
    assert!(
        nav.hover_thrust > 0.1 && nav.hover_thrust < 0.9,
        "{context}: {nav:?}"
    );
    assert_eq!(
        nav,
        &autopilot::navigation::NavParams {
            hover_thrust: nav.hover_thrust,
            ceiling_thrust: nav.ceiling_thrust,
            ..p.nav_params()
        },
        "{context}: commander"
    );
    assert_eq!(
        ap.commander().commander_params(),
        &p.commander,
        "{context}: failsafes"
    );
    assert_eq!(ap.control_params(), &p.control, "{context}: controller");
    assert_eq!(
        ap.commander().route_planner().params(),
        &p.planning,
        "{context}: planner"
    );
    assert_eq!(
        ap.mixer_params(),
        (p.control.idle_thrust_fraction, p.control.actuator_lead_gain),
        "{context}: mixer"
    );
    assert_eq!(
        ap.estimator().unwrap().params(),
        &p.eskf,
        "{context}: estimator"
    );
}

#[test]
fn every_published_parameter_set_over_mavlink_reaches_its_module() {
    for vehicle in ["x500", "qball-x4", "crazyflie"] {
        let n = autopilot(vehicle).param_store().len();
        assert!(n > 40, "{vehicle}: {n} parameters");
        for i in 0..n {
            let d = ParamStore::def(i).unwrap();
            let mut ap = autopilot(vehicle);
            let mut server = GcsServer::new(1);
            if d.read_only {
                // It describes the vehicle: another value is refused, the value is answered.
                let v = ap.param_store().get(d.name).unwrap();
                let answers = param_set(&mut server, &mut ap, d.name, (v + 1.0) as f32);
                assert_eq!(answers, [v as f32], "{vehicle} {}: read-only", d.name);
                assert_eq!(ap.param_store().get(d.name), Some(v));
                continue;
            }
            let before = live(&ap);
            let current = ap.param_store().get(d.name).unwrap();
            let value = another_value(d, current);
            let answers = param_set(&mut server, &mut ap, d.name, value as f32);
            let context = format!("{vehicle} {} {current} -> {value}", d.name);
            assert_eq!(answers, [value as f32], "{context}: PARAM_VALUE echo");
            assert_eq!(ap.param_store().get(d.name), Some(value), "{context}");
            assert_modules_follow_the_table(&ap, &context);
            assert_ne!(live(&ap), before, "{context}: no module changed");
        }
    }
}

#[test]
fn a_refused_parameter_changes_no_module() {
    let mut ap = autopilot("x500");
    let mut server = GcsServer::new(1);
    let before = live(&ap);
    let answers = param_set(&mut server, &mut ap, "MPC_Z_VEL_MAX_UP", 500.0);
    let default = ap.param_store().get("MPC_Z_VEL_MAX_UP").unwrap() as f32;
    assert_eq!(answers, [default], "the old value is answered");
    assert_eq!(live(&ap), before);
    let answers = param_set(&mut server, &mut ap, "NO_SUCH_PARAM", 1.0);
    assert!(answers.is_empty());
    assert_eq!(live(&ap), before);
}

/// Takes off to 5 m, then repositions 40 m higher; the fastest true climb on the way, m/s.
fn fastest_climb(max_up: Option<f32>) -> f64 {
    let config = SimConfig::default();
    let home_alt = config.home.alt_amsl_m;
    let (_, mut sim, mut ap) = common::sim_and_autopilot("x500", config, StateSourceKind::Eskf);
    if let Some(v) = max_up {
        let mut server = GcsServer::new(1);
        assert_eq!(param_set(&mut server, &mut ap, "MPC_Z_VEL_MAX_UP", v), [v]);
    }
    let (mut took_off, mut repositioned) = (false, false);
    let mut fastest: f64 = 0.0;
    common::fly(&mut sim, &mut ap, 90.0, |ap, s| {
        if !took_off && common::may_arm(ap, s.t_s) {
            let tk = VehicleCommand::Takeoff {
                alt_amsl_m: Some(home_alt + 5.0),
            };
            assert_eq!(
                ap.command(VehicleCommand::Arm { force: false }),
                CommandOutcome::Accepted
            );
            assert_eq!(ap.command(tk), CommandOutcome::Accepted);
            took_off = true;
        }
        let alt = -s.frame.truth.vel_ned_mps.z;
        let height = s.frame.truth.position.alt_amsl_m - home_alt;
        if took_off && !repositioned && height > 4.9 && alt.abs() < 0.2 {
            let up = VehicleCommand::Reposition {
                lat_lon: None,
                alt_amsl_m: Some(home_alt + 45.0),
                yaw_rad: None,
            };
            assert_eq!(ap.command(up), CommandOutcome::Accepted);
            repositioned = true;
        }
        if repositioned {
            fastest = fastest.max(alt);
            if height > 44.0 {
                return ControlFlow::Break(());
            }
        }
        assert!(!s.crashed && ap.status() != FlightStatus::Landed);
        ControlFlow::Continue(())
    });
    assert!(repositioned, "never got to 5 m");
    fastest
}

#[test]
fn a_raised_climb_limit_set_over_mavlink_climbs_faster() {
    let default = autopilot("x500").params().control.max_climb_mps;
    let slow = fastest_climb(None);
    let fast = fastest_climb(Some(6.0));
    eprintln!(
        "climb: default limit {default} m/s -> {slow:.2} m/s; MPC_Z_VEL_MAX_UP 6 -> {fast:.2} m/s"
    );
    assert!(
        slow <= default + 0.3,
        "default limit {default} m/s, climbed {slow:.2}"
    );
    assert!(
        fast > default + 1.0 && fast > 3.5,
        "limit 6 m/s (default {default}), climbed {fast:.2}"
    );
    assert!(fast <= 6.3, "limit 6 m/s, climbed {fast:.2}");
}

#[test]
fn the_parameter_reference_in_docs_is_the_stock_vehicles_table() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/PARAMETERS.md");
    let doc = std::fs::read_to_string(path).unwrap();
    let table = autopilot(link::airframe::DEFAULT_VEHICLE)
        .param_store()
        .table(true);
    assert!(
        doc.ends_with(&table),
        "docs/PARAMETERS.md is stale: regenerate its table with `autopilot params --markdown`"
    );
}
