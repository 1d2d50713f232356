//! More real ground-station clients against the real binaries over UDP: the native MAVSDK 4.x
//! binding (`import mavsdk`, not the gRPC API) and MAVProxy driven headless. Each test runs its
//! own `sitl` serving ground stations on its own port and data directory.

use std::time::Duration;

use tests::clients::{free_tcp_port, free_udp_port, repo_root, run_client, scratch, ServingSitl};

fn serve(name: &str, port: u16) -> ServingSitl {
    serve_at(name, port, 8)
}

fn serve_at(name: &str, port: u16, speed: u32) -> ServingSitl {
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{port}"),
        "--speed".into(),
        speed.to_string(),
    ];
    ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &scratch(name), &args)
}

// The offboard and manual clients stream on the wall clock at 20 Hz while COM_OF_LOSS_T (1 s)
// counts simulated time: at 4x a stream is lost after 250 ms of wall time without a setpoint,
// five periods, which a loaded CI machine does not reach.

/// Runs `script UDP_PORT [GRPC_PORT] EXTRA...` (the gRPC port for a MAVSDK classic client, whose
/// mavsdk_server listens there) against `sitl` serving udpout:UDP_PORT at 4x, to its end;
/// returns the stopped sitl for checks of its log.
fn client_at_4x(
    name: &str,
    script: &str,
    grpc: bool,
    extra: &[String],
    limit_s: u64,
) -> ServingSitl {
    let port = free_udp_port();
    let mut sitl = serve_at(name, port, 4);
    let mut args = vec![port.to_string()];
    if grpc {
        args.push(free_tcp_port().to_string());
    }
    args.extend(extra.iter().cloned());
    sitl.run_and_finish(script, &args, Duration::from_secs(limit_s));
    sitl
}

/// [`client_at_4x`] at `speed` with `sitl_args` added to sitl's (a wind, a vehicle).
fn client_with(
    name: &str,
    script: &str,
    grpc: bool,
    speed: u32,
    sitl_args: &[&str],
    limit_s: u64,
) -> ServingSitl {
    let port = free_udp_port();
    let mut args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{port}"),
        "--speed".into(),
        speed.to_string(),
    ];
    args.extend(sitl_args.iter().map(|a| a.to_string()));
    let mut sitl =
        ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &scratch(name), &args);
    let mut script_args = vec![port.to_string()];
    if grpc {
        script_args.push(free_tcp_port().to_string());
    }
    sitl.run_and_finish(script, &script_args, Duration::from_secs(limit_s));
    sitl
}

/// Runs the MAVSDK classic `script UDP_PORT GRPC_PORT LOG_DIR OUT_DIR` against `sitl` at 8x
/// with its flight logs in LOG_DIR, to its end.
fn client_with_logs(name: &str, script: &str, limit_s: u64) {
    let port = free_udp_port();
    let dir = scratch(name);
    let logs = dir.join("logs");
    let args: Vec<String> = vec![
        "--gcs".into(),
        format!("udpout:127.0.0.1:{port}"),
        "--speed".into(),
        "8".into(),
        "--log-dir".into(),
        logs.display().to_string(),
    ];
    let mut sitl = ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    sitl.run_and_finish(
        script,
        &[
            port.to_string(),
            free_tcp_port().to_string(),
            logs.display().to_string(),
            dir.display().to_string(),
        ],
        Duration::from_secs(limit_s),
    );
}

#[test]
fn mavsdk_offboard_flies_position_velocity_body_and_global_setpoints_as_commanded() {
    client_at_4x("mavsdk-offboard", "mavsdk_offboard.py", true, &[], 240);
}

#[test]
fn mavsdk_offboard_attitude_and_body_rates_are_flown_as_commanded() {
    let airframe = link::airframe::VehicleDoc::load(link::airframe::DEFAULT_VEHICLE)
        .expect("stock vehicle")
        .airframe;
    let hover = airframe.weight_n() / (4.0 * airframe.max_thrust_per_rotor_n());
    client_at_4x(
        "mavsdk-offboard-attitude",
        "mavsdk_offboard_attitude.py",
        true,
        &[format!("{hover:.4}")],
        240,
    );
}

#[test]
fn mavsdk_lists_downloads_byte_for_byte_and_erases_the_flight_logs_over_mavlink() {
    client_with_logs("mavsdk-logs", "mavsdk_logs.py", 170);
}

#[test]
fn mavsdk_do_orbit_rounds_its_circle_within_half_a_metre_both_ways() {
    client_at_4x("mavsdk-orbit", "mavsdk_orbit.py", true, &[], 240);
}

#[test]
fn mavsdk_failure_injection_reaches_the_simulator_and_the_estimator() {
    let sitl = client_at_4x("mavsdk-failure", "mavsdk_failure.py", true, &[], 200);
    // Made by the simulator, over the simulator link, while the autopilot flew.
    let log = sitl.log();
    assert!(log.contains("simulator: fault gps-off injected"), "{log}");
    assert!(log.contains("simulator: fault gps-ok injected"), "{log}");
    // The stuck magnetometer was found by the autopilot's sensor check and said.
    assert!(log.contains("simulator: fault mag-stuck injected"), "{log}");
    assert!(log.contains("Magnetometer failed: stuck"), "{log}");
}

