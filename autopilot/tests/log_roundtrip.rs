//! Flight log round trip: a synthetic flight with known errors goes through the recorder, the
//! review reads the numbers back; cut-off and foreign files are read or refused cleanly; the
//! reference Python MCAP reader agrees (when the project venv has it); size per flight minute
//! and review time are printed (`--nocapture`).

// The venv lookup the end-to-end tests use (the `tests` crate's, shared as a file: that crate
// depends on this one).
#[path = "../../tests/src/venv.rs"]
mod venv;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use autopilot::log::foxglove::{
    FrameTransform, LocationFix, Log, LogLevel, MissionScene, PoseInFrame, SceneUpdate,
};
use autopilot::log::records::*;
use autopilot::log::review::read_bytes;
use autopilot::log::topics;
use autopilot::log::{
    review, write_html, write_plots, BatchedFusion, FlightMetadata, FlightRecorder,
    RecorderOptions, ReviewError, ReviewReport,
};
use autopilot::types::{
    AttitudeSetpoint, MotorCommands, NavState, PositionSetpoint, RateSetpoint, ThrustTorque,
    VelocitySetpoint,
};
use link::geo::{Geodetic, LocalFrame};
use link::hil::{BaroSample, GpsFix, SensorFrame, TruthState};
use link::rng::Rng;
use nalgebra::{UnitQuaternion, Vector3};

const RATE_HZ: u64 = 250;
const DT_US: u64 = 1_000_000 / RATE_HZ;
/// The synthetic estimator is off by this much, north, m.
const ESTIMATE_OFFSET_N_M: f64 = 0.3;
/// The synthetic vehicle flies this far east of its setpoint, m.
const TRACKING_OFFSET_E_M: f64 = 0.1;
/// Amplitude of the synthetic cross-track sine, m.
const CROSS_TRACK_AMPLITUDE_M: f64 = 0.2;
/// Every n-th GPS position fusion is rejected.
const GPS_REJECT_EVERY: u64 = 50;
const SQUARE_SIDE_M: f64 = 20.0;
const SPEED_MPS: f64 = 4.0;
const ALTITUDE_M: f64 = 5.0;

fn out_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("log_roundtrip");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The plan: take off 0..5 m in 5 s from t = 1 s, fly squares until `duration - 6` s, land in
/// 5 s, disarm at `duration - 0.5` s.
struct Plan {
    duration_s: f64,
    legs: Vec<Leg>,
}

/// One straight leg of the plan.
#[derive(Debug, Clone, Copy)]
struct Leg {
    start_s: f64,
    from: Vector3<f64>,
    to: Vector3<f64>,
    duration_s: f64,
    /// Mission item index of `to`.
    seq: u32,
}

fn leg(start_s: f64, from: Vector3<f64>, to: Vector3<f64>, duration_s: f64, seq: u32) -> Leg {
    Leg {
        start_s,
        from,
        to,
        duration_s,
        seq,
    }
}

impl Plan {
    fn new(duration_s: f64) -> Self {
        let corners = [
            Vector3::new(0.0, 0.0, -ALTITUDE_M),
            Vector3::new(SQUARE_SIDE_M, 0.0, -ALTITUDE_M),
            Vector3::new(SQUARE_SIDE_M, SQUARE_SIDE_M, -ALTITUDE_M),
            Vector3::new(0.0, SQUARE_SIDE_M, -ALTITUDE_M),
        ];
        let mut legs = vec![leg(1.0, Vector3::zeros(), corners[0], 5.0, 0)];
        let mut t = 6.0;
        let leg_s = SQUARE_SIDE_M / SPEED_MPS;
        let mut seq = 1;
        let mut k = 0;
        while t + leg_s <= duration_s - 6.0 {
            let from = corners[k % 4];
            let to = corners[(k + 1) % 4];
            legs.push(leg(t, from, to, leg_s, seq));
            seq += 1;
            k += 1;
            t += leg_s;
        }
        let last = legs.last().unwrap().to;
        let land_at = duration_s - 6.0;
        legs.push(leg(
            land_at,
            last,
            Vector3::new(last.x, last.y, 0.0),
            5.0,
            seq,
        ));
        Self { duration_s, legs }
    }

    fn armed(&self, t: f64) -> bool {
        (1.0..self.duration_s - 0.5).contains(&t)
    }

    fn leg_at(&self, t: f64) -> Option<usize> {
        self.legs.iter().rposition(|l| t >= l.start_s)
    }

    /// (position, velocity) setpoint.
    fn setpoint(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let Some(i) = self.leg_at(t) else {
            return (Vector3::zeros(), Vector3::zeros());
        };
        let Leg {
            start_s: t0,
            from: a,
            to: b,
            duration_s: d,
            ..
        } = self.legs[i];
        let s = ((t - t0) / d).clamp(0.0, 1.0);
        let v = if s < 1.0 {
            (b - a) / d
        } else {
            Vector3::zeros()
        };
        (a + (b - a) * s, v)
    }

    fn mode(&self, t: f64) -> &'static str {
        match self.leg_at(t) {
            None => "standby",
            Some(0) => "takeoff",
            Some(i) if i + 1 == self.legs.len() => "land",
            Some(_) => "mission",
        }
    }

    fn path_length_m(&self) -> f64 {
        self.legs.iter().map(|l| (l.to - l.from).norm()).sum()
    }

    /// Fraction of armed motor samples that are saturated: the first 2 s after arming.
    fn saturated(&self, t: f64) -> bool {
        (1.0..3.0).contains(&t)
    }
}

struct Flight {
    path: PathBuf,
    plan: Plan,
    bytes: u64,
    gps_pos_fusions: u64,
    gps_pos_rejected: u64,
}

