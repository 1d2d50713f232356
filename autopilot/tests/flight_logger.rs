//! The node's flight logger on in-process flights (pure core against the pure simulator, no
//! sockets): one file per arm/disarm cycle, the ground-station event API on its channels, the
//! review's numbers against the autopilot's own score, the setpoints of every cascade stage, and
//! every message of a file against its channel's schema.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use autopilot::control::ControllerKind;
use autopilot::core::{Autopilot, FlightStatus, StepInput};
use autopilot::log::proto::{self, MessagePlan};
use autopilot::log::records::{MissionEventKind, ParameterReason};
use autopilot::log::schema::{check_against_schema, check_dialect, prepared_schema, LogSchema};
use autopilot::log::topics::{self, Topic, TopicVisitor};
use autopilot::log::{load, review, FlightLogConfig, FlightLogger, LogEvent};
use autopilot::observer::FlightObserver;
use link::airframe::VehicleDoc;
use missions::scenario::Scenario;
use nalgebra::Vector3;
use serde_json::Value;
use simulator::{SimConfig, Simulation};

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("flight_logger")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

struct Rig {
    sim: Simulation,
    ap: Autopilot,
    obs: FlightObserver,
}

impl Rig {
    fn new(dir: &Path, scenario: &str, controller: ControllerKind, ground_after_s: f64) -> Self {
        Self::with_thread(dir, scenario, controller, ground_after_s, false)
    }

    /// `background`: log on the logger's own thread.
    fn with_thread(
        dir: &Path,
        scenario: &str,
        controller: ControllerKind,
        ground_after_s: f64,
        background: bool,
    ) -> Self {
        let doc = VehicleDoc::load("x500").unwrap();
        let config = SimConfig::default();
        let sim = Simulation::from_vehicle(&doc, config.clone()).unwrap();
        let ap = Autopilot::new(
            &doc,
            Some(controller),
            None,
            Some(config.home),
            Some(Scenario::builtin(scenario).unwrap()),
        )
        .unwrap();
        let mut c = FlightLogConfig::new(dir, &doc.name);
        c.ground_after_disarm_s = ground_after_s;
        c.background = background;
        c.extra_metadata.insert("seed".into(), "1".into());
        let obs = FlightObserver::new(&ap, FlightLogger::new(c));
        Self { sim, ap, obs }
    }

    /// Steps until `until` says stop (or 200 s); calls `each` after every logged step.
    fn fly(&mut self, mut until: impl FnMut(&Autopilot, f64) -> bool) {
        while self.sim.time_s() < 200.0 && !until(&self.ap, self.sim.time_s()) {
            let f = self.sim.frame().clone();
            let input = StepInput::with_truth(&f.sensors, f.gps.as_ref(), &f.truth);
            let out = self.obs.step(&mut self.ap, &input);
            self.sim.advance(&out.command.motors);
        }
    }
}

/// Every topic's record type has its JSON Schema by name, the schema is in the log's subset
/// (what Foxglove's reader and the protobuf descriptors need, [`check_dialect`]), and a JSON
/// topic's schema record carries exactly that schema.
fn record_schemas() -> BTreeMap<&'static str, Value> {
    struct Collect(BTreeMap<&'static str, Value>);
    impl TopicVisitor for Collect {
        fn topic<M: LogSchema>(&mut self, t: Topic<M>) {
            let s = M::json_schema();
            check_dialect(&s)
                .unwrap_or_else(|e| panic!("{} ({}): {e}\n{s:#}", t.name, M::SCHEMA_NAME));
            assert_eq!(
                (&s["type"], &s["title"]),
                (&"object".into(), &M::SCHEMA_NAME.into()),
                "{}",
                t.name
            );
            let prepared = prepared_schema::<M>().unwrap();
            if !M::PROTOBUF {
                let written: Value = serde_json::from_slice(&prepared.data).unwrap();
                assert_eq!(written, s, "{}", t.name);
            }
            self.0.insert(M::SCHEMA_NAME, s);
        }
    }
    let mut c = Collect(BTreeMap::new());
    topics::visit_all(&mut c);
    c.0
}

