//! The messages a ground station sees, built from the autopilot's state, and their default
//! rates (PX4's defaults for a UDP link; MAVSDK sets no rates unless asked).

// Legacy messages (SET_MODE, MISSION_ITEM, MISSION_REQUEST, PING ...) are served on purpose:
// pymavlink scripts, MAVProxy and QGC still send them.
#![allow(deprecated)]

use std::time::Duration;

use link::common::*;
use link::geo::{deg_to_e7, m_to_mm, mps_to_cmps_i16};
use link::MavMessage;
use nalgebra::Vector3;

use super::VehicleView;
use crate::vehicle::{FlightMode, LandedState, MissionProgress, Severity};

/// Default stream intervals, by message id.
pub const DEFAULT_STREAMS: &[(u32, u64)] = &[
    (HEARTBEAT_DATA::ID, 1000),
    (SYS_STATUS_DATA::ID, 500),
    (EXTENDED_SYS_STATE_DATA::ID, 500),
    (GLOBAL_POSITION_INT_DATA::ID, 100),
    (LOCAL_POSITION_NED_DATA::ID, 100),
    (ATTITUDE_DATA::ID, 50),
    (ATTITUDE_QUATERNION_DATA::ID, 100),
    (GPS_RAW_INT_DATA::ID, 200),
    (HOME_POSITION_DATA::ID, 2000),
    (BATTERY_STATUS_DATA::ID, 1000),
    (VFR_HUD_DATA::ID, 250),
    (MISSION_CURRENT_DATA::ID, 1000),
    (NAV_CONTROLLER_OUTPUT_DATA::ID, 250),
    (SYSTEM_TIME_DATA::ID, 1000),
    // Only while orbiting.
    (ORBIT_EXECUTION_STATUS_DATA::ID, 500),
];

use link::mavlink::MessageData;

/// The default interval of a stream (None: not streamed by default).
pub fn default_interval(id: u32) -> Option<Duration> {
    DEFAULT_STREAMS
        .iter()
        .find(|(m, _)| *m == id)
        .map(|(_, ms)| Duration::from_millis(*ms))
}

/// AVAILABLE_MODES, one per mode this vehicle flies, as PX4 lists its modes (QGC's flight-mode
/// menu shows these instead of its built-in PX4 list). Orbit is entered with DO_ORBIT, not
/// selected: not user selectable.
pub fn available_modes() -> Vec<MavMessage> {
    use MavStandardMode as S;
    let modes = [
        (
            FlightMode::Manual,
            S::MAV_STANDARD_MODE_NON_STANDARD,
            false,
            false,
        ),
        (
            FlightMode::Stabilized,
            S::MAV_STANDARD_MODE_NON_STANDARD,
            false,
            false,
        ),
        (
            FlightMode::Acro,
            S::MAV_STANDARD_MODE_NON_STANDARD,
            false,
            false,
        ),
        (
            FlightMode::Altitude,
            S::MAV_STANDARD_MODE_ALTITUDE_HOLD,
            false,
            false,
        ),
        (
            FlightMode::Position,
            S::MAV_STANDARD_MODE_POSITION_HOLD,
            false,
            false,
        ),
        (
            FlightMode::Hold,
            S::MAV_STANDARD_MODE_NON_STANDARD,
            true,
            false,
        ),
        (
            FlightMode::Mission,
            S::MAV_STANDARD_MODE_MISSION,
            true,
            false,
        ),
        (
            FlightMode::Return,
            S::MAV_STANDARD_MODE_SAFE_RECOVERY,
            true,
            false,
        ),
        (FlightMode::Land, S::MAV_STANDARD_MODE_LAND, true, false),
        (
            FlightMode::Takeoff,
            S::MAV_STANDARD_MODE_TAKEOFF,
            true,
            false,
        ),
        (
            FlightMode::Offboard,
            S::MAV_STANDARD_MODE_NON_STANDARD,
            false,
            false,
        ),
        (
            FlightMode::FollowMe,
            S::MAV_STANDARD_MODE_NON_STANDARD,
            true,
            false,
        ),
        (FlightMode::Orbit, S::MAV_STANDARD_MODE_ORBIT, false, true),
    ];
    let n = modes.len() as u8;
    modes
        .iter()
        .enumerate()
        .map(|(i, &(mode, standard, auto, not_selectable))| {
            let mut properties = MavModeProperty::empty();
            if auto {
                properties |= MavModeProperty::MAV_MODE_PROPERTY_AUTO_MODE;
            }
            if not_selectable {
                properties |= MavModeProperty::MAV_MODE_PROPERTY_NOT_USER_SELECTABLE;
            }
            MavMessage::AVAILABLE_MODES(AVAILABLE_MODES_DATA {
                custom_mode: mode.custom_mode(),
                properties,
                number_modes: n,
                mode_index: i as u8 + 1,
                standard_mode: standard,
                mode_name: mode.name().into(),
            })
        })
        .collect()
}