fn fly(name: &str, duration_s: f64, options: RecorderOptions) -> Flight {
    let path = out_dir().join(name);
    let plan = Plan::new(duration_s);
    let home = Geodetic {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_amsl_m: 488.0,
    };
    let frame = LocalFrame::new(home);
    let mut meta = FlightMetadata::new("x500", "cascade", "synthetic", "square", 7);
    meta.home = format!("{},{},{}", home.lat_deg, home.lon_deg, home.alt_amsl_m);
    let mut rec = FlightRecorder::create_with_options(&path, &meta, options).unwrap();
    rec.attach(0, "plan.txt", "text/plain", b"a synthetic square")
        .unwrap();
    let mut noise = Rng::new(0x9E37_79B9_7F4A_7C15);

    for i in 0..40 {
        let p = ParameterRecord {
            name: format!("PARAM_{i:02}"),
            value: i as f64 * 0.5,
            previous: None,
            reason: ParameterReason::Initial,
            source: None,
        };
        rec.record(topics::PARAMETERS, 0, &p).unwrap();
    }
    let waypoints: Vec<(u32, Vector3<f64>)> = plan.legs.iter().map(|l| (l.seq, l.to)).collect();
    rec.record(
        topics::SCENE_MISSION,
        0,
        &SceneUpdate::mission(
            0,
            &MissionScene {
                waypoints,
                acceptance_radius_m: 0.5,
                fence_ned_m: vec![
                    Vector3::new(-10.0, -10.0, 0.0),
                    Vector3::new(30.0, -10.0, 0.0),
                    Vector3::new(30.0, 30.0, 0.0),
                    Vector3::new(-10.0, 30.0, 0.0),
                ],
                obstacles_ned_m: vec![(
                    Vector3::new(10.0, 10.0, -2.0),
                    Vector3::new(2.0, 2.0, 4.0),
                )],
            },
        ),
    )
    .unwrap();

    let (mut gps_pos_fusions, mut gps_pos_rejected) = (0, 0);
    let mut last_status: Option<(String, bool)> = None;
    let mut last_leg: Option<usize> = None;
    let n_frames = (duration_s * RATE_HZ as f64) as u64;
    for k in 0..n_frames {
        let t_us = k * DT_US;
        let t = t_us as f64 * 1e-6;
        let armed = plan.armed(t);
        let (sp, sp_vel) = plan.setpoint(t);
        let pos = sp + Vector3::new(0.0, TRACKING_OFFSET_E_M, 0.0);
        let yaw = (t * 0.05).sin();
        let att =
            UnitQuaternion::from_euler_angles(0.02 * (t * 1.3).sin(), -0.03 * (t * 0.7).cos(), yaw);
        let rates = Vector3::new(0.01 * t.cos(), 0.02 * t.sin(), 0.05 * (t * 0.05).cos());

        // Sensors.
        let imu = SensorFrame {
            time_us: t_us,
            accel_frd_mps2: Vector3::new(0.0, 0.0, -9.80665) + noise.normal3(0.05),
            gyro_frd_radps: rates + noise.normal3(0.005),
            mag_frd_gauss: None,
            baro: None,
        };
        rec.record_imu(&imu).unwrap();
        if k % 5 == 0 {
            let b = BaroSample {
                abs_pressure_hpa: 1013.25 - 0.12 * (-pos.z) + 0.01 * noise.normal(),
                pressure_alt_m: home.alt_amsl_m - pos.z + 0.1 * noise.normal(),
                temperature_c: 15.0,
            };
            rec.record_baro(t_us, BaroRecord::new(&b)).unwrap();
            rec.record_mag(
                t_us,
                MagRecord::new(&(Vector3::new(0.21, 0.0, 0.42) + noise.normal3(0.005))),
            )
            .unwrap();
            let baro_innov = 0.1 * noise.normal();
            rec.record_batched_fusion(
                BatchedFusion::Baro,
                t_us,
                InnovationRecord::new(
                    &[baro_innov],
                    &[0.01],
                    baro_innov * baro_innov / (25.0 * 0.01),
                    true,
                ),
            )
            .unwrap();
            if k % 12 == 0 {
                // A stereo frame (20 Hz in the estimator, 30 ms old; here every 12th 50 Hz step).
                let fused = 15 + (k / 60 % 5) as u32;
                let v = autopilot::estimation::eskf::frontend::VisionStep {
                    image_time_us: t_us.saturating_sub(30_000),
                    report: autopilot::estimation::eskf::vision::VisionReport {
                        features: fused + 1,
                        fused,
                        rejected: 1,
                        skipped: 0,
                        max_test_ratio: 0.5 + 0.1 * noise.normal().abs(),
                        innovation_rms_px: 1.0 + 0.05 * noise.normal(),
                        mean_nis: 4.0 + 0.3 * noise.normal(),
                    },
                    mean_track_frames: 12.0,
                    ended_tracks: [1, 0, 0, 2, 0, 0, 0, 0],
                };
                rec.record(topics::VISION, t_us, &VisionRecord::from_step(&v))
                    .unwrap();
            }
            if armed && k % 25 == 0 {
                // Drag: body x and y specific force, 20 Hz in the air in the estimator (10 here).
                let d = [0.05 * noise.normal(), 0.05 * noise.normal()];
                rec.record(
                    topics::INNOVATIONS_DRAG,
                    t_us,
                    &InnovationRecord::new(&d, &[0.01, 0.01], d[0] * d[0] / (25.0 * 0.01), true),
                )
                .unwrap();
            }
            let mag_innov = 0.02 * noise.normal();
            rec.record_batched_fusion(
                BatchedFusion::Mag,
                t_us,
                InnovationRecord::new(
                    &[mag_innov],
                    &[0.0004],
                    mag_innov * mag_innov / (25.0 * 0.0004),
                    true,
                ),
            )
            .unwrap();
        }
        if k % 25 == 0 && k > 0 {
            let measured_us = t_us - 50_000;
            let (m_sp, _) = plan.setpoint(measured_us as f64 * 1e-6);
            let m_pos = m_sp + Vector3::new(0.0, TRACKING_OFFSET_E_M, 0.0);
            let fix = GpsFix {
                time_us: measured_us,
                position: frame.to_geodetic(
                    &(m_pos
                        + Vector3::new(
                            0.5 * noise.normal(),
                            0.5 * noise.normal(),
                            0.8 * noise.normal(),
                        )),
                ),
                vel_ned_mps: sp_vel + noise.normal3(0.1),
                eph_m: 0.5,
                epv_m: 0.8,
                fix_type: 3,
                satellites: 12,
            };
            rec.record(topics::GPS, t_us, &GpsRecord::new(&fix, Some(&frame)))
                .unwrap();
            // The battery at 10 Hz too, draining 0.1 % a second.
            let battery = link::battery::BatteryReading {
                voltage_v: 16.0 - 0.01 * t,
                cells: 4,
                current_a: 18.0,
                consumed_mah: 5.0 * t,
                consumed_j: 288.0 * t,
                remaining: 1.0 - 0.001 * t,
                temperature_c: 25.0,
            };
            rec.record(topics::BATTERY, t_us, &BatteryRecord::new(&battery))
                .unwrap();
            rec.record(
                topics::LOCATION,
                t_us,
                &LocationFix::new(
                    t_us,
                    fix.position.lat_deg,
                    fix.position.lon_deg,
                    fix.position.alt_amsl_m,
                    0.5,
                    0.8,
                ),
            )
            .unwrap();
            gps_pos_fusions += 1;
            let reject = gps_pos_fusions % GPS_REJECT_EVERY == 0;
            let innov = noise.normal3(0.5);
            let ratio = if reject {
                1.5
            } else {
                0.2 + 0.5 * noise.uniform()
            };
            if reject {
                gps_pos_rejected += 1;
            }
            rec.record(
                topics::INNOVATIONS_GPS_POS,
                t_us,
                &InnovationRecord::new(innov.as_slice(), &[0.3, 0.3, 0.7], ratio, !reject),
            )
            .unwrap();
            rec.record(
                topics::INNOVATIONS_GPS_VEL,
                t_us,
                &InnovationRecord::new(
                    noise.normal3(0.1).as_slice(),
                    &[0.02, 0.02, 0.03],
                    0.1 + 0.3 * noise.uniform(),
                    true,
                ),
            )
            .unwrap();
        }

        // Truth and estimate.
        let truth = TruthState {
            time_us: t_us,
            attitude: att,
            rates_frd_radps: rates,
            position: frame.to_geodetic(&pos),
            vel_ned_mps: sp_vel,
            accel_ned_mps2: Vector3::zeros(),
        };
        if rec.wants(topics::TRUTH, t_us) {
            rec.record(topics::TRUTH, t_us, &TruthStateRecord::new(&truth, &frame))
                .unwrap();
        }
        rec.record(
            topics::POSE_TRUTH,
            t_us,
            &PoseInFrame::from_ned(t_us, &pos, &att),
        )
        .unwrap();
        let est_pos = pos + Vector3::new(ESTIMATE_OFFSET_N_M, 0.0, 0.0);
        let nav = NavState {
            time_us: t_us,
            pos_ned_m: est_pos,
            vel_ned_mps: sp_vel,
            attitude: att,
            rates_frd_radps: rates,
        };
        if rec.wants(topics::ESTIMATOR_STATE, t_us) {
            let sigma = Vector3::new(0.35, 0.35, 0.5);
            let st = EstimatorStateRecord::from_nav(&nav, true)
                .with_biases(
                    &Vector3::new(0.01, -0.02, 0.03),
                    &Vector3::new(1e-4, 2e-4, -1e-4),
                )
                .with_sigma(
                    StateSigmas::new(&sigma, &(sigma * 0.2), &Vector3::new(0.01, 0.01, 0.05))
                        .with_biases(&Vector3::repeat(0.01), &Vector3::repeat(1e-4)),
                );
            rec.record(topics::ESTIMATOR_STATE, t_us, &st).unwrap();
        }
        rec.record(
            topics::POSE_ESTIMATE,
            t_us,
            &PoseInFrame::from_ned(t_us, &est_pos, &att),
        )
        .unwrap();
        rec.record(
            topics::TF,
            t_us,
            &FrameTransform::body_from_ned(t_us, &est_pos, &att),
        )
        .unwrap();
        if rec.wants(topics::LOCATION_ESTIMATE, t_us) {
            let g = frame.to_geodetic(&est_pos);
            rec.record(
                topics::LOCATION_ESTIMATE,
                t_us,
                &LocationFix::new(t_us, g.lat_deg, g.lon_deg, g.alt_amsl_m, 0.35, 0.5),
            )
            .unwrap();
        }

        // Control cascade (while armed).
        if armed {
            let psp = PositionSetpoint {
                pos_ned_m: sp,
                vel_ff_ned_mps: sp_vel,
                acc_ff_ned_mps2: Vector3::zeros(),
                yaw_rad: yaw,
                climb_override_mps: None,
                acceleration_only: [false; 3],
            };
            rec.record(
                topics::SETPOINT_POSITION,
                t_us,
                &PositionSetpointRecord::new(&psp),
            )
            .unwrap();
            rec.record(
                topics::SETPOINT_VELOCITY,
                t_us,
                &VelocitySetpointRecord::new(&VelocitySetpoint {
                    vel_ned_mps: sp_vel,
                    acc_ned_mps2: Vector3::zeros(),
                }),
            )
            .unwrap();
            let asp = AttitudeSetpoint {
                attitude: att,
                thrust_n: 20.0 + 0.2 * noise.normal(),
            };
            rec.record(
                topics::SETPOINT_ATTITUDE,
                t_us,
                &AttitudeSetpointRecord::new(&asp),
            )
            .unwrap();
            rec.record(
                topics::SETPOINT_RATES,
                t_us,
                &RateSetpointRecord::new(&RateSetpoint {
                    rates_frd_radps: rates,
                }),
            )
            .unwrap();
            rec.record(
                topics::THRUST_TORQUE,
                t_us,
                &ThrustTorqueRecord::new(&ThrustTorque {
                    torque_frd_nm: noise.normal3(0.01),
                    thrust_n: asp.thrust_n,
                }),
            )
            .unwrap();
            let sat = plan.saturated(t);
            let mut m = MotorCommands::OFF;
            for (j, u) in m.motors.iter_mut().enumerate() {
                *u = if sat && j == 0 {
                    1.0
                } else {
                    0.55 + 0.02 * noise.normal()
                };
            }
            m.saturated = sat;
            rec.record(topics::MOTORS, t_us, &MotorsRecord::new(&m))
                .unwrap();
        }

        // Mission.
        let leg = plan.leg_at(t);
        if leg != last_leg {
            if let Some(prev) = last_leg {
                let l = &plan.legs[prev];
                rec.record(
                    topics::MISSION_EVENTS,
                    t_us,
                    &MissionEventRecord {
                        seq: l.seq,
                        event: MissionEventKind::Reached,
                        item: "waypoint".into(),
                        target_ned_m: Some(Vec3::rounded(&l.to, 3)),
                        detail: None,
                    },
                )
                .unwrap();
            }
            if let Some(i) = leg {
                let l = &plan.legs[i];
                rec.record(
                    topics::MISSION_EVENTS,
                    t_us,
                    &MissionEventRecord {
                        seq: l.seq,
                        event: MissionEventKind::Started,
                        item: if i == 0 {
                            "takeoff"
                        } else if i + 1 == plan.legs.len() {
                            "land"
                        } else {
                            "waypoint"
                        }
                        .into(),
                        target_ned_m: Some(Vec3::rounded(&l.to, 3)),
                        detail: None,
                    },
                )
                .unwrap();
            }
            last_leg = leg;
        }
        if let Some(i) = leg.filter(|_| armed) {
            let l = &plan.legs[i];
            if rec.wants(topics::MISSION_PROGRESS, t_us) {
                rec.record(
                    topics::MISSION_PROGRESS,
                    t_us,
                    &MissionProgressRecord {
                        current_seq: l.seq,
                        total_items: plan.legs.len() as u32,
                        item: "waypoint".into(),
                        target_ned_m: Some(Vec3::rounded(&l.to, 3)),
                        distance_to_target_m: Some((l.to - pos).norm()),
                    },
                )
                .unwrap();
            }
            if plan.mode(t) == "mission" {
                let dz = CROSS_TRACK_AMPLITUDE_M * (std::f64::consts::TAU * 0.2 * t).sin();
                let ct = CrossTrackRecord {
                    cross_track_m: -dz,
                    dz_m: dz,
                    path_deviation_m: Some(dz.abs()),
                    vertical_m: 0.0,
                    along_track_m: ((t - l.start_s) * SPEED_MPS).min(SQUARE_SIDE_M),
                    leg_length_m: SQUARE_SIDE_M,
                    from_seq: l.seq - 1,
                    to_seq: l.seq,
                };
                rec.record(topics::CROSS_TRACK, t_us, &ct).unwrap();
            }
        }

        // Status and events.
        let status = (plan.mode(t).to_string(), armed);
        if last_status.as_ref() != Some(&status) {
            rec.record(
                topics::VEHICLE_STATUS,
                t_us,
                &VehicleStatusRecord {
                    mode: status.0.clone(),
                    armed,
                    flight_status: if armed {
                        "flying"
                    } else if t > 2.0 {
                        "landed"
                    } else {
                        "waiting"
                    }
                    .into(),
                    state_source: Some("synthetic".into()),
                },
            )
            .unwrap();
            rec.record(
                topics::LOG,
                t_us,
                &Log::new(
                    t_us,
                    LogLevel::Info,
                    "commander",
                    format!("mode {}", status.0),
                ),
            )
            .unwrap();
            last_status = Some(status);
        }
        if k == 10 * RATE_HZ {
            rec.record(
                topics::GCS_COMMANDS,
                t_us,
                &GcsCommandRecord {
                    command: "MAV_CMD_DO_CHANGE_SPEED".into(),
                    command_id: Some(178),
                    params: vec![1.0, 4.0, -1.0, 0.0, 0.0, 0.0, 0.0],
                    source_system: 255,
                    source_component: 190,
                    result: "ACCEPTED".into(),
                    link: Some("udp:14550".into()),
                    detail: None,
                },
            )
            .unwrap();
            rec.record(
                topics::PARAMETERS,
                t_us,
                &ParameterRecord {
                    name: "PARAM_03".into(),
                    value: 4.0,
                    previous: Some(1.5),
                    reason: ParameterReason::Changed,
                    source: Some("gcs 255/190".into()),
                },
            )
            .unwrap();
        }
        if k == 20 * RATE_HZ {
            rec.record(
                topics::FAILSAFE,
                t_us,
                &FailsafeRecord {
                    kind: "gcs_lost".into(),
                    action: "none".into(),
                    active: true,
                    detail: "no heartbeat for 5 s".into(),
                },
            )
            .unwrap();
            rec.record(
                topics::LOG,
                t_us,
                &Log::new(t_us, LogLevel::Warning, "commander", "ground station lost"),
            )
            .unwrap();
        }
    }
    let summary = rec.finish().unwrap();
    Flight {
        path,
        plan,
        bytes: summary.bytes,
        gps_pos_fusions,
        gps_pos_rejected,
    }
}