#[test]
fn every_topic_schema_is_in_the_log_subset() {
    let schemas = record_schemas();
    let names: std::collections::BTreeSet<&str> = topics::all().iter().map(|(_, s)| *s).collect();
    assert_eq!(schemas.len(), names.len());
}

/// Every message of the file holds to its channel's schema: a JSON one to the JSON Schema the
/// file carries (what Foxglove reads), a protobuf one, decoded with the file's own descriptor
/// set, to its record type's JSON Schema. Messages per topic.
fn every_message_holds_to_its_schema(path: &Path) -> BTreeMap<String, usize> {
    let by_name = record_schemas();
    let bytes = std::fs::read(path).unwrap();
    // Schema id -> (JSON Schema, protobuf message type).
    let mut schemas: BTreeMap<u16, (Value, Option<MessagePlan>)> = BTreeMap::new();
    let mut counts = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = &m.channel.topic;
        let schema = m
            .channel
            .schema
            .as_ref()
            .unwrap_or_else(|| panic!("{topic}: no schema"));
        let (json_schema, plan) = schemas.entry(schema.id).or_insert_with(|| {
            match (
                schema.encoding.as_str(),
                m.channel.message_encoding.as_str(),
            ) {
                ("jsonschema", "json") => (serde_json::from_slice(&schema.data).unwrap(), None),
                ("protobuf", "protobuf") => (
                    by_name[schema.name.as_str()].clone(),
                    Some(
                        MessagePlan::from_file_descriptor_set(&schema.data, &schema.name).unwrap(),
                    ),
                ),
                other => panic!("{topic}: encodings {other:?}"),
            }
        });
        let value: Value = match plan {
            Some(plan) => proto::decode(&m.data, plan).unwrap(),
            None => serde_json::from_slice(&m.data).unwrap(),
        };
        check_against_schema(&value, json_schema)
            .unwrap_or_else(|e| panic!("{topic} ({}): {e}\n{value}", schema.name));
        *counts.entry(topic.clone()).or_insert(0) += 1;
    }
    counts
}

#[test]
fn each_arm_disarm_cycle_gets_its_own_file_and_the_ground_after_the_last_is_dropped() {
    for background in [false, true] {
        cycles(background);
    }
}

fn cycles(background: bool) {
    let dir = out_dir(&format!("cycles-{background}"));
    let mut rig = Rig::with_thread(&dir, "hover", ControllerKind::Cascade, 1.0, background);
    // First flight, and 2 s on the ground after it: the file closes 1 s after disarming.
    rig.fly(|ap, _| ap.status() == FlightStatus::Landed);
    let landed_at = rig.sim.time_s();
    rig.fly(|_, t| t > landed_at + 2.0);
    assert_eq!(rig.obs.log.written().len(), 1);
    let second_file = rig.obs.log.current_path().unwrap().to_path_buf();
    // A fresh core flies the scenario again from where it landed (time goes on).
    rig.ap.reset();
    rig.fly(|ap, _| ap.status() == FlightStatus::Landed);
    let landed_again = rig.sim.time_s();
    // Ground time after the last flight, longer than the 1 s kept: a third file that never
    // armed, removed at the end.
    rig.fly(|_, t| t > landed_again + 3.0);
    assert!(rig.obs.log.current_path().is_some());
    let third = rig.obs.log.current_path().unwrap().to_path_buf();
    let written = rig.obs.log.finish().to_vec();
    assert_eq!(written.len(), 2, "{written:?}");
    assert!(written.iter().all(|w| w.armed));
    assert_eq!(written[1].path, second_file);
    assert!(
        !third.exists(),
        "the ground-only file after the last flight is removed"
    );

    for (i, w) in written.iter().enumerate() {
        let r = review(&w.path).unwrap();
        assert!(r.complete, "file {i}");
        let armings: Vec<bool> = r.timeline.iter().map(|c| c.armed).collect();
        let rises = armings.windows(2).filter(|p| !p[0] && p[1]).count();
        let falls = armings.windows(2).filter(|p| p[0] && !p[1]).count();
        assert_eq!((rises, falls), (1, 1), "file {i}: {:?}", r.timeline);
        assert!(r.mission_completed_s.is_some(), "file {i}");
        // The file keeps ground time before arming and 1 s after disarming.
        let armed_at = r.timeline.iter().find(|c| c.armed).unwrap().t_s;
        let disarmed_at = r.timeline.iter().rev().find(|c| !c.armed).unwrap().t_s;
        assert!(
            armed_at - r.start_s > 5.0,
            "file {i}: {armed_at} vs {}",
            r.start_s
        );
        assert!(
            (r.end_s - disarmed_at - 1.0).abs() < 0.05,
            "file {i}: ends {:.3} s after disarming",
            r.end_s - disarmed_at
        );
    }
    // The second file starts where the first ended.
    let a = review(&written[0].path).unwrap();
    let b = review(&written[1].path).unwrap();
    assert!(b.start_s >= a.end_s && b.start_s - a.end_s < 0.01);
}