pub fn heartbeat(v: &VehicleView<'_>) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if v.armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: v.mode.custom_mode(),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode,
        system_status: if v.terminated {
            MavState::MAV_STATE_FLIGHT_TERMINATION
        } else if v.armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

fn sensors_bits(v: &VehicleView<'_>) -> (MavSysStatusSensor, MavSysStatusSensor) {
    use MavSysStatusSensor as S;
    let present = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S::MAV_SYS_STATUS_SENSOR_3D_MAG
        | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_GPS
        | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | S::MAV_SYS_STATUS_AHRS
        | S::MAV_SYS_STATUS_PREARM_CHECK;
    let mut health = S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
    // A battery is present when the simulator reports one; healthy above its critical level.
    let (present, battery_ok) = match v.battery {
        Some((_, level)) => (
            present | S::MAV_SYS_STATUS_SENSOR_BATTERY,
            level < crate::commander::BatteryLevel::Critical,
        ),
        None => (present, false),
    };
    if battery_ok {
        health |= S::MAV_SYS_STATUS_SENSOR_BATTERY;
    }
    let h = &v.health;
    let mut set = |ok: bool, bit: S| {
        if ok {
            health |= bit;
        }
    };
    set(h.gyro, S::MAV_SYS_STATUS_SENSOR_3D_GYRO);
    set(h.accel, S::MAV_SYS_STATUS_SENSOR_3D_ACCEL);
    set(h.mag, S::MAV_SYS_STATUS_SENSOR_3D_MAG);
    set(h.baro, S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE);
    set(h.gps, S::MAV_SYS_STATUS_SENSOR_GPS);
    set(h.attitude, S::MAV_SYS_STATUS_AHRS);
    set(v.ready_to_arm, S::MAV_SYS_STATUS_PREARM_CHECK);
    (present, health)
}

pub fn sys_status(v: &VehicleView<'_>) -> MavMessage {
    let (present, health) = sensors_bits(v);
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: present,
        onboard_control_sensors_health: health,
        load: 100,
        // MAVLink's "unknown" without a battery: UINT16_MAX mV, -1 cA, -1 %.
        voltage_battery: v.battery.map_or(u16::MAX, |(b, _)| {
            (b.voltage_v * 1000.0).round().clamp(0.0, 65_534.0) as u16
        }),
        current_battery: v.battery.map_or(-1, |(b, _)| {
            (b.current_a * 100.0).round().clamp(0.0, 32_767.0) as i16
        }),
        battery_remaining: v.battery.map_or(-1, |(b, _)| {
            (b.remaining * 100.0).round().clamp(0.0, 100.0) as i8
        }),
        ..Default::default()
    })
}

pub fn extended_sys_state(v: &VehicleView<'_>) -> MavMessage {
    let landed = match v.landed_state {
        LandedState::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        LandedState::TakingOff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
        LandedState::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        LandedState::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
    };
    MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state: landed,
    })
}