fn approx(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tolerance {tol})");
}

#[test]
fn review_reads_back_the_numbers_of_a_synthetic_flight() {
    let f = fly("synthetic_60s.mcap", 60.0, RecorderOptions::default());
    let r = review(&f.path).unwrap();
    println!("{r}");
    assert!(r.complete && r.cut_off.is_none());
    assert_eq!(r.metadata.get("vehicle").map(String::as_str), Some("x500"));
    assert_eq!(r.metadata.get("seed").map(String::as_str), Some("7"));
    // The last message is the IMU batch logged at 59.96 s (its 10 samples to 59.996 s); the
    // last baro, mag and fusion batches are logged at 59.90 s (5 samples at 50 Hz).
    approx(r.duration_s, 60.0 - 10.0 / 250.0, 1e-9, "duration");

    // Every topic is there, with its schema.
    for (topic, schema) in topics::all() {
        let t = r
            .topics
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} missing"));
        assert_eq!(t.schema, schema, "{topic}");
        assert_eq!(t.undecodable, 0, "{topic}");
    }
    assert_eq!(
        r.topics["/sensors/imu"].messages,
        60 * RATE_HZ / IMU_BATCH as u64
    );
    approx(
        r.topics["/sensors/imu"].max_gap_s,
        IMU_BATCH as f64 / RATE_HZ as f64,
        1e-9,
        "IMU batches",
    );
    approx(
        r.topics["/estimator/state"].rate_hz().unwrap(),
        25.0,
        0.01,
        "estimator rate",
    );
    // A stereo frame every 12th 50 Hz step, each with one rejected feature and tracks ended in
    // the 1-frame and 5-8-frame bins; the estimate's drift sampled along the distance.
    let v = r.vision.as_ref().expect("the vision section");
    assert_eq!(v.frames, 60 * 50 / 12);
    assert_eq!(v.rejected, v.frames);
    assert_eq!(v.ended_tracks[0], v.frames);
    assert_eq!(v.ended_tracks[3], 2 * v.frames);
    approx(v.fused_per_frame, 17.0, 0.05, "fused per frame");
    approx(v.mean_nis, 4.0, 0.1, "mean NIS");
    assert!(v.drift.len() >= 10, "{:?}", v.drift);
    assert!(v.drift.windows(2).all(|w| w[1].0 > w[0].0), "{:?}", v.drift);

    // Known errors come back.
    let e = r.estimator_position_error.unwrap();
    approx(
        e.north.rms,
        ESTIMATE_OFFSET_N_M,
        2e-4,
        "estimator north RMS",
    );
    approx(
        e.north.mean,
        ESTIMATE_OFFSET_N_M,
        2e-4,
        "estimator north mean",
    );
    approx(
        e.north.max_abs,
        ESTIMATE_OFFSET_N_M,
        2e-4,
        "estimator north max",
    );
    assert!(e.east.rms < 2e-4 && e.down.rms < 2e-4, "{e:?}");
    assert!(r.estimator_velocity_error.unwrap().total.max_abs < 2e-4);
    let tr = r.tracking_error.unwrap();
    approx(tr.east.rms, TRACKING_OFFSET_E_M, 2e-4, "tracking east RMS");
    assert!(tr.north.rms < 2e-4 && tr.down.rms < 2e-4, "{tr:?}");
    let gps = r.gps_position_error.unwrap();
    approx(
        gps.horizontal.rms,
        0.5 * 2f64.sqrt(),
        0.1,
        "GPS horizontal RMS",
    );
    let ct = r.cross_track.unwrap();
    approx(
        ct.horizontal.max_abs,
        CROSS_TRACK_AMPLITUDE_M,
        1e-3,
        "cross-track max",
    );
    approx(
        ct.horizontal.rms,
        CROSS_TRACK_AMPLITUDE_M / 2f64.sqrt(),
        2e-3,
        "cross-track RMS",
    );
    approx(
        r.distance_flown_m.unwrap(),
        f.plan.path_length_m(),
        0.5,
        "distance flown",
    );
    approx(r.max_altitude_m.unwrap(), ALTITUDE_M, 1e-3, "max altitude");

    // Innovations, rejections.
    let g = &r.innovations["gps_pos"];
    assert_eq!(g.fusions as u64, f.gps_pos_fusions);
    assert_eq!(g.rejected as u64, f.gps_pos_rejected);
    approx(
        g.fraction_below_1,
        1.0 - f.gps_pos_rejected as f64 / f.gps_pos_fusions as f64,
        1e-12,
        "fraction < 1",
    );
    approx(g.max_test_ratio, 1.5, 1e-12, "max test ratio");
    assert!(
        r.anomalies.iter().any(|a| a.kind == "innovations_gated"),
        "{:?}",
        r.anomalies
    );
    assert_eq!(r.innovations["baro"].fusions, 60 * 50);

    // Timeline, mission, motors, events.
    let modes: Vec<&str> = r.timeline.iter().map(|c| c.mode.as_str()).collect();
    assert_eq!(modes, ["standby", "takeoff", "mission", "land", "land"]);
    approx(r.armed_time_s, 58.5, 1e-9, "armed time");
    assert_eq!(r.mission_items.len(), f.plan.legs.len());
    for (it, leg) in r.mission_items.iter().zip(&f.plan.legs) {
        approx(it.started_s.unwrap(), leg.start_s, 1e-9, "item start");
    }
    approx(
        r.mission_items[1].reached_s.unwrap(),
        6.0 + SQUARE_SIDE_M / SPEED_MPS,
        1e-9,
        "item 1 reached",
    );
    let m = r.motors.as_ref().unwrap();
    approx(
        m.saturated_fraction,
        2.0 / 58.5,
        0.002,
        "saturated fraction",
    );
    assert!(!r.anomalies.iter().any(|a| a.kind == "motors_saturated"));
    assert_eq!(r.failsafes.len(), 1);
    assert_eq!(r.gcs_commands.len(), 1);
    assert_eq!(r.warnings.len(), 1);
    assert_eq!(r.parameters_at_start, 40);
    assert_eq!(r.parameter_changes.len(), 1);
    assert!(!r.estimator_error_over_time.is_empty());

    // The JSON form serializes.
    let json = serde_json::to_string_pretty(&r).unwrap();
    assert!(json.contains("\"estimator_position_error\""));

    // Plots and the HTML page.
    let log = autopilot::log::load(&f.path).unwrap();
    let dir = out_dir().join("plots");
    let t0 = Instant::now();
    let plots = write_plots(&log, &dir).unwrap();
    println!(
        "wrote {} plots in {:.2} s to {}",
        plots.len(),
        t0.elapsed().as_secs_f64(),
        dir.display()
    );
    assert_eq!(plots.len(), 7, "{plots:?}");
    // No world: no world views, no world report (the mission's own obstacle box is not one).
    assert!(log.blocks.is_empty() && log.routes.is_empty());
    assert!(r.world.is_none());
    assert!(json.contains("\"world\": null"));
    assert!(
        !plots.iter().any(|p| p.to_string_lossy().contains("world_")),
        "{plots:?}"
    );
    for p in &plots {
        assert!(
            std::fs::metadata(p).unwrap().len() > 10_000,
            "{}",
            p.display()
        );
    }
    let html = out_dir().join("review.html");
    write_html(&r, &plots, &html).unwrap();
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("data:image/png;base64,iVBOR"));
    assert!(page.contains("estimator position"));
}