/// MAVSDK's calibration example: PX4's `[cal]` protocol, as MAVSDK parses it.
#[test]
fn mavsdk_calibrations_run_to_done_or_fail_saying_why() {
    let sitl = client_at_4x(
        "mavsdk-calibration",
        "mavsdk_calibration.py",
        true,
        &[],
        150,
    );
    let log = sitl.log();
    assert!(log.contains("[cal] calibration done: gyro"), "{log}");
    assert!(
        log.contains("[cal] calibration failed: mag: needs rotating"),
        "{log}"
    );
    assert!(
        log.contains("cannot be turned through its orientations"),
        "{log}"
    );
}

#[test]
fn mavsdk_manual_control_flies_position_mode_on_the_sticks_and_returns_when_they_stop() {
    client_at_4x("mavsdk-manual", "mavsdk_manual.py", true, &[], 240);
}

/// ALTCTL in wind from the west: level and drifting east with centred sticks, tilting on them.
#[test]
fn mavsdk_altitude_control_holds_the_altitude_tilts_on_the_sticks_and_drifts_with_the_wind() {
    let sitl = client_with(
        "mavsdk-altitude",
        "mavsdk_altitude.py",
        true,
        4,
        &["--wind", "4:270:0"],
        240,
    );
    let log = sitl.log();
    assert!(log.contains("mode Altitude"), "{log}");
}

/// STABILIZED and ACRO from pymavlink's MANUAL_CONTROL: the throttle is the thrust, the sticks
/// an attitude or rates; landed on the throttle, the vehicle disarms itself.
#[test]
fn a_pymavlink_pilot_flies_stabilized_and_acro_and_lands_on_the_throttle() {
    let sitl = client_with(
        "pymavlink-stabilized",
        "pymavlink_stabilized.py",
        false,
        2,
        &[],
        240,
    );
    let log = sitl.log();
    assert!(
        log.contains("mode Stabilized") && log.contains("mode Acro"),
        "{log}"
    );
    assert!(log.contains("Disarmed (landed)"), "{log}");
}

/// The 4.x native binding's other plugins: info, param, geofence, telemetry rates, FTP, log
/// files, failure injection.
#[test]
fn mavsdk_native_binding_info_param_geofence_imu_ftp_logs_failure_and_calibration_plugins_work() {
    let sitl = client_with(
        "mavsdk-native-plugins",
        "mavsdk_native_plugins.py",
        false,
        4,
        &[],
        200,
    );
    let log = sitl.log();
    assert!(log.contains("simulator: fault gps-off injected"), "{log}");
    assert!(log.contains("[cal] calibration done: gyro"), "{log}");
}

#[test]
fn mavsdk_ftp_lists_and_downloads_the_flight_log_byte_for_byte_and_cannot_remove_it() {
    client_with_logs("mavsdk-ftp", "mavsdk_ftp.py", 170);
}

#[test]
fn mavsdk_native_offboard_and_manual_control_work_through_the_4x_binding() {
    client_at_4x(
        "mavsdk-native-offboard",
        "mavsdk_native_offboard.py",
        false,
        &[],
        200,
    );
}

#[test]
fn mavsdk_follow_me_follows_a_walking_target_at_its_distance_and_height() {
    client_at_4x(
        "mavsdk-follow",
        "mavsdk_follow.py",
        true,
        &["4".into()],
        200,
    );
}

#[test]
fn a_pymavlink_companion_in_offboard_losing_its_stream_holds_or_hands_over_to_the_sticks() {
    client_at_4x(
        "pymavlink-offboard",
        "pymavlink_offboard.py",
        false,
        &[],
        180,
    );
}

#[test]
fn mavsdk_native_binding_takes_off_lands_and_flies_a_mission_with_rtl() {
    let port = free_udp_port();
    let mut sitl = serve("mavsdk-native", port);
    sitl.run_and_finish(
        "mavsdk_native.py",
        &[port.to_string()],
        Duration::from_secs(170),
    );
    sitl.assert_saved_mission();
}

#[test]
fn mavproxy_headless_loads_lists_and_saves_a_wpl_mission_identically() {
    let port = free_udp_port();
    // The survey example is laid out around the default home 47.397742,8.545594,488.
    let mut sitl = serve("mavproxy", port);
    let wpl = repo_root().join("missions/examples/survey-lawnmower.waypoints");
    sitl.run_and_finish(
        "mavproxy_wp.py",
        &[
            port.to_string(),
            sitl.dir.display().to_string(),
            wpl.display().to_string(),
        ],
        Duration::from_secs(90),
    );
}

#[test]
fn several_ground_stations_on_udpout_udpin_and_tcpin_are_each_answered_on_their_own_link() {
    let (p_out, p_in, p_tcp) = (free_udp_port(), free_udp_port(), free_tcp_port());
    let dir = scratch("multi-link");
    let args: Vec<String> = vec![
        "--data-dir".into(),
        dir.join("data").display().to_string(),
        "--gcs".into(),
        format!("udpout:127.0.0.1:{p_out}"),
        "--gcs".into(),
        format!("udpin:127.0.0.1:{p_in}"),
        "--gcs".into(),
        format!("tcpin:127.0.0.1:{p_tcp}"),
        "--speed".into(),
        "4".into(),
    ];
    let mut sitl = ServingSitl::start(env!("CARGO_BIN_EXE_sitl").as_ref(), &dir, &args);
    let (ok, out) = run_client(
        "multi_link.py",
        &[p_out.to_string(), p_in.to_string(), p_tcp.to_string()],
        Duration::from_secs(60),
    );
    sitl.stop(Duration::from_secs(10));
    assert!(
        ok,
        "multi_link.py failed:\n{out}\n--- sitl ---\n{}",
        sitl.log()
    );
}