/// The messages' `time_boot_ms`: the vehicle's time, ms (0 before its first frame).
pub fn time_boot_ms(v: &VehicleView<'_>) -> u32 {
    v.time_us.map_or(0, |t| (t / 1000) as u32)
}

/// The message for a stream id, if there is something to say.
pub fn build(id: u32, v: &VehicleView<'_>, unix_us: u64) -> Option<MavMessage> {
    let t_ms = time_boot_ms(v);
    let nav = v.nav;
    let local = v.local;
    Some(match id {
        HEARTBEAT_DATA::ID => heartbeat(v),
        SYS_STATUS_DATA::ID => sys_status(v),
        EXTENDED_SYS_STATE_DATA::ID => extended_sys_state(v),
        GLOBAL_POSITION_INT_DATA::ID => {
            let (n, l) = (nav?, local?);
            let g = l.to_geodetic(&n.pos_ned_m);
            let home_z = v.home.map_or(0.0, |h| h.ned.z);
            let vel = n.vel_ned_mps;
            let (_, _, yaw) = n.attitude.euler_angles();
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: t_ms,
                lat: deg_to_e7(g.lat_deg),
                lon: deg_to_e7(g.lon_deg),
                alt: m_to_mm(g.alt_amsl_m),
                relative_alt: m_to_mm(home_z - n.pos_ned_m.z),
                vx: mps_to_cmps_i16(vel.x),
                vy: mps_to_cmps_i16(vel.y),
                vz: mps_to_cmps_i16(vel.z),
                hdg: (yaw.to_degrees().rem_euclid(360.0) * 100.0).round() as u16,
            })
        }
        LOCAL_POSITION_NED_DATA::ID => {
            let n = nav?;
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: n.pos_ned_m.x as f32,
                y: n.pos_ned_m.y as f32,
                z: n.pos_ned_m.z as f32,
                vx: n.vel_ned_mps.x as f32,
                vy: n.vel_ned_mps.y as f32,
                vz: n.vel_ned_mps.z as f32,
            })
        }
        ESTIMATOR_STATUS_DATA::ID => {
            let e = v.estimator?;
            use EstimatorStatusFlags as F;
            let mut flags = F::empty();
            if e.aligned || e.valid {
                flags |= F::ESTIMATOR_ATTITUDE | F::ESTIMATOR_VELOCITY_VERT;
                if e.baro {
                    flags |= F::ESTIMATOR_POS_VERT_ABS;
                }
            }
            if e.valid {
                flags |= F::ESTIMATOR_VELOCITY_HORIZ | F::ESTIMATOR_POS_HORIZ_REL;
                if e.gps {
                    flags |= F::ESTIMATOR_POS_HORIZ_ABS;
                }
            }
            MavMessage::ESTIMATOR_STATUS(ESTIMATOR_STATUS_DATA {
                time_usec: v.time_us.unwrap_or(0),
                vel_ratio: e.vel_ratio as f32,
                pos_horiz_ratio: e.pos_horiz_ratio as f32,
                pos_vert_ratio: e.pos_vert_ratio as f32,
                mag_ratio: e.mag_ratio as f32,
                hagl_ratio: 0.0,
                tas_ratio: 0.0,
                pos_horiz_accuracy: e.pos_horiz_sigma_m as f32,
                pos_vert_accuracy: e.pos_vert_sigma_m as f32,
                flags,
            })
        }
        ORBIT_EXECUTION_STATUS_DATA::ID => {
            let (c, radius) = v.orbit?;
            MavMessage::ORBIT_EXECUTION_STATUS(ORBIT_EXECUTION_STATUS_DATA {
                time_usec: v.time_us.unwrap_or(0),
                radius: radius as f32,
                frame: MavFrame::MAV_FRAME_GLOBAL,
                x: deg_to_e7(c.lat_deg),
                y: deg_to_e7(c.lon_deg),
                z: c.alt_amsl_m as f32,
            })
        }
        HIGHRES_IMU_DATA::ID => {
            // The latest IMU frame with the latest magnetometer and barometer readings, encoded
            // as HIL_SENSOR is (the same fields, the same updated-field bits).
            let h = link::hil::SensorFrame {
                mag_frd_gauss: v.mag_gauss,
                baro: v.baro,
                ..*v.sensors?
            }
            .to_mavlink();
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: h.time_usec,
                xacc: h.xacc,
                yacc: h.yacc,
                zacc: h.zacc,
                xgyro: h.xgyro,
                ygyro: h.ygyro,
                zgyro: h.zgyro,
                xmag: h.xmag,
                ymag: h.ymag,
                zmag: h.zmag,
                abs_pressure: h.abs_pressure,
                diff_pressure: h.diff_pressure,
                pressure_alt: h.pressure_alt,
                temperature: h.temperature,
                fields_updated: HighresImuUpdatedFlags::from_bits_truncate(
                    h.fields_updated.bits() as u16
                ),
                id: 0,
            })
        }
        VIBRATION_DATA::ID => {
            let vib = v.vibration?;
            MavMessage::VIBRATION(VIBRATION_DATA {
                time_usec: v.time_us.unwrap_or(0),
                vibration_x: vib.level_mps2.x as f32,
                vibration_y: vib.level_mps2.y as f32,
                vibration_z: vib.level_mps2.z as f32,
                // One accelerometer: its clipped samples, all axes.
                clipping_0: vib.clipped.iter().fold(0u32, |a, c| a.saturating_add(*c)),
                clipping_1: 0,
                clipping_2: 0,
            })
        }
        ACTUATOR_OUTPUT_STATUS_DATA::ID => {
            // The motors' commands, 0..1 (as HIL_ACTUATOR_CONTROLS carries them); the four
            // outputs are active while armed.
            let mut actuator = [0.0f32; 32];
            for (a, m) in actuator.iter_mut().zip(v.motors) {
                *a = if v.armed { m as f32 } else { 0.0 };
            }
            MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
                time_usec: v.time_us.unwrap_or(0),
                active: if v.armed { 0b1111 } else { 0 },
                actuator,
            })
        }
        WIND_COV_DATA::ID => {
            let (w, sigma) = v.wind?;
            let var = (sigma.x * sigma.x + sigma.y * sigma.y) as f32;
            MavMessage::WIND_COV(WIND_COV_DATA {
                time_usec: v.time_us.unwrap_or(0),
                wind_x: w.x as f32,
                wind_y: w.y as f32,
                // The ES-EKF has no vertical wind.
                wind_z: 0.0,
                var_horiz: var,
                var_vert: f32::NAN,
                wind_alt: match (nav, local) {
                    (Some(n), Some(l)) => l.to_geodetic(&n.pos_ned_m).alt_amsl_m as f32,
                    _ => f32::NAN,
                },
                horiz_accuracy: var.sqrt(),
                vert_accuracy: f32::NAN,
            })
        }
        SCALED_IMU_DATA::ID | RAW_IMU_DATA::ID => {
            // milli-g, mrad/s, milligauss (RAW_IMU: the same scaled values, as PX4 SITL
            // sends no raw ADC counts either).
            let i = v.sensors?;
            let mg = |a: f64| {
                (a / link::GRAVITY_MPS2 * 1000.0)
                    .round()
                    .clamp(-32767.0, 32767.0) as i16
            };
            let mrad = |w: f64| (w * 1000.0).round().clamp(-32767.0, 32767.0) as i16;
            let mgauss = |b: f64| (b * 1000.0).round().clamp(-32767.0, 32767.0) as i16;
            let mag = v.mag_gauss.unwrap_or_else(Vector3::zeros);
            let temperature = v.baro.map_or(0, |b| {
                (b.temperature_c * 100.0).round().clamp(-32767.0, 32767.0) as i16
            });
            let (a, w) = (i.accel_frd_mps2, i.gyro_frd_radps);
            if id == SCALED_IMU_DATA::ID {
                MavMessage::SCALED_IMU(SCALED_IMU_DATA {
                    time_boot_ms: t_ms,
                    xacc: mg(a.x),
                    yacc: mg(a.y),
                    zacc: mg(a.z),
                    xgyro: mrad(w.x),
                    ygyro: mrad(w.y),
                    zgyro: mrad(w.z),
                    xmag: mgauss(mag.x),
                    ymag: mgauss(mag.y),
                    zmag: mgauss(mag.z),
                    temperature,
                })
            } else {
                MavMessage::RAW_IMU(RAW_IMU_DATA {
                    time_usec: i.time_us,
                    xacc: mg(a.x),
                    yacc: mg(a.y),
                    zacc: mg(a.z),
                    xgyro: mrad(w.x),
                    ygyro: mrad(w.y),
                    zgyro: mrad(w.z),
                    xmag: mgauss(mag.x),
                    ymag: mgauss(mag.y),
                    zmag: mgauss(mag.z),
                    id: 0,
                    temperature,
                })
            }
        }
        ODOMETRY_DATA::ID => {
            // The estimate: position NED, attitude, velocity in the body frame, as PX4 sends it
            // (covariances unknown: NaN in their first element).
            let n = nav?;
            let q = n.attitude.quaternion();
            let vb = n.attitude.inverse_transform_vector(&n.vel_ned_mps);
            let mut unknown = [0.0f32; 21];
            unknown[0] = f32::NAN;
            MavMessage::ODOMETRY(ODOMETRY_DATA {
                time_usec: n.time_us,
                x: n.pos_ned_m.x as f32,
                y: n.pos_ned_m.y as f32,
                z: n.pos_ned_m.z as f32,
                q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                vx: vb.x as f32,
                vy: vb.y as f32,
                vz: vb.z as f32,
                rollspeed: n.rates_frd_radps.x as f32,
                pitchspeed: n.rates_frd_radps.y as f32,
                yawspeed: n.rates_frd_radps.z as f32,
                pose_covariance: unknown,
                velocity_covariance: unknown,
                frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
                child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                reset_counter: 0,
                estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT,
                quality: -1,
            })
        }
        POSITION_TARGET_LOCAL_NED_DATA::ID => {
            // The position setpoint flown (velocity and acceleration its feed-forward).
            let sp = v.setpoint?;
            MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: t_ms,
                x: sp.pos_ned_m.x as f32,
                y: sp.pos_ned_m.y as f32,
                z: sp.pos_ned_m.z as f32,
                vx: sp.vel_ff_ned_mps.x as f32,
                vy: sp.vel_ff_ned_mps.y as f32,
                vz: sp.vel_ff_ned_mps.z as f32,
                afx: sp.acc_ff_ned_mps2.x as f32,
                afy: sp.acc_ff_ned_mps2.y as f32,
                afz: sp.acc_ff_ned_mps2.z as f32,
                yaw: sp.yaw_rad as f32,
                yaw_rate: 0.0,
                type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            })
        }
        ATTITUDE_DATA::ID => {
            let n = nav?;
            let (roll, pitch, yaw) = n.attitude.euler_angles();
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: t_ms,
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: yaw as f32,
                rollspeed: n.rates_frd_radps.x as f32,
                pitchspeed: n.rates_frd_radps.y as f32,
                yawspeed: n.rates_frd_radps.z as f32,
            })
        }
        ATTITUDE_QUATERNION_DATA::ID => {
            let n = nav?;
            let q = n.attitude.quaternion();
            MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms: t_ms,
                q1: q.w as f32,
                q2: q.i as f32,
                q3: q.j as f32,
                q4: q.k as f32,
                rollspeed: n.rates_frd_radps.x as f32,
                pitchspeed: n.rates_frd_radps.y as f32,
                yawspeed: n.rates_frd_radps.z as f32,
                repr_offset_q: [0.0; 4],
            })
        }
        GPS_RAW_INT_DATA::ID => {
            let g = v.gps?;
            // No fix for a second (the receiver off, a failure injected): the last position,
            // no fix, no satellites.
            let stale = v
                .time_us
                .is_some_and(|t| t.saturating_sub(g.time_us) > 1_000_000);
            let vel = g.vel_ned_mps;
            let speed = (vel.x * vel.x + vel.y * vel.y).sqrt();
            MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                time_usec: g.time_us,
                lat: deg_to_e7(g.position.lat_deg),
                lon: deg_to_e7(g.position.lon_deg),
                alt: m_to_mm(g.position.alt_amsl_m),
                eph: (g.eph_m * 100.0).clamp(0.0, 65534.0) as u16,
                epv: (g.epv_m * 100.0).clamp(0.0, 65534.0) as u16,
                vel: (speed * 100.0).clamp(0.0, 65534.0) as u16,
                cog: (vel.y.atan2(vel.x).to_degrees().rem_euclid(360.0) * 100.0) as u16,
                fix_type: if g.fix_type >= 3 && !stale {
                    GpsFixType::GPS_FIX_TYPE_3D_FIX
                } else {
                    GpsFixType::GPS_FIX_TYPE_NO_FIX
                },
                satellites_visible: if stale { 0 } else { g.satellites },
                ..Default::default()
            })
        }
        HOME_POSITION_DATA::ID => home_position(v)?,
        BATTERY_STATUS_DATA::ID => {
            // The simulator's reading with this vehicle's warning level (BAT_*_THR).
            let (b, level) = v.battery?;
            use crate::commander::BatteryLevel as L;
            use MavBatteryChargeState as C;
            let state = match level {
                _ if b.remaining <= 0.0 => C::MAV_BATTERY_CHARGE_STATE_UNHEALTHY,
                L::Ok => C::MAV_BATTERY_CHARGE_STATE_OK,
                L::Low => C::MAV_BATTERY_CHARGE_STATE_LOW,
                L::Critical => C::MAV_BATTERY_CHARGE_STATE_CRITICAL,
                L::Emergency => C::MAV_BATTERY_CHARGE_STATE_EMERGENCY,
            };
            b.to_mavlink(0, state)
        }
        VFR_HUD_DATA::ID => {
            let n = nav?;
            let vel = n.vel_ned_mps;
            let (_, _, yaw) = n.attitude.euler_angles();
            let alt = local.map_or(0.0, |l| l.to_geodetic(&n.pos_ned_m).alt_amsl_m);
            let speed = (vel.x * vel.x + vel.y * vel.y).sqrt() as f32;
            MavMessage::VFR_HUD(VFR_HUD_DATA {
                airspeed: speed,
                groundspeed: speed,
                alt: alt as f32,
                climb: -vel.z as f32,
                heading: yaw.to_degrees().rem_euclid(360.0) as i16,
                throttle: (v.throttle * 100.0).round() as u16,
            })
        }
        MISSION_CURRENT_DATA::ID => mission_current(v),
        NAV_CONTROLLER_OUTPUT_DATA::ID => {
            // Seed 1's dZ as xtrack_error (PX4 sign: positive right of the track, i.e. -dZ).
            let x = v.cross_track?;
            MavMessage::NAV_CONTROLLER_OUTPUT(NAV_CONTROLLER_OUTPUT_DATA {
                xtrack_error: -x.dz_m as f32,
                wp_dist: x.wp_distance_m.round().clamp(0.0, 65535.0) as u16,
                ..Default::default()
            })
        }
        SYSTEM_TIME_DATA::ID => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: unix_us,
            time_boot_ms: t_ms,
        }),
        AUTOPILOT_VERSION_DATA::ID => autopilot_version(),
        PROTOCOL_VERSION_DATA::ID => MavMessage::PROTOCOL_VERSION(PROTOCOL_VERSION_DATA {
            version: 200,
            min_version: 100,
            max_version: 200,
            ..Default::default()
        }),
        _ => return None,
    })
}