#[test]
fn a_cut_off_file_is_read_up_to_its_last_complete_record() {
    // Small chunks so the cut points fall between and inside many chunks.
    let opts = RecorderOptions {
        chunk_size_bytes: 64 * 1024,
        ..RecorderOptions::default()
    };
    let f = fly("synthetic_cut.mcap", 20.0, opts);
    let bytes = std::fs::read(&f.path).unwrap();
    let full = read_bytes(&f.path, &bytes).unwrap();
    let total: u64 = full.topics.values().map(|t| t.messages).sum();
    let len = bytes.len();
    let mut cuts: Vec<usize> = vec![1, 4, 8, 9, 20, 50, 100, 300, 1000, 5000];
    cuts.extend((1..20).map(|k| k * len / 20));
    cuts.extend([len - 1000, len - 100, len - 30, len - 9, len - 8, len - 1]);
    let mut last_messages = 0;
    for cut in cuts {
        let path = out_dir().join(format!("cut_{cut}.mcap"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        match review(&path) {
            Ok(r) => {
                let n: u64 = r.topics.values().map(|t| t.messages).sum();
                assert!(r.cut_off.is_some(), "cut at {cut} of {len} not reported");
                assert!(
                    n >= last_messages,
                    "cut at {cut}: {n} < {last_messages} messages"
                );
                assert!(n <= total);
                assert!(r.anomalies.iter().any(|a| a.kind == "log_cut_off"));
                last_messages = n;
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.contains(&path.display().to_string()), "{msg}");
                panic!("cut at {cut} of {len}: {msg}");
            }
        }
        std::fs::remove_file(&path).unwrap();
    }
    // Half the file holds about half the flight.
    let half = read_bytes(&f.path, &bytes[..len / 2]).unwrap();
    let n_half: u64 = half.topics.values().map(|t| t.messages).sum();
    assert!(n_half as f64 > 0.3 * total as f64, "{n_half} of {total}");
    assert!(
        last_messages as f64 > 0.95 * total as f64,
        "{last_messages} of {total}"
    );
}

#[test]
fn a_killed_recorder_leaves_everything_up_to_the_last_flush() {
    let path = out_dir().join("killed.mcap");
    let opts = RecorderOptions {
        flush_interval: Duration::ZERO,
        ..RecorderOptions::default()
    };
    let mut rec =
        FlightRecorder::create_with_options(&path, &FlightMetadata::default(), opts).unwrap();
    let baro = BaroRecord {
        pressure_hpa: 1000.0,
        pressure_alt_m: 100.0,
        temperature_c: 15.0,
    };
    for k in 0..100 {
        rec.record_baro(k * DT_US, baro).unwrap();
    }
    // A kill: no finish, no destructor.
    std::mem::forget(rec);
    let r = review(&path).unwrap();
    assert_eq!(
        r.topics["/sensors/baro"].messages,
        100 / SENSOR_BATCH as u64,
        "every full batch"
    );
    assert!(!r.complete);
    assert!(
        r.cut_off.as_deref().unwrap().contains("did not finish"),
        "{:?}",
        r.cut_off
    );
}

/// Issue 18: faster than real time, the wall-clock flush alone left many seconds of flight in
/// memory; the recorder also flushes every simulated second, so a kill loses at most ~1 s.
#[test]
fn a_killed_recorder_loses_at_most_a_second_of_flight_whatever_the_speed() {
    let path = out_dir().join("killed-fast.mcap");
    let opts = RecorderOptions {
        // No wall-clock flush during the test: only simulated time can trigger one.
        flush_interval: Duration::from_secs(3600),
        ..RecorderOptions::default()
    };
    let mut rec =
        FlightRecorder::create_with_options(&path, &FlightMetadata::default(), opts).unwrap();
    let motors = MotorsRecord::new(&MotorCommands::OFF);
    // 10.5 s of flight at 250 Hz, written as fast as it goes.
    for k in 0..2625u64 {
        rec.record(topics::MOTORS, k * 4000, &motors).unwrap();
    }
    std::mem::forget(rec);
    let r = review(&path).unwrap();
    assert!(!r.complete);
    assert!(r.duration_s >= 9.4, "{} s of 10.5 read", r.duration_s);
}

#[test]
fn decimated_topics_keep_their_rates_and_the_slower_ones_shifted_slots() {
    let path = out_dir().join("slots.mcap");
    let mut rec = FlightRecorder::create(&path, &FlightMetadata::default()).unwrap();
    let motors = MotorsRecord::new(&MotorCommands::OFF);
    let rates = RateSetpointRecord {
        rates_frd_radps: Vec3::new(0.0, 0.0, 0.0),
    };
    let (mut kept_motors, mut kept_rates) = (Vec::new(), Vec::new());
    // Every 250 Hz frame for 1 s, as the flight logger offers them.
    for k in 0..250u64 {
        let t_us = k * 4000;
        if rec.record(topics::MOTORS, t_us, &motors).unwrap() {
            kept_motors.push(t_us / 1000);
        }
        if rec.record(topics::SETPOINT_RATES, t_us, &rates).unwrap() {
            kept_rates.push(t_us / 1000);
        }
    }
    rec.finish().unwrap();
    // 25 Hz on the 40 ms instants from t = 0.
    assert_eq!(kept_motors, (0..25).map(|i| i * 40).collect::<Vec<_>>());
    // 10 Hz, the first message at once, then 12 ms after each 100 ms instant: never in a frame
    // that also opens a 25 Hz slot.
    let phase_ms = topics::SETPOINT_RATES.phase_us / 1000;
    assert_eq!(phase_ms, 12);
    let mut want = vec![0];
    want.extend((0..10).map(|i| i * 100 + phase_ms));
    assert_eq!(kept_rates, want);
    assert!(kept_rates[1..].iter().all(|t| t % 40 != 0));
}

#[test]
fn time_going_back_on_a_topic_is_refused() {
    let path = out_dir().join("back.mcap");
    let mut rec = FlightRecorder::create(&path, &FlightMetadata::default()).unwrap();
    let s = VehicleStatusRecord {
        mode: "a".into(),
        armed: false,
        flight_status: "waiting".into(),
        state_source: None,
    };
    rec.record(topics::VEHICLE_STATUS, 2000, &s).unwrap();
    let e = rec.record(topics::VEHICLE_STATUS, 1000, &s).unwrap_err();
    assert!(e.to_string().contains("/vehicle/status"), "{e}");
    // Also on a decimated topic (not silently dropped as "not due yet").
    let m = MotorsRecord::new(&MotorCommands::OFF);
    rec.record(topics::MOTORS, 2000, &m).unwrap();
    assert!(rec.record(topics::MOTORS, 1000, &m).is_err());
    assert!(!rec.record(topics::MOTORS, 3000, &m).unwrap(), "decimated");
    rec.finish().unwrap();
}

#[test]
fn foreign_empty_and_damaged_files_are_refused_by_name() {
    let dir = out_dir();
    let not_mcap = dir.join("not_a_log.txt");
    std::fs::write(&not_mcap, b"hello, this is not an MCAP file").unwrap();
    let e = review(&not_mcap).unwrap_err();
    assert!(matches!(e, ReviewError::NotMcap { .. }), "{e}");
    assert!(e.to_string().contains("not_a_log.txt"), "{e}");

    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let e = review(&empty).unwrap_err();
    assert!(
        e.to_string().contains("empty.mcap") && e.to_string().contains("empty"),
        "{e}"
    );

    let missing = dir.join("missing.mcap");
    let e = review(&missing).unwrap_err();
    assert!(e.to_string().contains("missing.mcap"), "{e}");

    // Flipped bytes inside the data: an error naming the file, or a readable prefix; never a panic.
    let f = fly("synthetic_damaged.mcap", 10.0, RecorderOptions::default());
    let mut bytes = std::fs::read(&f.path).unwrap();
    let n = bytes.len();
    for i in (n / 3..n / 3 + 64).step_by(3) {
        bytes[i] ^= 0x5A;
    }
    let damaged = dir.join("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();
    match review(&damaged) {
        Err(e) => {
            println!("damaged file: {e}");
            assert!(e.to_string().contains("damaged.mcap"), "{e}");
        }
        Ok(r) => panic!("a damaged file was read as good: {:?}", r.cut_off),
    }
}

#[test]
fn the_reference_python_reader_accepts_the_file() {
    let Some(python) = venv::python_with_mcap() else {
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let f = fly("synthetic_python.mcap", 25.0, RecorderOptions::default());
    let expected: Vec<&str> = topics::all().iter().map(|(t, _)| *t).collect();
    let out = std::process::Command::new(&python)
        .arg(root.join("tests/python/check_mcap.py"))
        .arg(&f.path)
        .arg(serde_json::to_string(&expected).unwrap())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "check_mcap.py failed");
    assert!(stdout.contains("/sensors/imu"));
}

#[test]
fn size_per_flight_minute_and_review_time() {
    let f = fly("synthetic_size.mcap", 60.0, RecorderOptions::default());
    let per_min = f.bytes as f64 * 60.0 / f.plan.duration_s;
    let full = fly(
        "synthetic_size_full.mcap",
        60.0,
        RecorderOptions {
            full_rate: true,
            ..RecorderOptions::default()
        },
    );
    for level in [1, 3, 6, 9] {
        let t = Instant::now();
        let g = fly(
            &format!("synthetic_level{level}.mcap"),
            60.0,
            RecorderOptions {
                compression_level: level,
                ..RecorderOptions::default()
            },
        );
        println!(
            "zstd level {level}: {:.0} kB per flight minute, flight written in {:.3} s wall",
            g.bytes as f64 / 1000.0,
            t.elapsed().as_secs_f64()
        );
    }
    let log = autopilot::log::load(&f.path).unwrap();
    let mut by_topic: Vec<(&String, u64)> =
        log.topics.iter().map(|(k, t)| (k, t.messages)).collect();
    by_topic.sort_by_key(|(_, n)| std::cmp::Reverse(*n));
    println!("messages per flight minute: {by_topic:?}");
    println!(
        "MCAP size: {:.0} kB per flight minute at the default rates ({:.0} kB with every topic at 250 Hz)",
        per_min / 1000.0,
        full.bytes as f64 / 1000.0
    );
    assert!(per_min <= 2.0e6, "{per_min} bytes per flight minute");

    let t0 = Instant::now();
    let long = fly("synthetic_10min.mcap", 600.0, RecorderOptions::default());
    let write_s = t0.elapsed().as_secs_f64();
    let mut times = Vec::new();
    let mut report = None;
    for _ in 0..3 {
        let t = Instant::now();
        report = Some(review(&long.path).unwrap());
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let r = report.unwrap();
    println!(
        "10-minute flight: {:.2} MB ({:.0} kB per minute), written in {:.2} s wall (with the \
         synthetic generator); review median {:.3} s of {:?}",
        long.bytes as f64 / 1e6,
        long.bytes as f64 / 10.0 / 1000.0,
        write_s,
        times[1],
        times
    );
    approx(
        r.estimator_position_error.unwrap().north.rms,
        ESTIMATE_OFFSET_N_M,
        2e-4,
        "10 min north RMS",
    );
}

/// Pixels of exactly `rgb` in the PNG at `path`.
fn pixels_of(path: &Path, rgb: (u8, u8, u8)) -> usize {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    assert!(channels >= 3, "{}: {:?}", path.display(), info.color_type);
    buf[..info.buffer_size()]
        .chunks_exact(channels)
        .filter(|p| (p[0], p[1], p[2]) == rgb)
        .count()
}

fn rgb(c: plotters::style::RGBColor) -> (u8, u8, u8) {
    (c.0, c.1, c.2)
}

/// A short flight in a world of two blocks, as the flight logger writes one: the world's blocks
/// (`SceneUpdate::world`) when the file opens, each planned route (`SceneUpdate::route`) with
/// its `/log` line. Returns the blocks (centre, size; NED) and the routes (time s, item, points).
#[allow(clippy::type_complexity)]
fn fly_world(
    name: &str,
) -> (
    PathBuf,
    Vec<(Vector3<f64>, Vector3<f64>)>,
    Vec<(f64, Option<u32>, Vec<Vector3<f64>>)>,
) {
    let path = out_dir().join(name);
    let home = Geodetic {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_amsl_m: 488.0,
    };
    let frame = LocalFrame::new(home);
    let meta = FlightMetadata::new("crazyflie", "cascade", "synthetic", "world", 3);
    let mut rec = FlightRecorder::create(&path, &meta).unwrap();
    // A low block the track passes over (1 m high, longer east than north), and a wall 0.3 m
    // east of the track (within the side view's corridor).
    let blocks = vec![
        (Vector3::new(5.0, 0.0, -0.5), Vector3::new(2.0, 4.0, 1.0)),
        (Vector3::new(14.0, 0.4, -1.5), Vector3::new(4.0, 0.2, 3.0)),
    ];
    rec.record(topics::SCENE_MISSION, 0, &SceneUpdate::world(0, &blocks))
        .unwrap();
    let routes = vec![
        (
            2.0,
            Some(1),
            vec![
                Vector3::new(0.0, 0.0, -2.0),
                Vector3::new(8.0, -0.5, -2.0),
                Vector3::new(20.0, 0.0, -2.0),
            ],
        ),
        (
            12.0,
            None,
            vec![Vector3::new(20.0, 0.0, -2.0), Vector3::new(20.0, 5.0, -3.0)],
        ),
    ];
    let mut pending: Vec<_> = routes.clone();
    // 0-1 s on the ground, armed from 0.5 s; climb to 2 m by 2 s; 2 m/s north to 20 m by 12 s;
    // then to 5 m east and 3 m up by 14 s; hold to 15 s.
    let at = |t: f64| -> Vector3<f64> {
        if t < 1.0 {
            Vector3::zeros()
        } else if t < 2.0 {
            Vector3::new(0.0, 0.0, -2.0 * (t - 1.0))
        } else if t < 12.0 {
            Vector3::new(2.0 * (t - 2.0), 0.0, -2.0)
        } else if t < 14.0 {
            let s = (t - 12.0) / 2.0;
            Vector3::new(20.0, 5.0 * s, -2.0 - s)
        } else {
            Vector3::new(20.0, 5.0, -3.0)
        }
    };
    for k in 0..=15 * 25 {
        let t_us = k * 40_000;
        let t = t_us as f64 * 1e-6;
        if k == 0 || k == 12 {
            rec.record(
                topics::VEHICLE_STATUS,
                t_us,
                &VehicleStatusRecord {
                    mode: "mission".into(),
                    armed: k > 0,
                    flight_status: "flying".into(),
                    state_source: None,
                },
            )
            .unwrap();
        }
        while pending.first().is_some_and(|r| r.0 <= t) {
            let (_, to_seq, points) = pending.remove(0);
            let to = to_seq.map_or(String::new(), |s| format!(" to item {s}"));
            let line = format!("route planned{to}: {} points, 9.99 m", points.len() - 1);
            rec.record(
                topics::LOG,
                t_us,
                &Log::new(t_us, LogLevel::Info, "autopilot", line),
            )
            .unwrap();
            rec.record(
                topics::SCENE_MISSION,
                t_us,
                &SceneUpdate::route(t_us, &points),
            )
            .unwrap();
        }
        let pos = at(t);
        let att = UnitQuaternion::identity();
        let truth = TruthState {
            time_us: t_us,
            attitude: att,
            rates_frd_radps: Vector3::zeros(),
            position: frame.to_geodetic(&pos),
            vel_ned_mps: Vector3::zeros(),
            accel_ned_mps2: Vector3::zeros(),
        };
        rec.record(topics::TRUTH, t_us, &TruthStateRecord::new(&truth, &frame))
            .unwrap();
        let nav = NavState {
            time_us: t_us,
            pos_ned_m: pos + Vector3::new(0.1, 0.0, 0.0),
            vel_ned_mps: Vector3::zeros(),
            attitude: att,
            rates_frd_radps: Vector3::zeros(),
        };
        rec.record(
            topics::ESTIMATOR_STATE,
            t_us,
            &EstimatorStateRecord::from_nav(&nav, true),
        )
        .unwrap();
    }
    rec.finish().unwrap();
    (path, blocks, routes)
}

#[test]
fn a_world_flight_reads_back_its_blocks_and_routes_and_draws_both_views() {
    let (path, blocks, routes) = fly_world("world_15s.mcap");
    let log = autopilot::log::load(&path).unwrap();
    assert_eq!(log.topics["/scene/mission"].undecodable, 0);

    // The blocks, NED again (the scene is ENU), the routes with their time and item.
    assert_eq!(log.blocks.len(), blocks.len());
    for (b, (c, s)) in log.blocks.iter().zip(&blocks) {
        assert!((b.center_ned_m - c).norm() < 1e-9, "{b:?} vs {c}");
        assert!((b.size_ned_m - s).norm() < 1e-9, "{b:?} vs {s}");
    }
    assert_eq!(log.routes.len(), routes.len());
    for (r, (t, to_seq, points)) in log.routes.iter().zip(&routes) {
        approx(r.t_s, *t, 1e-9, "route time");
        assert_eq!(r.to_seq, *to_seq);
        assert_eq!(r.points_ned_m.len(), points.len());
        for (a, b) in r.points_ned_m.iter().zip(points) {
            assert!((a - b).norm() < 1e-4, "{a} vs {b}");
        }
    }

    // The report: counts, lengths, the closest approach (the wall, 0.3 m east of the track,
    // passed between 8 and 10 s; the low block is 1 m below it).
    let r = ReviewReport::from_log(&log);
    let w = r.world.as_ref().expect("a world report");
    assert_eq!((w.blocks, w.routes_planned), (2, 2));
    let len0 = (64.0f64 + 0.25).sqrt() + (144.0f64 + 0.25).sqrt();
    let len1 = 26f64.sqrt();
    approx(w.routes[0].length_m, len0, 1e-3, "route 1 length");
    approx(w.routes[1].length_m, len1, 1e-3, "route 2 length");
    approx(w.planned_length_m, len0 + len1, 1e-3, "planned length");
    assert_eq!(w.routes[0].vertices, 3);
    assert_eq!(w.routes[1].to_seq, None);
    assert_eq!(w.routes[1].to_ned_m, [20.0, 5.0, -3.0]);
    approx(
        w.closest_block_distance_m.unwrap(),
        0.3,
        1e-6,
        "closest to a block",
    );
    let at = w.closest_block_at_s.unwrap();
    assert!((8.0..=10.0).contains(&at), "{at}");
    assert!(!r.anomalies.iter().any(|a| a.kind == "inside_block"));
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["world"]["routes_planned"], 2);
    assert_eq!(json["world"]["blocks"], 2);
    let text = r.to_string();
    assert!(
        text.contains("World: 2 blocks; 2 route(s) planned"),
        "{text}"
    );

    // Both views, with the blocks and the routes in them.
    let dir = out_dir().join("world_plots");
    let _ = std::fs::remove_dir_all(&dir);
    let plots = write_plots(&log, &dir).unwrap();
    let top = dir.join("world_top.png");
    let side = dir.join("world_side.png");
    assert!(plots.contains(&top) && plots.contains(&side), "{plots:?}");
    for p in [&top, &side] {
        assert!(
            std::fs::metadata(p).unwrap().len() > 10_000,
            "{}",
            p.display()
        );
    }
    use autopilot::log::plots::{BLOCK, BLOCK_BESIDE, ROUTE_COLORS};
    // The blocks' footprints: 8 m² and 0.8 m² of a view about 26 m tall and 1000 px high.
    let top_blocks = pixels_of(&top, rgb(BLOCK));
    assert!(
        top_blocks > 5_000,
        "block pixels in the top view: {top_blocks}"
    );
    let latest = pixels_of(&top, rgb(ROUTE_COLORS[0]));
    let earlier = pixels_of(&top, rgb(ROUTE_COLORS[1]));
    assert!(
        latest > 100 && earlier > 100,
        "route pixels {latest} {earlier}"
    );
    // Passed over the low block (dark), beside the wall (light).
    let over = pixels_of(&side, rgb(BLOCK));
    let beside = pixels_of(&side, rgb(BLOCK_BESIDE));
    assert!(
        over > 2_000 && beside > 2_000,
        "side view blocks {over} {beside}"
    );

    // The HTML page shows them in its World section.
    let html = out_dir().join("world_review.html");
    write_html(&r, &plots, &html).unwrap();
    let page = std::fs::read_to_string(&html).unwrap();
    let world_at = page.find("<h2>World</h2>").expect("a World section");
    let top_at = page.find("<figcaption>world_top.png").unwrap();
    let side_at = page.find("<figcaption>world_side.png").unwrap();
    let plots_at = page.find("<h2>Plots</h2>").unwrap();
    assert!(world_at < top_at && top_at < side_at && side_at < plots_at);
    assert_eq!(page.matches("<figcaption>world_top.png").count(), 1);
}