#[test]
fn ground_station_events_go_to_their_channels() {
    let dir = out_dir("events");
    // On the logger's own thread: events and steps stay in order across the queue.
    let mut rig = Rig::with_thread(&dir, "hover", ControllerKind::Cascade, 5.0, true);
    // Before the first frame: held, then written into the first file.
    rig.obs.log.on_event(
        0,
        LogEvent::StatusText {
            severity: 6,
            text: "autopilot starting".into(),
        },
    );
    rig.fly(|ap, _| ap.armed());
    rig.fly(|_, t| t > 14.0);
    let t = rig.obs.log.now_us();
    let events = vec![
        LogEvent::PlanUploaded {
            mission_type: "mission".into(),
            items: 3,
            waypoints_ned_m: vec![
                (0, Vector3::new(0.0, 0.0, -5.0)),
                (1, Vector3::new(10.0, 0.0, -5.0)),
            ],
        },
        LogEvent::MissionCurrent {
            seq: 1,
            total: 3,
            item: "waypoint".into(),
            target_ned_m: Some(Vector3::new(10.0, 0.0, -5.0)),
        },
        LogEvent::MissionItemReached {
            seq: 1,
            item: "waypoint".into(),
            target_ned_m: Some(Vector3::new(10.0, 0.0, -5.0)),
        },
        LogEvent::StatusText {
            severity: 4,
            text: "low battery".into(),
        },
        LogEvent::GcsCommand {
            command_id: 400,
            name: "MAV_CMD_COMPONENT_ARM_DISARM".into(),
            result: "DENIED".into(),
            link: "udp:14550".into(),
            source_system: 255,
            source_component: 190,
        },
        LogEvent::ParameterSet {
            name: "control.max_speed_xy_mps".into(),
            value: 5.0,
        },
        LogEvent::Failsafe {
            kind: "gcs_lost".into(),
            action: "rtl".into(),
            active: true,
            text: "no heartbeat for 5 s".into(),
        },
        LogEvent::Armed {
            reason: "already armed: a repeated command".into(),
        },
        LogEvent::ModeChanged {
            mode: "AUTO.RTL".into(),
        },
    ];
    for (k, e) in events.into_iter().enumerate() {
        // Slightly old times must not make a topic go back.
        rig.obs.log.on_event(t.saturating_sub(10_000) + k as u64, e);
    }
    rig.fly(|ap, _| ap.status() == FlightStatus::Landed);
    let path = rig.obs.log.finish()[0].path.clone();

    let counts = every_message_holds_to_its_schema(&path);
    for t in [
        topics::VEHICLE_STATUS.name,
        topics::FAILSAFE.name,
        topics::MISSION_PROGRESS.name,
        topics::MISSION_EVENTS.name,
        topics::GCS_COMMANDS.name,
        topics::PARAMETERS.name,
        topics::LOG.name,
        topics::SCENE_MISSION.name,
        topics::IMU.name,
        topics::TRUTH.name,
    ] {
        assert!(counts.get(t).is_some_and(|&n| n > 0), "{t}: {counts:?}");
    }

    let log = load(&path).unwrap();
    assert!(log.complete);
    let at = |s: f64| (s - t as f64 * 1e-6).abs() < 0.02;
    let early = log
        .logs
        .iter()
        .find(|(_, l)| l.message == "autopilot starting")
        .unwrap();
    assert_eq!(
        early.0, 0.0,
        "an event before the first frame goes in at the first frame"
    );
    let warn = log
        .logs
        .iter()
        .find(|(_, l)| l.message == "low battery")
        .unwrap();
    assert_eq!((warn.1.name.as_str(), warn.1.level), ("STATUSTEXT", 3));
    assert!(at(warn.0), "stamped no earlier than the latest event time");
    let c = &log.gcs_commands[0].1;
    assert_eq!(
        (
            c.command_id,
            c.result.as_str(),
            c.link.as_deref(),
            c.source_system
        ),
        (Some(400), "DENIED", Some("udp:14550"), 255)
    );
    let p = log
        .parameters
        .iter()
        .find(|(_, p)| p.reason == ParameterReason::Changed)
        .unwrap();
    assert_eq!(p.1.name, "control.max_speed_xy_mps");
    let initial = log
        .parameters
        .iter()
        .find(|(_, q)| q.name == p.1.name && q.reason == ParameterReason::Initial)
        .unwrap();
    assert_eq!(
        (p.1.value, p.1.previous),
        (5.0, Some(initial.1.value)),
        "previous from the parameters at start"
    );
    assert_eq!(log.failsafes.len(), 1);
    assert_eq!(log.failsafes[0].1.action, "rtl");
    assert!(log
        .logs
        .iter()
        .any(|(_, l)| l.level == 3 && l.message.contains("gcs_lost")));
    let loaded: Vec<_> = log
        .mission_events
        .iter()
        .filter(|(_, e)| e.event == MissionEventKind::Loaded)
        .map(|(_, e)| e.item.as_str())
        .collect();
    assert_eq!(loaded, ["mission"]);
    assert!(
        log.logs
            .iter()
            .any(|(_, l)| l.message.starts_with("Scenario hover: mission of 3 items")),
        "the scenario says what it loaded"
    );
    assert!(log
        .mission_events
        .iter()
        .any(|(_, e)| e.event == MissionEventKind::Reached && e.seq == 1 && e.item == "waypoint"));
    assert!(log
        .mission_progress
        .iter()
        .any(|(_, m)| m.current_seq == 1 && m.total_items == 3 && m.item == "waypoint"));
    assert!(log
        .logs
        .iter()
        .any(|(_, l)| l.message == "armed: already armed: a repeated command"));
    // Modes come from events only: the injected one stays until the vehicle reports another.
    let modes: Vec<&str> = log.status.iter().map(|(_, s)| s.mode.as_str()).collect();
    assert!(modes.contains(&"AUTO.RTL"), "{modes:?}");
    assert!(!modes[modes.iter().position(|m| *m == "AUTO.RTL").unwrap()..].contains(&"AUTO.LAND"));
    let r = review(&path).unwrap();
    assert_eq!(r.failsafes.len(), 1);
    assert_eq!(r.gcs_commands.len(), 1);
    assert!(r.anomalies.iter().any(|a| a.kind == "command_not_accepted"));
    assert!(r.anomalies.iter().any(|a| a.kind == "failsafe"));
}