pub fn home_position(v: &VehicleView<'_>) -> Option<MavMessage> {
    let h = v.home?;
    Some(MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        latitude: deg_to_e7(h.geo.lat_deg),
        longitude: deg_to_e7(h.geo.lon_deg),
        altitude: m_to_mm(h.geo.alt_amsl_m),
        x: h.ned.x as f32,
        y: h.ned.y as f32,
        z: h.ned.z as f32,
        q: [1.0, 0.0, 0.0, 0.0],
        approach_x: 0.0,
        approach_y: 0.0,
        approach_z: 0.0,
        time_usec: v.time_us.unwrap_or(0),
    }))
}

pub fn mission_current(v: &VehicleView<'_>) -> MavMessage {
    let (seq, total, progress) = v.mission;
    let state = match progress {
        MissionProgress::NoMission => MissionState::MISSION_STATE_NO_MISSION,
        MissionProgress::NotStarted => MissionState::MISSION_STATE_NOT_STARTED,
        MissionProgress::Active => MissionState::MISSION_STATE_ACTIVE,
        MissionProgress::Paused => MissionState::MISSION_STATE_PAUSED,
        MissionProgress::Complete => MissionState::MISSION_STATE_COMPLETE,
    };
    // As PX4: a completed mission reports seq == total.
    let seq = if progress == MissionProgress::Complete {
        total
    } else {
        seq
    };
    MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
        seq,
        total,
        mission_state: state,
        mission_mode: u8::from(v.mode == FlightMode::Mission),
        ..Default::default()
    })
}