#[test]
fn the_review_agrees_with_the_autopilot_score_and_every_cascade_stage_is_logged() {
    for controller in [ControllerKind::Cascade, ControllerKind::Se3] {
        let dir = out_dir(&format!("score-{controller}"));
        let mut rig = Rig::new(&dir, "step-xy", controller, 5.0);
        rig.fly(|ap, _| ap.status() == FlightStatus::Landed);
        let path = rig.obs.log.finish()[0].path.clone();
        let r = review(&path).unwrap();
        let score = rig.obs.score.tracking();
        let est = rig.obs.score.estimator();
        let close = |a: f64, b: f64, rel: f64, abs: f64, what: &str| {
            assert!(
                (a - b).abs() <= rel * b.abs() + abs,
                "{controller} {what}: review {a} vs autopilot {b}"
            )
        };
        let tr = r.tracking_error.unwrap();
        close(
            tr.total.rms,
            score.rms_tracking_error_m,
            0.05,
            0.003,
            "tracking RMS",
        );
        close(
            tr.total.max_abs,
            score.max_tracking_error_m,
            0.1,
            0.01,
            "tracking max",
        );
        let e = r.estimator_position_error.unwrap();
        close(
            e.horizontal.rms,
            est.est_rms_horizontal_m,
            0.05,
            0.003,
            "estimator horizontal",
        );
        close(
            e.down.rms,
            est.est_rms_vertical_m,
            0.05,
            0.003,
            "estimator vertical",
        );
        close(
            r.estimator_attitude_error_deg.unwrap().rms,
            est.est_attitude_rms_deg,
            0.05,
            0.01,
            "estimator attitude",
        );
        let log = load(&path).unwrap();
        assert!(!log.velocity_setpoints.is_empty());
        assert!(!log.attitude_setpoints.is_empty());
        assert_eq!(
            log.rate_setpoints.is_empty(),
            controller == ControllerKind::Se3,
            "SE(3) has no rate loop"
        );
        assert!(r.topics.contains_key("/control/thrust_torque"));
        // In a hold the velocity setpoint is small and the attitude setpoint near level.
        let (t_hold, _) = log
            .mission_events
            .iter()
            .find(|(_, e)| e.event == MissionEventKind::Reached && e.seq == 1)
            .unwrap();
        let v = log
            .velocity_setpoints
            .iter()
            .find(|(t, _)| *t > t_hold + 3.0)
            .unwrap();
        assert!(v.1.vel_ned_mps.to_vector().norm() < 0.3, "{v:?}");
        let a = log
            .attitude_setpoints
            .iter()
            .find(|(t, _)| *t > t_hold + 3.0)
            .unwrap();
        assert!(a.1.euler_deg.roll_deg.abs() < 5.0 && a.1.euler_deg.pitch_deg.abs() < 5.0);
        println!(
            "{controller}: tracking RMS {:.4} (autopilot {:.4}), estimator horizontal RMS {:.4} (autopilot {:.4})",
            tr.total.rms, score.rms_tracking_error_m, e.horizontal.rms, est.est_rms_horizontal_m
        );
    }
}

#[test]
fn a_simulator_restart_starts_a_new_file() {
    let dir = out_dir("restart");
    let mut rig = Rig::new(&dir, "hover", ControllerKind::Cascade, 5.0);
    rig.fly(|_, t| t > 3.0);
    // The simulator restarts: its time starts again from zero; the node resets the core.
    let doc = VehicleDoc::load("x500").unwrap();
    rig.sim = Simulation::from_vehicle(&doc, SimConfig::default()).unwrap();
    rig.ap.reset();
    rig.fly(|_, t| t > 2.0);
    let written = rig.obs.log.finish().to_vec();
    assert_eq!(written.len(), 2, "{written:?}");
    let first = load(&written[0].path).unwrap();
    let second = load(&written[1].path).unwrap();
    assert!(first.complete && second.complete);
    assert!(first
        .logs
        .iter()
        .any(|(_, l)| l.message.contains("closed: the simulator restarted")));
    assert!(second
        .logs
        .iter()
        .any(|(_, l)| l.message.contains("opened after the simulator restarted")));
    assert!(
        second.time_span().unwrap().0 < 0.01,
        "the new file starts at the new zero"
    );
}