pub fn autopilot_version() -> MavMessage {
    use MavProtocolCapability as C;
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: C::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | C::MAV_PROTOCOL_CAPABILITY_FTP
            | C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        uid: 0x5349_544c_0000_0001,
        // 1.15.0 release (PX4's encoding: major.minor.patch.type, type 255 = release).
        flight_sw_version: (1 << 24) | (15 << 16) | 255,
        vendor_id: 0,
        product_id: 0,
        ..Default::default()
    })
}

fn severity(sev: Severity) -> MavSeverity {
    match sev {
        Severity::Emergency => MavSeverity::MAV_SEVERITY_EMERGENCY,
        Severity::Alert => MavSeverity::MAV_SEVERITY_ALERT,
        Severity::Critical => MavSeverity::MAV_SEVERITY_CRITICAL,
        Severity::Error => MavSeverity::MAV_SEVERITY_ERROR,
        Severity::Warning => MavSeverity::MAV_SEVERITY_WARNING,
        Severity::Notice => MavSeverity::MAV_SEVERITY_NOTICE,
        Severity::Info => MavSeverity::MAV_SEVERITY_INFO,
    }
}

/// One STATUSTEXT of at most 50 bytes; longer texts are cut at a character boundary.
pub fn statustext(sev: Severity, text: &str) -> MavMessage {
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity: severity(sev),
        text: text[..end].into(),
        id: 0,
        chunk_seq: 0,
    })
}

/// A text of any length as STATUSTEXT chunks (MAVLink 2): one message with id 0 when it fits
/// in 50 bytes, else chunks of at most 50 bytes (cut at character boundaries) sharing a
/// non-zero `id`, numbered by chunk_seq; the last chunk is shorter than 50 bytes (an empty one
/// ends a text whose length is a multiple of 50), as MAVSDK, MAVProxy and QGC reassemble.
pub fn statustext_chunks(sev: Severity, text: &str, id: u16) -> Vec<MavMessage> {
    if text.len() <= 50 {
        return vec![statustext(sev, text)];
    }
    let mut out = Vec::new();
    let mut rest = text;
    // Ends after a chunk shorter than 50 bytes (possibly empty); at most 256 chunks.
    while out.len() < 256 {
        let mut end = rest.len().min(50);
        while !rest.is_char_boundary(end) {
            end -= 1;
        }
        out.push(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: severity(sev),
            text: rest[..end].into(),
            id,
            chunk_seq: out.len() as u8,
        }));
        rest = &rest[end..];
        if end < 50 {
            break;
        }
    }
    out
}
